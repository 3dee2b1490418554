"""Fuzz targets: one per decoder, each a function ``bytes -> None``.

Shared by the Hypothesis tests (``tests/fuzz``) and the atheris runner (:mod:`fuzz.run_atheris`),
in the style of Draco's ``src/draco/tools/fuzz`` and meshoptimizer's fuzzer. A target hands its
bytes to one decoder and lets :class:`~coddyac_batch.errors.CoddyacError` pass (that is how
garbage must be refused); any other exception, a failed check of what decoded, a hang, a crash
by signal or more memory than :func:`memory_bound` allows is a finding.

Decoders that are told more than bytes (a count, an alphabet, the decoded connectivity, the
patch's place in the mesh) take it from the front of the input: varints that pick a small value
or one of the contexts built from the golden archives in ``tests/fixtures/vN``; the rest of the
input is the stream. :mod:`fuzz.corpus` writes, for every target, inputs whose stream is a valid
one for the context they pick.
"""

from __future__ import annotations

import atexit
import functools
import json
import shutil
import tempfile
import tracemalloc
from contextlib import contextmanager
from dataclasses import dataclass, replace
from pathlib import Path

import crc32c
import numpy as np
from numcodecs import Zstd

from coddyac_batch import connectivity, entropy
from coddyac_batch.archive import read_archive, stored_bits
from coddyac_batch.archive.blob import patch_index, patch_lengths, unpack_blob
from coddyac_batch.archive.format import HEADER_KEY, PATCH_CHUNK_BYTES, PATCH_ZSTD_LEVEL, header_cells
from coddyac_batch.codec import decoder, tasks
from coddyac_batch.codec.readers import segment_views
from coddyac_batch.codec.readers.v5 import restored_faces
from coddyac_batch.common.varint import MAX_VARINT, put_varint
from coddyac_batch.connectivity._constants import MAX_ITEMS_PER_BYTE, N_INT_CTX, N_OPS
from coddyac_batch.connectivity.codec import _header
from coddyac_batch.connectivity.polygon_stream import decode_polygons
from coddyac_batch.connectivity.traversal import _side_int_layout
from coddyac_batch.errors import CoddyacError
from coddyac_batch.pca.storage import COLUMN_HEADER, decode_columns

__all__ = ["TARGETS", "MemoryBoundExceeded", "memory_bound", "params", "golden_archives"]

FIXTURES = Path(__file__).resolve().parents[1] / "tests" / "fixtures"

#: Memory any input may make a target allocate: the largest table a decoder builds whatever its
#: input (the models of a symbol stream, 64 MiB for 256 symbols at order 2) and slack.
MEMORY_BASE = 96 << 20
#: And per byte of input: a stream byte holds at most entropy.INTS_PER_BYTE (4096) values, which
#: the decoders keep in a few 8-byte arrays each.
MEMORY_PER_BYTE = 256 << 10


# ----------------------------------------------------------------------------- input and memory
class _Input:
    """Reads a target's parameters, varints, from the front of its input (0 once it runs out)."""

    def __init__(self, data: bytes):
        self.data, self.pos = bytes(data), 0

    def varint(self) -> int:
        """A LEB128 value of at most 6 bytes (like the format's header varints)."""
        value = 0
        for shift in range(0, 42, 7):
            if self.pos >= len(self.data):
                break
            byte = self.data[self.pos]
            self.pos += 1
            value |= (byte & 0x7F) << shift
            if not byte & 0x80:
                break
        return value

    def choice(self, options):
        """One of ``options``, by the next varint."""
        return options[self.varint() % len(options)]

    def rest(self) -> bytes:
        return self.data[self.pos:]


def params(*values: int) -> bytes:
    """The input prefix that makes a target read ``values`` (the inverse of :class:`_Input`)."""
    out = bytearray()
    for value in values:
        put_varint(out, value)
    return bytes(out)


class MemoryBoundExceeded(AssertionError):
    """A decoder allocated more than its input's size allows (a finding)."""


class _Budget:
    """What a target may allocate: MEMORY_BASE, MEMORY_PER_BYTE per input byte, and whatever
    :meth:`allow` adds for an output whose size the input declared and the decoder verified."""

    def __init__(self, n_bytes: int):
        self.limit = MEMORY_BASE + MEMORY_PER_BYTE * n_bytes

    def allow(self, n_bytes: int) -> None:
        self.limit += n_bytes


@contextmanager
def memory_bound(n_bytes: int):
    """Check that the block allocates at most its :class:`_Budget` at its peak.

    Active only while :mod:`tracemalloc` traces (the fuzz tests and the atheris runner start
    it): numpy reports its arrays to it, so an array sized by an unchecked header count shows
    even when the kernel never touches its pages. Memory that numba kernels allocate is not
    seen: they size it from arrays the wrapper allocated, which are.
    """
    budget = _Budget(n_bytes)
    if not tracemalloc.is_tracing():
        yield budget
        return
    tracemalloc.reset_peak()
    start = tracemalloc.get_traced_memory()[0]
    try:
        yield budget
    finally:
        peak = tracemalloc.get_traced_memory()[1] - start
        if peak > budget.limit:
            raise MemoryBoundExceeded(f"{peak} bytes allocated at the peak for a {n_bytes}-byte input, "
                                      f"bound {budget.limit}")


# ----------------------------------------------------------------------------- golden contexts
@functools.cache
def golden_archives() -> tuple[Path, ...]:
    """Every golden archive, oldest format version first."""
    return tuple(sorted(FIXTURES.glob("v*/*.zarr"), key=lambda p: (int(p.parent.name[1:]), p.name)))


@functools.cache
def golden_contents(path: Path):
    """The archive read with its patch blobs in memory (shared: do not modify)."""
    contents = read_archive(path)
    if contents.patches is not None:
        contents.patches = [contents.patches[p] for p in range(len(contents.patches))]
    return contents


def golden_views():
    """(path, contents) of every golden archive, a segmented one (version 8) as the version-7
    archive of each of its segments (:func:`coddyac_batch.codec.readers.segment_views`)."""
    return [(path, view) for path in golden_archives() for view in segment_views(golden_contents(path))]


@dataclass(frozen=True, eq=False)
class OrderContext:
    """What :func:`decode_vertex_order` is told besides the bytes, and a stream it accepts."""

    decoded: connectivity.DecodedConnectivity
    n_original: int
    complete: bool
    stream: bytes


@functools.cache
def order_contexts() -> tuple[OrderContext, ...]:
    """The vertex-order streams of the golden archives: of the whole mesh (versions 1 and 5), of
    each patch over its local ids (version 2) or over the mesh's global ids (versions 3, 4)."""
    out = []
    for path in golden_archives():
        contents = golden_contents(path)
        h, version = contents.header, contents.header["format_version"]
        if "order" in contents.streams:
            decoded = connectivity.decode_connectivity(contents.streams["connectivity"])
            out.append(OrderContext(decoded, h["vertices"], True, contents.streams["order"]))
            continue
        for job in decoder.patch_jobs(contents)[0]:
            fields, streams = unpack_blob(job.blob(), "patch", version)
            decoded = connectivity.decode_connectivity(streams["connectivity"])
            if version == 2:
                out.append(OrderContext(decoded, fields["owned"] + fields["ghosts"], True, streams["order"]))
            else:
                out.append(OrderContext(decoded, h["vertices"], False, streams["order"]))
    return tuple(out)


@functools.cache
def patch_contexts() -> tuple[tuple, ...]:
    """(:func:`tasks.patch_task` job, V, N of its cell) of every patch of every golden archive of
    version 2 on (the job's blob is what the target replaces)."""
    items = []
    for _, contents in golden_views():
        h = contents.header
        if h["format_version"] >= 2:
            sizes = [cell.basis_size for cell in header_cells(h) for _ in range(cell.patches)]
            items.extend((job, h["vertices"], n) for job, n in zip(decoder.patch_jobs(contents)[0], sizes))
    return tuple(items)


# ----------------------------------------------------------------------------- checks of results
def _check_connectivity(d) -> None:
    """What every decoded connectivity satisfies (the archive decoder indexes with it)."""
    n = d.n_decoded
    assert d.is_dummy.shape == (n,) and d.prediction_triples.shape == (n, 3)
    assert d.traversal_faces.shape == (len(d.flips), 3)
    assert len(d.traversal_faces) + len(d.extra_faces) == d.n_faces
    for faces in (d.traversal_faces, d.extra_faces):
        assert faces.size == 0 or (faces.min() >= 0 and faces.max() < n and not d.is_dummy[faces].any())
    assert d.prediction_triples.min(initial=-1) >= -1 and d.prediction_triples.max(initial=-1) < n


def _check_range(ids: np.ndarray, n: int) -> None:
    assert ids.size == 0 or (ids.min() >= 0 and ids.max() < n)


# ----------------------------------------------------------------------------- stream targets
def fuzz_connectivity(data: bytes) -> None:
    """``decode_connectivity`` of the whole input."""
    with memory_bound(len(data)):
        try:
            decoded = connectivity.decode_connectivity(data)
        except CoddyacError:
            return
        _check_connectivity(decoded)


def clers_stream(n_components: int, n_isolated: int, n_faces: int, order: int, ops: np.ndarray,
                 side: np.ndarray) -> bytes:
    """A connectivity stream whose sub-streams code exactly ``ops`` (CLERS symbols, each below
    8) and ``side`` (their side ints, as many as the ops' layout takes): a coding the decoder's
    entropy layer accepts whatever the string, so that it reaches the traversal."""
    _, _, _, contexts = _side_int_layout(ops)
    clers = entropy.encode_symbols(ops, N_OPS, order)
    ints = entropy.encode_ints(side, contexts, N_INT_CTX)
    values = dict(n_faces=n_faces, n_extra=0, n_components=n_components, n_symbols=len(ops),
                  n_isolated=n_isolated, clers_order=order, clers_bytes=len(clers), ints_bytes=len(ints),
                  flips_bytes=0, extra_bytes=0, pad_bytes=0)
    items = len(ops) + n_isolated + n_components
    while True:  # zero padding until the counts fit the length, as the encoder does
        stream = _header(values) + clers + ints
        need = -(-items // MAX_ITEMS_PER_BYTE) - len(stream)
        if need <= values["pad_bytes"]:
            return stream + bytes(values["pad_bytes"])
        values["pad_bytes"] = need


def _zigzag(u: int) -> int:
    return (u >> 1) ^ -(u & 1)


def fuzz_clers(data: bytes) -> None:
    """``decode_connectivity`` of any CLERS string (:func:`clers_stream`), the traversal kernels'
    input: varints give the components, isolated vertices, faces, context order and the number of
    symbols, then one byte a symbol (mod 8), then the side ints (zigzag varints; 0 when missing)."""
    reader = _Input(data)
    n_components, n_isolated, n_faces = reader.varint(), reader.varint(), reader.varint()
    order, n_ops = reader.varint() % 7, reader.varint() % 4096
    ops = np.frombuffer(reader.rest()[:n_ops], np.uint8) % N_OPS
    reader.pos += len(ops)
    _, _, _, contexts = _side_int_layout(ops)
    side = np.array([max(-2 ** 40, min(2 ** 40, _zigzag(reader.varint()))) for _ in contexts], np.int64)
    if not len(ops) or n_faces > MAX_VARINT:
        return  # an empty string codes no traversal; a count this large is no header varint
    stream = clers_stream(min(n_components, len(ops)), n_isolated % 4096, n_faces, order, ops, side)
    with memory_bound(len(stream)):
        try:
            decoded = connectivity.decode_connectivity(stream)
        except CoddyacError:
            return
        _check_connectivity(decoded)


def fuzz_vertex_order(data: bytes) -> None:
    """``decode_vertex_order``: a varint picks the decoded connectivity (an
    :func:`order_contexts` entry), the rest is the stream."""
    reader = _Input(data)
    context = reader.choice(order_contexts())
    stream = reader.rest()
    with memory_bound(len(stream)):
        try:
            ids = connectivity.decode_vertex_order(stream, context.decoded, context.n_original,
                                                   complete=context.complete)
        except CoddyacError:
            return
        assert ids.shape == (context.decoded.n_decoded,)
        assert np.array_equal(ids < 0, context.decoded.is_dummy)
        _check_range(ids[ids >= 0], context.n_original)


def _int_contexts(n: int, n_contexts: int, pattern: int, block: int) -> np.ndarray:
    """Contexts of ``n`` values the way the format's callers lay them out: all 0, cycling (the
    extra faces), or in blocks (the basis columns: ``min(i // rows, n_contexts - 1)``)."""
    i = np.arange(n, dtype=np.int64)
    if pattern == 0:
        return np.zeros(n, np.int32)
    if pattern == 1:
        return (i % n_contexts).astype(np.int32)
    return np.minimum(i // max(block, 1), n_contexts - 1).astype(np.int32)


#: Most values the ints target asks for: its callers build the contexts from decoded data
#: that is already bounded by its stream, so the target need not test huge counts here (the
#: residual matrix, whose shape is bare header values, does).
MAX_FUZZ_INTS = 1 << 20


def fuzz_ints(data: bytes) -> None:
    """``decode_ints`` or ``decode_residual_matrix``: varints give the kind (0 ints, 1 residual
    matrix), then the count, the number of contexts and their layout, or the shape (M, N)."""
    reader = _Input(data)
    if reader.varint() % 2:
        rows, cols = reader.varint() % (1 << 20), reader.varint() % (1 << 20)
        stream = reader.rest()
        with memory_bound(len(stream)):
            try:
                out = entropy.decode_residual_matrix(stream, rows, cols)
            except CoddyacError:
                return
            assert out.shape == (rows, cols)
        return
    n, n_contexts = reader.varint() % MAX_FUZZ_INTS, reader.varint() % 256 + 1
    pattern, block = reader.varint() % 3, reader.varint()
    stream = reader.rest()
    with memory_bound(len(stream)):
        contexts = _int_contexts(n, n_contexts, pattern, block)
        try:
            out = entropy.decode_ints(stream, contexts, n_contexts)
        except CoddyacError:
            return
        assert out.shape == (n,)


def fuzz_symbols(data: bytes) -> None:
    """``decode_symbols``: varints give the count, the alphabet (2 to 256: every stream of the
    format has 2 symbols or more) and the context order (0 to 6, lowered until its models fit)."""
    reader = _Input(data)
    n = reader.varint() % (2 ** 40 + 1)
    alphabet, order = reader.varint() % 255 + 2, reader.varint() % 7
    while alphabet ** (order + 1) > 2 ** 24:
        order -= 1
    stream = reader.rest()
    with memory_bound(len(stream)):
        try:
            out = entropy.decode_symbols(stream, n, alphabet, order)
        except CoddyacError:
            return
        assert out.shape == (n,) and (n == 0 or int(out.max()) < alphabet)


def fuzz_columns(data: bytes) -> None:
    """``pca.storage.decode_columns`` (the quantized basis and mean of every cell): varints give
    the frames F (rows 3F), whether the columns are means (one a cell, all in context 0) or
    bases (each cell's columns in the contexts of their ranks), the cells C (1 to 16) and, for
    bases, each cell's columns (1 to 3F); the rest is the stream."""
    reader = _Input(data)
    frames = reader.varint() + 1
    means = reader.varint() % 2 == 1
    cells = reader.varint() % 16 + 1
    sizes = [1] * cells if means else [reader.varint() % (3 * frames) + 1 for _ in range(cells)]
    stream = reader.rest()
    if COLUMN_HEADER.size * sum(sizes) > len(stream):
        return  # decode_columns refuses it before anything; the ranks are not built for it
    ranks = np.zeros(cells, dtype=np.int64) if means else np.concatenate([np.arange(n) for n in sizes])
    with memory_bound(len(stream)):
        try:
            out = decode_columns(stream, 3 * frames, len(ranks), "basis", ranks)
        except CoddyacError:
            return
        assert out.shape == (3 * frames, len(ranks))


def fuzz_patch_blob(data: bytes) -> None:
    """One patch blob through ``tasks.patch_task``: a varint picks the patch (a
    :func:`patch_contexts` job: its archive version's decoder, sizes and, in version 5, its faces
    and owned vertices), the rest replaces its blob."""
    reader = _Input(data)
    job, n_vertices, n_basis = reader.choice(patch_contexts())
    blob = reader.rest()
    with memory_bound(len(blob)):
        try:
            patch = tasks.patch_task(replace(job, stored=blob))
        except CoddyacError:
            return
        assert patch.quantized.shape == (len(patch.owned), n_basis)
        _check_range(patch.owned, n_vertices)
        _check_range(patch.faces, n_vertices)


# ----------------------------------------------------------------------------- archive target
@dataclass(frozen=True)
class ArchivePart:
    """What an archive input replaces: a ``file`` as it is on disk, or, written the way a writer
    would (checksums made right, so that the change reaches the decoders), the ``header`` (JSON
    text), a ``stream`` of the 'streams' array, a ``patch`` blob of the 'patches' array, or one
    header ``field`` (a typed value, :func:`field_value`: byte mutations of JSON text seldom turn
    a count into a large one)."""

    kind: str
    name: str


@functools.cache
def _pristine_files(source: Path) -> dict[str, bytes]:
    return {f.relative_to(source).as_posix(): f.read_bytes() for f in sorted(source.rglob("*")) if f.is_file()}


def _raw_header(source: Path) -> dict:
    """The header as stored (with its stream spans), without its checksum."""
    header = dict(json.loads(_pristine_files(source)["zarr.json"])["attributes"][HEADER_KEY])
    header.pop("checksum")
    return header


@functools.cache
def archive_parts(source: Path) -> tuple[ArchivePart, ...]:
    """The parts of a golden archive an input may replace."""
    parts = [ArchivePart("file", name) for name in _pristine_files(source)] + [ArchivePart("header", "")]
    parts += [ArchivePart("stream", name) for name in sorted(_raw_header(source)["streams"])]
    patches = golden_contents(source).patches or ()
    parts += [ArchivePart("patch", str(p)) for p in range(len(patches))]
    # Last, so that adding kinds keeps the numbers of the parts above (regression inputs use them).
    return tuple(parts + [ArchivePart("field", name) for name in HEADER_FIELD_NAMES])


#: The header fields a ``field`` part may set: the format's, one in a nested object, one unknown.
HEADER_FIELD_NAMES = ("format_version", "profile", "frames", "vertices", "triangles", "basis_size", "step",
                      "basis_codec", "predictor", "mean", "streams", "error", "chunk_vertices", "patches",
                      "error.kg", "unknown", "polygons")
#: Kinds of value a ``field`` payload gives, by its first byte.
FIELD_KINDS = ("int", "float", "bool", "string", "null", "json", "absent")


def field_value(payload: bytes):
    """The value a ``field`` payload gives: its first byte picks a kind of :data:`FIELD_KINDS`;
    an int is the next 8 bytes (little-endian, signed), a float the next 8 (an IEEE double), a
    string or JSON (when it parses; else the text) the rest; ``absent`` removes the field
    (returned as the class :class:`_Absent`)."""
    kind = FIELD_KINDS[payload[0] % len(FIELD_KINDS)] if payload else "int"
    body = payload[1:]
    if kind == "int":
        return int.from_bytes(body[:8].ljust(8, b"\0"), "little", signed=True)
    if kind == "float":
        return float(np.frombuffer(body[:8].ljust(8, b"\0"), "<f8")[0])
    if kind == "bool":
        return bool(body[:1] and body[0] & 1)
    if kind == "string":
        return body.decode("utf-8", "replace")
    if kind == "json":
        try:
            return json.loads(body)
        except (ValueError, RecursionError):
            return body.decode("utf-8", "replace")
    return _Absent if kind == "absent" else None


class _Absent:
    """A ``field`` payload that removes its field."""


def field_payload(value) -> bytes:
    """A ``field`` payload that gives ``value`` back (the inverse of :func:`field_value`)."""
    if isinstance(value, bool):
        return bytes([FIELD_KINDS.index("bool"), int(value)])
    if isinstance(value, int):
        return bytes([FIELD_KINDS.index("int")]) + value.to_bytes(8, "little", signed=True)
    if isinstance(value, float):
        return bytes([FIELD_KINDS.index("float")]) + np.float64(value).tobytes()
    if isinstance(value, str):
        return bytes([FIELD_KINDS.index("string")]) + value.encode()
    if value is None:
        return bytes([FIELD_KINDS.index("absent")])
    return bytes([FIELD_KINDS.index("json")]) + json.dumps(value).encode()


def _header_field(header: dict, name: str):
    """``header[name]``, ``name`` "a.b" meaning ``header["a"]["b"]``; None when absent."""
    for key in name.split("."):
        header = header.get(key) if isinstance(header, dict) else None
    return header


def _with_field(header: dict, name: str, value) -> dict:
    """A copy of ``header`` with ``name`` set to ``value`` (removed when it is :class:`_Absent`)."""
    key, _, rest = name.partition(".")
    header = dict(header)
    if rest:
        inner = header.get(key)
        header[key] = _with_field(inner if isinstance(inner, dict) else {}, rest, value)
    elif value is _Absent:
        header.pop(key, None)
    else:
        header[key] = value
    return header


def archive_part_bytes(source: Path, part: ArchivePart) -> bytes:
    """The part's bytes in the golden archive (its input payload, for the seed corpus)."""
    if part.kind == "field":
        return field_payload(_header_field(_raw_header(source), part.name))
    if part.kind == "file":
        return _pristine_files(source)[part.name]
    if part.kind == "header":
        return _canonical(_raw_header(source))
    if part.kind == "stream":
        return golden_contents(source).streams[part.name]
    return golden_contents(source).patches[int(part.name)]


def _canonical(obj) -> bytes:
    """The header checksum's serialisation (FORMAT.md section 2)."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":")).encode()


def _with_checksum(header: dict) -> dict:
    header = {k: v for k, v in header.items() if k != "checksum"}
    return dict(header, checksum=f"{crc32c.crc32c(_canonical(header)):08x}")


def _root_json(header) -> bytes:
    return json.dumps({"attributes": {HEADER_KEY: header}, "zarr_format": 3, "node_type": "group"}).encode()


def _header_file(payload: bytes) -> bytes:
    """The root zarr.json for a header payload: JSON, its checksum made right (a non-object is
    stored as it is), or the payload itself when it is no JSON."""
    try:
        header = json.loads(payload)
    except (ValueError, RecursionError):  # invalid UTF-8 is a ValueError too
        return payload
    try:
        return _root_json(_with_checksum(header) if isinstance(header, dict) else header)
    except (ValueError, RecursionError):  # e.g. a number too long to print back
        return payload


def _crc_chunk(data: bytes) -> bytes:
    """A chunk as the archive's 'crc32c' codec stores it: the data, then its CRC32C."""
    return data + crc32c.crc32c(data).to_bytes(4, "little")


def _stream_files(source: Path, streams: dict[str, bytes]) -> dict[str, bytes]:
    """The files holding ``streams`` (name -> bytes, in the stored order): the 'streams' array,
    its metadata (the new length) and the header (new spans, checksum)."""
    header = _raw_header(source)
    names = sorted(streams, key=lambda name: header["streams"][name][0])
    offset, spans = 0, {}
    for name in names:
        spans[name] = [offset, len(streams[name])]
        offset += len(streams[name])
    meta = json.loads(_pristine_files(source)["streams/zarr.json"])
    meta["shape"] = [offset]
    meta["chunk_grid"]["configuration"]["chunk_shape"] = [offset]
    return {"zarr.json": _root_json(_with_checksum(dict(header, streams=spans))),
            "streams/zarr.json": json.dumps(meta).encode(),
            "streams/c/0": _crc_chunk(b"".join(streams[name] for name in names))}


def _patch_files(source: Path, p: int, blob: bytes) -> dict[str, bytes | None]:
    """The files holding ``blob`` as patch ``p``: its row's chunks (zstd, then CRC32C; None: a
    chunk the blob no longer reaches, deleted), and the patch index in the streams."""
    contents = golden_contents(source)
    lengths = patch_lengths(contents.streams["patch_index"], contents.header["patches"], "fuzz")
    old_chunks = -(-lengths[p] // PATCH_CHUNK_BYTES)
    lengths[p] = len(blob)
    files = _stream_files(source, dict(contents.streams, patch_index=patch_index(lengths)))
    zstd = Zstd(level=PATCH_ZSTD_LEVEL)
    n_chunks = -(-len(blob) // PATCH_CHUNK_BYTES)
    for j in range(max(n_chunks, old_chunks)):
        chunk = blob[j * PATCH_CHUNK_BYTES:(j + 1) * PATCH_CHUNK_BYTES]
        files[f"patches/c/{p}/{j}"] = _crc_chunk(zstd.encode(chunk.ljust(PATCH_CHUNK_BYTES, b"\0"))) \
            if j < n_chunks else None
    return files


def archive_files(source: Path, part: ArchivePart, payload: bytes) -> dict[str, bytes | None]:
    """The files (path in the archive -> new bytes, None to delete) that put ``payload`` in
    place of ``part``."""
    if part.kind == "file":
        return {part.name: payload}
    if part.kind == "header":
        return {"zarr.json": _header_file(payload)}
    if part.kind == "stream":
        return _stream_files(source, dict(golden_contents(source).streams, **{part.name: payload}))
    if part.kind == "field":
        header = _with_checksum(_with_field(_raw_header(source), part.name, field_value(payload)))
        return {"zarr.json": _root_json(header)}
    return _patch_files(source, int(part.name), payload)


class _ArchiveCopies:
    """Working copies of the golden archives in a temporary directory (removed at exit): an
    input rewrites a few files of one copy, which are put back afterwards."""

    def __init__(self):
        self.root = Path(tempfile.mkdtemp(prefix="coddyac-fuzz-"))
        atexit.register(shutil.rmtree, self.root, True)
        self.copies: dict[Path, Path] = {}

    def copy(self, source: Path) -> Path:
        if source not in self.copies:
            self.copies[source] = self.root / f"{source.parent.name}-{source.name}"
            shutil.copytree(source, self.copies[source])
        return self.copies[source]

    @staticmethod
    def write(work: Path, files: dict[str, bytes | None]) -> None:
        for name, data in files.items():
            path = work / name
            if data is None:
                path.unlink(missing_ok=True)
            else:
                path.parent.mkdir(parents=True, exist_ok=True)
                path.write_bytes(data)

    @staticmethod
    def restore(source: Path, work: Path, names) -> None:
        pristine = _pristine_files(source)
        _ArchiveCopies.write(work, {name: pristine.get(name) for name in names})


@functools.cache
def _copies() -> _ArchiveCopies:
    return _ArchiveCopies()


def _output_bytes(header: dict) -> int:
    """What decoding the archive this header describes legitimately holds at its peak: the
    (F, V, 3) float32 output and its float64 products, the (V, N) coefficients, the (3F, N) basis."""
    frames, vertices, basis = header["frames"], header["vertices"], header["basis_size"]
    return 4 * (3 * frames * vertices * 12 + vertices * basis * 8 + 3 * frames * basis * 8)


def fuzz_archive(data: bytes) -> None:
    """A whole archive directory: varints pick a golden archive and one of its
    :func:`archive_parts`, the rest replaces that part; then ``read_archive``, ``decoder.decode``
    and ``stored_bits`` (what ``inspect`` reads)."""
    reader = _Input(data)
    source = reader.choice(golden_archives())
    part = reader.choice(archive_parts(source))
    files = archive_files(source, part, reader.rest())
    copies = _copies()
    work = copies.copy(source)
    copies.write(work, files)
    try:
        size = sum(f.stat().st_size for f in work.rglob("*") if f.is_file())
        with memory_bound(size) as budget:
            try:
                contents = read_archive(work)
                vertices, faces = decoder.decode(contents)
                stored_bits(work, contents=contents)
            except CoddyacError:
                return
            h = contents.header
            # It decoded: the sizes its header declares are those of real streams.
            budget.allow(_output_bytes(h))
            assert vertices.shape == (h["frames"], h["vertices"], 3) and faces.shape == (h["triangles"], 3)
            _check_range(faces, h["vertices"])
            try:
                polygons = decoder.polygons(contents)
            except CoddyacError:
                return
            if polygons is not None:
                _check_polygons(polygons, len(faces), h["vertices"])
    finally:
        copies.restore(source, work, files)


def _check_polygons(polygons, n_triangles: int, n_vertices: int) -> None:
    """What every decoded set of polygons satisfies: sizes of 3 or more, as many corners as the
    triangles they are cut into take, every corner a vertex."""
    sizes, corners = polygons
    assert sizes.min() >= 3 and int(sizes.sum()) == len(corners) == n_triangles + 2 * len(sizes)
    _check_range(corners, n_vertices)


@functools.cache
def polygon_contexts() -> tuple[tuple, ...]:
    """(restored faces, vertex count, stream) of every golden archive of polygons."""
    out = []
    for path in golden_archives():
        contents = golden_contents(path)
        if "polygons" in contents.streams:
            out.append((restored_faces(contents, str(path)), contents.header["vertices"],
                        contents.streams["polygons"]))
    return tuple(out)


def fuzz_polygons(data: bytes) -> None:
    """``decode_polygons``: a varint picks the restored triangles (a :func:`polygon_contexts`
    entry), the rest is the stream."""
    reader = _Input(data)
    faces, n_vertices, _ = reader.choice(polygon_contexts())
    stream = reader.rest()
    with memory_bound(len(stream)):
        try:
            polygons = decode_polygons(stream, faces, n_vertices)
        except CoddyacError:
            return
        _check_polygons(polygons, len(faces), n_vertices)


#: Every target, by the name ``make fuzz TARGET=...`` and the tests use.
TARGETS = {
    "connectivity": fuzz_connectivity,
    "clers": fuzz_clers,
    "vertex_order": fuzz_vertex_order,
    "ints": fuzz_ints,
    "symbols": fuzz_symbols,
    "patch_blob": fuzz_patch_blob,
    "columns": fuzz_columns,
    "archive": fuzz_archive,
    "polygons": fuzz_polygons,
}
