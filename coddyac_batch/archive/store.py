"""Writing and reading archives (zarr v3 groups, on local disk or at an fsspec URL).

An archive is built by an :class:`ArchiveBuilder`: the patch blobs first (each written by the task
that coded it, through a picklable :class:`PatchWriter`), then the global streams and arrays, and
the root group's ``zarr.json`` with the header last, so a partial archive never opens as
complete. :func:`write_archive` builds a local one in a hidden temporary sibling directory and
renames it into place (:mod:`coddyac_batch.storage.atomic`). Every array carries a CRC32C codec; the
header attribute carries a CRC32C of its own canonical JSON.

Every read and write goes through :func:`~coddyac_batch.storage.remote.storage_call`: a failure of the
storage is retried, then raised as StorageError; any other failure of a read means bad bytes
(CorruptArchiveError) and a missing part stays IncompleteArchiveError.
"""

from __future__ import annotations

import functools
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import crc32c
import numpy as np
import zarr
from numcodecs import Zstd
from zarr.codecs import BytesCodec, Crc32cCodec, ZstdCodec

from coddyac_batch.archive.blob import BLOB_HEADER_MAX, blob_fields, patch_lengths, patch_spans, unpack_blob
from coddyac_batch.archive.format import (
    BASIS_CODECS,
    HEADER_KEY,
    LAYOUTS,
    PATCH_CHUNK_BYTES,
    PATCH_ROW_BYTES,
    PATCH_ZSTD_LEVEL,
    PREDICTORS,
    PROFILES,
    READABLE_VERSIONS,
    SEGMENT_FIELDS,
    SOURCE_KEY,
    SOURCE_TIME_LISTS,
    STREAM_NAMES,
    header_cells,
    segment_header,
    segment_stream,
    writer_version,
)
from coddyac_batch.codec.segments import Segment, check_layout
from coddyac_batch.errors import (
    CorruptArchiveError,
    FormatError,
    IncompleteArchiveError,
    OutputExistsError,
    StorageError,
    UnsupportedVersionError,
)
from coddyac_batch.storage.atomic import atomic_directory
from coddyac_batch.storage.remote import exists, filesystem, is_url, sizes, storage_call, url_options


@dataclass
class ArchiveContents:
    """Everything an archive holds.

    Attributes
    ----------
    header : dict -- the header fields of docs/FORMAT.md (without ``streams`` and ``checksum``,
        which the writer derives)
    streams : dict name -> bytes: its version's ``LAYOUTS[v].streams``, plus "basis" and "mean" when the basis
        codec is "quantized"
    basis : (3F, N) float64 or float32 array, or None when the basis is a stream
    mean : (3F,) float32 array, or None when there is no mean or it is a stream
    patches : where the version's patch blobs are an array (3 to 5): the blobs, a list of bytes
        (in memory), an :class:`ArchivePatches` (read from an archive on demand), or None when
        tasks already wrote them
    source : dict or None -- what the input said of itself (a USD or glTF reader's
        ``metadata``: its timing, file, prim, clip), kept in the attribute ``coddyac_source``
    """

    header: dict
    streams: dict
    basis: np.ndarray | None = None
    mean: np.ndarray | None = None
    path: str | None = field(default=None, compare=False)
    patches: object = field(default=None, compare=False)
    #: What decoding derives from the streams that several views share (version 8: the mesh and
    #: its partitions, the same for every segment), filled by the readers.
    derived: dict = field(default_factory=dict, compare=False, repr=False)
    source: dict | None = None


def _canonical(obj) -> bytes:
    return json.dumps(obj, sort_keys=True, separators=(",", ":")).encode()


def _header_checksum(header: dict) -> str:
    return f"{crc32c.crc32c(_canonical(header)):08x}"


#: Metadata is written without indentation: it counts in the archive's rate.
_COMPACT = {"json_indent": None}


def _array(group, name: str, data: np.ndarray):
    # overwrite: a retried write replaces what the failed try left.
    arr = group.create_array(name, shape=data.shape, dtype=data.dtype, chunks=data.shape,
                             compressors=[Crc32cCodec()], filters=None, fill_value=0, overwrite=True)
    arr[...] = data
    return arr


def _store_location(root, storage_options):
    """What zarr opens for ``root`` (a local path or an fsspec URL) and the options it needs."""
    return str(root), url_options(root, storage_options)


def _corrupt(message: str):
    """What a failed read that is not the storage's failure means: the bytes are bad."""
    return lambda exc: CorruptArchiveError(f"{message} ({exc})")


class PatchWriter:
    """Writes patch blobs into the 'patches' array of an archive being built. Picklable (a
    location and options), so the task that coded a patch writes it wherever it runs."""

    def __init__(self, root, storage_options: dict | None = None, first: int = 0):
        self.root = str(root)
        self.storage_options = storage_options
        self.first = first

    def at(self, first: int) -> PatchWriter:
        """A writer whose patch p is row ``first + p`` (version 8: a segment's run of rows)."""
        return PatchWriter(self.root, self.storage_options, first)

    def __call__(self, p: int, blob: bytes) -> int:
        """Write ``blob`` as patch ``p``; returns its length (what the patch index lists)."""
        p = self.first + p
        if len(blob) > PATCH_ROW_BYTES:
            raise FormatError(f"patch {p}: {len(blob)} bytes is more than an archive holds per patch "
                              f"({PATCH_ROW_BYTES}); use smaller patches (--chunk-vertices)")
        path, options = _store_location(self.root, self.storage_options)

        def write():
            # zarr skips a chunk equal to the fill value (a blob of zero bytes), which the
            # reader's completeness check would take for a missing patch.
            with zarr.config.set({"array.write_empty_chunks": True}):
                arr = zarr.open_array(f"{path}/patches", mode="r+", storage_options=options)
                if len(blob):
                    arr[p, :len(blob)] = np.frombuffer(blob, dtype=np.uint8)

        storage_call(write, self.root, f"writing patch {p}")
        return len(blob)


class ArchiveBuilder:
    """An archive under construction at ``root`` (an empty local directory or a URL prefix):
    :meth:`start` once the patch count is known, the patches through the writer it returns,
    then :meth:`finish`, which writes the header last."""

    def __init__(self, root, storage_options: dict | None = None):
        self.root = str(root)
        self.storage_options = storage_options

    def start(self, n_patches: int) -> PatchWriter:
        """Create the 'patches' array (kept as it is when a resumed job already made it)."""
        path, options = _store_location(self.root, self.storage_options)
        _remove_partial_writes(self.root)
        try:
            arr = storage_call(functools.partial(zarr.open_array, f"{path}/patches", mode="r",
                                                 storage_options=options), self.root, "array 'patches'")
        except StorageError:  # not a sign that it is absent: recreating it would lose the patches
            raise
        except Exception:  # absent (the usual case) or unreadable: made afresh below
            arr = None
        # At least as many rows: a segmented archive makes room for what its segments could
        # need, and the header it finishes with cuts the array to the rows they used.
        if arr is not None and arr.shape[0] >= n_patches and arr.shape[1:] == (PATCH_ROW_BYTES,) \
                and arr.chunks == (1, PATCH_CHUNK_BYTES):
            return PatchWriter(self.root, self.storage_options)
        with zarr.config.set(_COMPACT):
            create = functools.partial(
                zarr.create_array, f"{path}/patches", shape=(n_patches, PATCH_ROW_BYTES), dtype=np.uint8,
                chunks=(1, PATCH_CHUNK_BYTES), fill_value=0, filters=None,
                compressors=[ZstdCodec(level=PATCH_ZSTD_LEVEL), Crc32cCodec()],
                storage_options=options, overwrite=True)
            storage_call(create, self.root, "creating array 'patches'")
        return PatchWriter(self.root, self.storage_options)

    def finish(self, contents: ArchiveContents) -> None:
        """The global streams and arrays, then the group with its header (all of it written
        again when the storage fails: every write replaces what it finds)."""
        storage_call(functools.partial(self._write_globals, contents), self.root,
                     "writing the streams and the header")

    def _write_globals(self, contents: ArchiveContents) -> None:
        path, options = _store_location(self.root, self.storage_options)
        with zarr.config.set(_COMPACT):
            group = zarr.open_group(path, mode="a", storage_options=options)
            # The fixed names in their order, then version 8's segments' in theirs.
            names = [name for name in STREAM_NAMES if name in contents.streams] + \
                [name for name in contents.streams if name not in STREAM_NAMES]
            blob = b"".join(contents.streams[name] for name in names)
            offsets, start = {}, 0
            for name in names:
                offsets[name] = [start, len(contents.streams[name])]
                start += len(contents.streams[name])
            _array(group, "streams", np.frombuffer(blob, dtype=np.uint8))
            if contents.basis is not None:
                _array(group, "basis", np.ascontiguousarray(contents.basis))
            if contents.mean is not None:
                _array(group, "mean", np.ascontiguousarray(contents.mean, dtype=np.float32))
            if "segments" in contents.header:
                # Cut to the rows the segments used (it was made with room for their most).
                patches = group["patches"]
                if patches.shape[0] != contents.header["patches"]:
                    patches.resize((contents.header["patches"], PATCH_ROW_BYTES))
            version = writer_version("segments" in contents.header, "polygons" in contents.streams)
            header = dict(contents.header, format_version=version, streams=offsets)
            group.attrs[HEADER_KEY] = dict(header, checksum=_header_checksum(header))
            if contents.source:
                group.attrs[SOURCE_KEY] = compact_source(contents.source)


def _remove_partial_writes(root) -> None:
    """Delete what a killed job's chunk writes left: zarr writes a local chunk to a temporary
    'NAME.<hex>.partial' and renames it, so a job killed in between leaves that file behind, and
    the archive a resumed job completes would carry it."""
    if is_url(root) or not Path(root).is_dir():
        return

    def remove():
        for leftover in Path(root).rglob("*.partial"):
            leftover.unlink(missing_ok=True)

    storage_call(remove, root, "removing a killed job's partial writes")


def write_archive(path, contents: ArchiveContents, overwrite: bool = False) -> Path:
    """Write ``contents`` (with its patch blobs in memory) as an archive directory at ``path``.

    Raises
    ------
    OutputExistsError
        When ``path`` exists and ``overwrite`` is false.
    """
    target = Path(path)
    if target.exists() and not overwrite:
        raise OutputExistsError(f"{target}: output exists (use --overwrite to replace it)")
    with atomic_directory(target, overwrite=overwrite) as tmp:
        build(tmp, contents)
    return target


def build(root, contents: ArchiveContents, storage_options: dict | None = None) -> None:
    """Write a whole archive whose blobs are in memory at ``root`` (empty directory or URL)."""
    builder = ArchiveBuilder(root, storage_options)
    writer = builder.start(len(contents.patches))
    for p, blob in enumerate(contents.patches):
        writer(p, blob)
    builder.finish(contents)


class ArchivePatches:
    """The patch blobs of an archive's 'patches' array (versions 3 to 5), read one at a time on demand. Picklable (a
    location, options and the lengths), so a decoding task reads its own patch."""

    def __init__(self, root, storage_options, lengths: list[int], first: int = 0):
        self.root = str(root)
        self.storage_options = storage_options
        self.lengths = lengths
        self.first = first  # the row of blob 0 (version 8: a segment's patches are a run of rows)
        self._array = None  # opened on the first read, in the process that reads
        self._direct = None

    def rows(self, first: int, count: int) -> ArchivePatches:
        """The blobs ``first .. first + count - 1`` of these, as blobs 0 .. count - 1."""
        return ArchivePatches(self.root, self.storage_options, self.lengths[first:first + count], self.first + first)

    def __getstate__(self) -> dict:
        return dict(self.__dict__, _array=None, _direct=None)

    def __len__(self) -> int:
        return len(self.lengths)

    def _patches(self):
        # Opening parses the array's metadata: once, not once a patch (archives of many cells
        # have a patch a cell).
        if self._array is None:
            path, options = _store_location(self.root, self.storage_options)
            self._array = zarr.open_array(f"{path}/patches", mode="r", storage_options=options)
            self._direct = None if is_url(self.root) else _DirectChunks.of(Path(self.root) / "patches", self._array)
        return self._array

    def read(self, p: int, limit: int | None = None) -> bytes:
        """Patch ``p``'s blob (only its first ``limit`` bytes when given)."""
        length = self.lengths[p] if limit is None else min(limit, self.lengths[p])
        if length == 0:
            return b""
        row = self.first + p

        def read():
            array = self._patches()
            if self._direct is not None:
                return self._direct.read(row, length, f"{self.root}: patch {row}")
            return array[row, :length].tobytes()

        return storage_call(read, self.root, f"patch {row}", _corrupt(f"{self.root}: patch {row} is corrupt"))

    def __getitem__(self, p: int) -> bytes:
        return self.read(p)


class _DirectChunks:
    """The rows of a local 'patches' array of the documented codecs (bytes, zstd, crc32c; FORMAT.md
    section 1) read as files: zarr-python 3.1 spends about 0.4 ms of scheduling on each chunk it
    reads (zarr-python PR 3885), more than decoding a whole small patch, and an archive of
    cells reads a chunk a cell. Arrays of any other codecs are read through zarr."""

    def __init__(self, base: Path, array, width: int):
        self.base, self.array, self.width = base, array, width
        self.zstd = Zstd()

    @classmethod
    def of(cls, base: Path, array) -> _DirectChunks | None:
        kinds = [type(codec) for codec in array.metadata.codecs]
        if array.dtype != np.uint8 or kinds != [BytesCodec, ZstdCodec, Crc32cCodec]:
            return None
        return cls(base, array, array.chunks[1])

    def read(self, p: int, length: int, what: str) -> bytes:
        parts = []
        for j in range(-(-length // self.width)):
            key = self.array.metadata.encode_chunk_key((p, j))
            try:
                stored = _chunk_file_bytes(self.base / key)
            except FileNotFoundError:
                raise IncompleteArchiveError(f"{what} is missing (array 'patches' chunk {p}/{j})") from None
            payload, checksum = stored[:-4], stored[-4:]
            if len(stored) < 4 or crc32c.crc32c(payload).to_bytes(4, "little") != checksum:
                raise CorruptArchiveError(f"{what} is corrupt (chunk {p}/{j} fails its checksum)")
            declared = _zstd_content_size(payload)
            if declared != self.width:  # checked before decoding: a frame may claim any size
                raise CorruptArchiveError(f"{what} is corrupt (chunk {p}/{j} declares {declared} bytes, "
                                          f"not {self.width})")
            parts.append(self.zstd.decode(payload, out=np.empty(self.width, dtype=np.uint8)))
        return b"".join(parts)[:length]


def _zstd_content_size(frame: bytes) -> int | None:
    """The content size a zstd frame's header declares (RFC 8878, 3.1.1.1), None where the frame
    is not one or declares none."""
    if len(frame) < 6 or frame[:4] != b"\x28\xb5\x2f\xfd":
        return None
    descriptor = frame[4]
    size_flag, single_segment, dictionary_flag = descriptor >> 6, (descriptor >> 5) & 1, descriptor & 3
    at = 5 + (0 if single_segment else 1) + (0, 1, 2, 4)[dictionary_flag]
    width = (1 if single_segment else 0, 2, 4, 8)[size_flag]
    if width == 0 or len(frame) < at + width:
        return None
    size = int.from_bytes(frame[at:at + width], "little")
    return size + 256 if width == 2 else size


def _chunk_file_bytes(path: Path) -> bytes:
    """A chunk file's bytes (one place, where tests inject the storage's failures)."""
    return path.read_bytes()


def _open_group(path, storage_options=None):
    if not exists(path, storage_options):
        raise FormatError(f"{path}: no such archive")
    metadata = f"{path}/zarr.json"
    if not (exists(metadata, storage_options) if is_url(path) else
            storage_call((path / "zarr.json").is_file, metadata, "looking it up")):
        raise FormatError(f"{path}: not a coddyac archive (no zarr.json)")
    # zarr raises several types for unreadable metadata: all of them mean bad bytes.
    return storage_call(functools.partial(zarr.open_group, str(path), mode="r",
                                          storage_options=url_options(path, storage_options)),
                        path, "zarr.json", _corrupt(f"{metadata}: unreadable group metadata"))


def _read_header(path: Path, group) -> dict:
    try:
        raw = group.attrs.get(HEADER_KEY)
    except Exception as exc:
        raise CorruptArchiveError(f"{path}/zarr.json: unreadable attributes ({exc})") from None
    if not isinstance(raw, dict):
        raise FormatError(f"{path}: not a coddyac archive (no '{HEADER_KEY}' attribute)")
    header = dict(raw)
    stored = header.pop("checksum", None)
    version = header.get("format_version")
    if not isinstance(version, int) or isinstance(version, bool):
        raise FormatError(f"{path}: header field 'format_version' is missing or not an int")
    if version not in READABLE_VERSIONS:
        raise UnsupportedVersionError(
            f"{path}: format version {version} is not supported (this reader knows {list(READABLE_VERSIONS)})")
    if stored != _header_checksum(header):
        raise CorruptArchiveError(f"{path}/zarr.json: header checksum mismatch")
    fields = LAYOUTS[version].header
    for key, kind in fields.items():
        value = header.get(key)
        ok = isinstance(value, kind) or (kind is float and isinstance(value, int))
        if not ok or isinstance(value, bool) and kind is not bool:
            raise FormatError(f"{path}: header field '{key}' is missing or not a {kind.__name__}")
        if kind is float:
            # JSON may spell a number as an integer: integer coefficients times an integer step
            # would stay integers (and overflow), and one beyond every float has no value at all.
            try:
                header[key] = float(value)
            except OverflowError:
                raise FormatError(f"{path}: header field '{key}' is out of range") from None
    target = header.get("target")  # optional: what the compress was asked for (FORMAT.md)
    if target is not None and not (isinstance(target, dict) and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in target.values())):
        raise FormatError(f"{path}: header field 'target' is not an object of numbers")
    if header["profile"] not in PROFILES or header["basis_codec"] not in BASIS_CODECS:
        raise FormatError(f"{path}: header has an unknown profile or basis_codec")
    if "segments" in fields:
        _check_segments(path, header)
    else:
        _check_coding(path, header, version)
    if "polygons" in fields and not 1 <= header["polygons"] <= header["triangles"]:
        raise FormatError(f"{path}: header field 'polygons' is {header['polygons']}, not 1 to the "
                          f"{header['triangles']} triangles they are cut into")
    return header


def _check_coding(path, header: dict, version: int, where: str = "header") -> None:
    """The predictor, cells, counts and steps of a header (version 8: of one segment's)."""
    if header["predictor"] not in PREDICTORS:
        raise FormatError(f"{path}: {where} has an unknown predictor")
    if header["predictor"] not in LAYOUTS[version].predictors:
        raise CorruptArchiveError(f"{path}: predictor {header['predictor']!r} appears from format version 6 on, "
                                  f"this archive is version {version}")
    if "cells" in LAYOUTS[version].header:
        _check_cells(path, header)
    counts = [header[k] for k in ("frames", "vertices", "basis_size")] + \
        [header[k] for k in ("patches", "chunk_vertices") if k in LAYOUTS[version].header]
    if min(counts) < 1 or header["basis_size"] > 3 * header["frames"] or header["triangles"] < 0 \
            or not all(0 < cell.step < float("inf") for cell in header_cells(header)):
        raise FormatError(f"{path}: {where} counts or step out of range")


def _check_segments(path, header: dict) -> None:
    """A version-8 header's 'segments': each entry's fields, each segment's coding as a
    version-7 header's, the frames they cover and the totals the header states."""
    entries = header["segments"]
    if not entries or not all(isinstance(e, dict) for e in entries):
        raise FormatError(f"{path}: header field 'segments' is not a list of objects")
    for k, entry in enumerate(entries):
        for key, kind in SEGMENT_FIELDS.items():
            value = entry.get(key)
            if not isinstance(value, kind) or isinstance(value, bool):
                raise FormatError(f"{path}: header field 'segments[{k}].{key}' is missing or not a {kind.__name__}")
        # Checked before the segment's header is derived from them (its basis_size is their largest).
        entry["cells"] = _cell_triples(path, entry["cells"], f"segments[{k}].cells")
        view = segment_header(header, k)
        _check_coding(path, view, 7, f"segment {k}")
        entry["cells"] = view["cells"]
    if header["basis_codec"] != "quantized":
        raise FormatError(f"{path}: a segmented archive codes its bases ('quantized'), not {header['basis_codec']}")
    problem = check_layout([Segment(e["first"], e["frames"]) for e in entries], header["frames"])
    if problem:
        raise FormatError(f"{path}: header field 'segments': {problem}")
    if sum(e["patches"] for e in entries) != header["patches"] or \
            max(c[1] for e in entries for c in e["cells"]) != header["basis_size"]:
        raise FormatError(f"{path}: header field 'segments' covers {sum(e['patches'] for e in entries)} patches, "
                          f"the header says {header['patches']} (or its basis_size is not the largest)")
    if min(header[k] for k in ("frames", "vertices", "patches")) < 1 or header["triangles"] < 0:
        raise FormatError(f"{path}: header counts out of range")


def _cell_triples(path, cells, field: str = "cells") -> list:
    """A header's list of [patches, basis_size, step] triples (counts at least 1), checked, with
    the steps as floats."""
    triples = isinstance(cells, list) and all(
        isinstance(c, list) and len(c) == 3 and all(isinstance(v, int) and not isinstance(v, bool) for v in c[:2])
        and isinstance(c[2], (int, float)) and not isinstance(c[2], bool) for c in cells)
    if not cells or not triples or min(min(c[0], c[1]) for c in cells) < 1:
        raise FormatError(f"{path}: header field '{field}' is not a list of [patches, basis_size, step]")
    try:
        return [[c[0], c[1], float(c[2])] for c in cells]
    except OverflowError:
        raise FormatError(f"{path}: header field '{field}' has a step out of range") from None


def _check_cells(path, header: dict) -> None:
    """A version-7 header's 'cells': [patches, basis_size, step] triples whose runs cover the
    patches, whose largest basis is the header's basis_size, and of which the float codecs (one
    plain basis array) allow one. Steps become floats, as every float field does."""
    cells = header["cells"] = _cell_triples(path, header["cells"])
    if sum(c[0] for c in cells) != header["patches"] or max(c[1] for c in cells) != header["basis_size"]:
        raise FormatError(f"{path}: header field 'cells' covers {sum(c[0] for c in cells)} patches with at most "
                          f"{max(c[1] for c in cells)} basis vectors, the header says {header['patches']} and "
                          f"{header['basis_size']}")
    if header["basis_codec"] != "quantized" and len(cells) != 1:
        raise FormatError(f"{path}: a {header['basis_codec']} basis is one array: it has one cell, "
                          f"not {len(cells)}")


def _member(path, group, name: str):
    """The array ``name`` of an archive's group, its metadata read."""
    def unreadable(exc):
        if isinstance(exc, KeyError):
            return IncompleteArchiveError(f"{path}: array '{name}' is missing")
        return CorruptArchiveError(f"{path}/{name}/zarr.json: unreadable array metadata ({exc})")

    return storage_call(lambda: group[name], path, f"array '{name}'", unreadable)


def _read_array(path: Path, group, name: str, storage_options: dict | None = None) -> np.ndarray:
    arr = _member(path, group, name)
    corrupt = _corrupt(f"{path}: array '{name}' is corrupt")
    if storage_call(lambda: arr.nchunks_initialized, path, f"array '{name}'", corrupt) != arr.nchunks:
        raise IncompleteArchiveError(f"{path}: array '{name}' has missing chunks")
    # No checksum covers the shape zarr.json declares: before anything that size is allocated, it
    # must be what the one stored chunk holds (its bytes, then 4 of crc32c).
    stored = _chunk_bytes(path, name, f"{name}/c/" + "/".join(["0"] * arr.ndim), storage_options)
    if tuple(arr.chunks) != tuple(arr.shape) or stored != arr.nbytes + CRC_BYTES:
        raise CorruptArchiveError(f"{path}: array '{name}' declares shape {arr.shape} {arr.dtype} "
                                  f"({arr.nbytes} bytes), but its chunk holds {stored - CRC_BYTES}")
    return storage_call(lambda: arr[...], path, f"array '{name}'", corrupt)


#: What the crc32c codec appends to a chunk.
CRC_BYTES = 4


def _chunk_bytes(root, name: str, key: str, storage_options: dict | None) -> int:
    """Size on the storage of the chunk ``key`` (e.g. 'streams/c/0') of array ``name``."""
    if is_url(root):
        fs, path = filesystem(str(root), storage_options)
        return storage_call(lambda: int(fs.size(f"{path.rstrip('/')}/{key}")), root, f"array '{name}'")
    return storage_call(lambda: (Path(root) / key).stat().st_size, root, f"array '{name}'")


def _location(path):
    return str(path) if is_url(path) else Path(path)


def read_archive(path, storage_options: dict | None = None) -> ArchiveContents:
    """Read and check an archive (every checksum, every part present); ``path`` may be an fsspec
    URL, opened with ``storage_options``.

    Raises
    ------
    FormatError and its subclasses, naming the part at fault.
    """
    root = _location(path)
    group = _open_group(root, storage_options)
    header = _read_header(root, group)
    blob = _read_array(root, group, "streams", storage_options)
    if blob.dtype != np.uint8 or blob.ndim != 1:
        raise FormatError(f"{root}: array 'streams' must be 1-D uint8")
    blob = blob.tobytes()
    quantized = header["basis_codec"] == "quantized"
    layout = LAYOUTS[header["format_version"]]
    expected = list(layout.streams) + (basis_streams(header) if quantized else [])
    if sorted(header["streams"]) != sorted(expected):
        raise FormatError(f"{root}: header field 'streams' lists {sorted(header['streams'])}, "
                          f"expected {sorted(expected)}")
    streams = {}
    for name in expected:
        span = header["streams"][name]
        if not (isinstance(span, list) and len(span) == 2 and all(isinstance(v, int) and v >= 0 for v in span)
                and span[0] + span[1] <= len(blob)):
            raise FormatError(f"{root}: header field 'streams.{name}' does not fit the streams array")
        streams[name] = blob[span[0]:span[0] + span[1]]
    basis = mean = None
    frames, n = header["frames"], header["basis_size"]
    if not quantized:
        basis = _read_array(root, group, "basis", storage_options)
        if basis.shape != (3 * frames, n) or basis.dtype != np.dtype(header["basis_codec"]):
            raise FormatError(f"{root}: array 'basis' has shape {basis.shape} {basis.dtype}, "
                              f"expected ({3 * frames}, {n}) {header['basis_codec']}")
        if header["mean"]:
            mean = _read_array(root, group, "mean", storage_options)
            if mean.shape != (3 * frames,) or mean.dtype != np.float32:
                raise FormatError(f"{root}: array 'mean' has shape {mean.shape} {mean.dtype}, "
                                  f"expected ({3 * frames},) float32")
    patches = _patches(root, group, header, streams, storage_options) if layout.patch_blobs == "array" else None
    header = {k: v for k, v in header.items() if k != "streams"}
    return ArchiveContents(header=header, streams=streams, basis=basis, mean=mean, path=str(root),
                           patches=patches, source=_read_source(root, group))


def compact_source(source: dict) -> dict:
    """``source`` as the attribute stores it: a uniform list of frame times (for every frame:
    long sequences have many) as {"start", "step", "count"}, the list itself otherwise."""
    out = dict(source)
    for key in SOURCE_TIME_LISTS:
        times = out.get(key)
        if isinstance(times, list) and len(times) > 2:
            start, step = float(times[0]), float(times[1]) - float(times[0])
            uniform = np.arange(len(times)) * step + start
            if step > 0 and np.allclose(times, uniform, rtol=0, atol=1e-9 * max(1.0, abs(step))):
                out[key] = {"start": start, "step": step, "count": len(times)}
    return out


def _read_source(root, group) -> dict | None:
    """The ``coddyac_source`` attribute with its time lists expanded, or None when absent."""
    raw = group.attrs.get(SOURCE_KEY)
    if raw is None:
        return None
    if not isinstance(raw, dict):
        raise FormatError(f"{root}: attribute '{SOURCE_KEY}' must be a JSON object")
    source = dict(raw)
    for key in SOURCE_TIME_LISTS:
        value = source.get(key)
        if isinstance(value, dict):
            try:
                start, step, count = float(value["start"]), float(value["step"]), int(value["count"])
            except (KeyError, TypeError, ValueError):
                raise FormatError(f"{root}: attribute '{SOURCE_KEY}.{key}' must be a list or "
                                  "{start, step, count}") from None
            if not (math.isfinite(start) and math.isfinite(step) and 0 <= count <= 1 << 31):
                raise FormatError(f"{root}: attribute '{SOURCE_KEY}.{key}' holds a bad start, step or count")
            source[key] = (np.arange(count) * step + start).tolist()
        elif value is not None and not (isinstance(value, list) and
                                        all(isinstance(t, (int, float)) and not isinstance(t, bool) for t in value)):
            raise FormatError(f"{root}: attribute '{SOURCE_KEY}.{key}' must be a list of numbers")
    return source


def basis_streams(header: dict) -> list[str]:
    """The names of the streams holding a quantized basis and mean: 'basis' and 'mean', or in
    version 8 each segment's ('basis.0', 'mean.0', 'basis.1', ...)."""
    names = ["basis"] + (["mean"] if header["mean"] else [])
    if "segments" not in header:
        return names
    return [segment_stream(name, k) for k in range(len(header["segments"])) for name in names]


def _patches(root, group, header: dict, streams: dict, storage_options) -> ArchivePatches:
    """The 'patches' array, checked: its shape and codecs' layout, and every chunk
    that the patch index says holds bytes present (the CRC of each is checked when read)."""
    lengths = patch_lengths(streams["patch_index"], header["patches"], str(root))
    arr = _member(root, group, "patches")
    if arr.dtype != np.uint8 or arr.ndim != 2 or arr.shape[0] != header["patches"] \
            or arr.chunks[0] != 1 or max(lengths, default=0) > arr.shape[1]:
        raise FormatError(f"{root}: array 'patches' has shape {arr.shape} {arr.dtype} and chunks {arr.chunks}, "
                          f"which do not hold {header['patches']} patches of up to {max(lengths, default=0)} bytes")
    chunk = arr.chunks[1]
    present = _chunk_keys(root, storage_options)
    for p, length in enumerate(lengths):
        for j in range(-(-length // chunk)):
            if f"{p}/{j}" not in present:
                raise IncompleteArchiveError(f"{root}: patch {p} is missing (array 'patches' chunk {p}/{j})")
    return ArchivePatches(root, storage_options, lengths)


def _chunk_keys(root, storage_options) -> set[str]:
    """Keys 'p/j' of the chunks of the 'patches' array that exist."""
    if is_url(root):
        return {name[len("patches/c/"):] for name in sizes(str(root), storage_options)
                if name.startswith("patches/c/")}
    base = Path(root) / "patches" / "c"

    def listing():
        if not base.is_dir():
            return set()
        return {f.relative_to(base).as_posix() for f in base.glob("*/*") if f.is_file()}

    return storage_call(listing, root, "listing array 'patches'")


def stored_bits(path, storage_options: dict | None = None, contents: ArchiveContents | None = None) -> dict:
    """Bits on disk of each part: basis, mean, residuals, connectivity (including the polygon
    stream, versions 9 and 10), order (including which vertices each patch owns and its ghosts)
    and other (metadata, checksums, patch headers), the total, the number of ghost vertices (what
    cutting into patches costs), and, apart, the polygon stream's bits ("polygons", 0 without)."""
    root = _location(path)
    if is_url(root):
        total = sum(sizes(root, storage_options).values())
    else:
        total = storage_call(lambda: sum(p.stat().st_size for p in root.rglob("*") if p.is_file()),
                             root, "listing its files")
    group = _open_group(root, storage_options)
    header = _read_header(root, group)

    def chunk_payload(name):
        try:
            return int(_member(root, group, name).nbytes)
        except IncompleteArchiveError:  # an array this archive does not have
            return 0

    stream_bytes = {name: header["streams"].get(name, [0, 0])[1] for name in STREAM_NAMES}
    for name, (_, length) in header["streams"].items():  # version 8: 'basis.k', 'mean.k'
        if name not in STREAM_NAMES:
            stream_bytes[name.split(".")[0]] += length
    parts = {name: 8 * stream_bytes[name] for name in ("connectivity", "order", "residuals", "basis", "mean")}
    # Which triangles form each polygon is connectivity too.
    parts["connectivity"] += 8 * stream_bytes["polygons"]
    parts["basis"] += 8 * chunk_payload("basis")
    parts["mean"] += 8 * chunk_payload("mean")
    ghosts = 0
    version = header["format_version"]
    if LAYOUTS[version].patch_blobs:
        # The caller may already have read (and checked) the archive: do not read it twice.
        contents = contents if contents is not None else read_archive(root, storage_options)
        for fields in _blob_headers(contents, version, str(root)):
            parts["connectivity"] += 8 * fields.get("connectivity_bytes", 0)
            # Which vertices a patch owns, and its ghosts, are vertex-identity information too.
            parts["order"] += 8 * sum(fields.get(f"{name}_bytes", 0)
                                      for name in ("order", "owned", "ghosts", "ghost_flags"))
            parts["residuals"] += 8 * fields["residuals_bytes"]
            ghosts += fields["ghosts"]
    parts["other"] = 8 * total - sum(parts.values())
    parts["total"] = 8 * total
    parts["ghost_vertices"] = ghosts
    parts["polygons"] = 8 * stream_bytes["polygons"]
    return parts


def _blob_headers(contents: ArchiveContents, version: int, what: str):
    """The header fields of every patch blob (from the 'patches' array, only each blob's first bytes are read)."""
    if LAYOUTS[version].patch_blobs == "stream":
        blob = contents.streams["patches"]
        for offset, length in patch_spans(contents.streams["patch_index"], contents.header["patches"], len(blob), what):
            yield unpack_blob(blob[offset:offset + length], what, version)[0]
        return
    patches = contents.patches
    for p in range(len(patches)):
        head = patches.read(p, BLOB_HEADER_MAX) if isinstance(patches, ArchivePatches) else patches[p][:BLOB_HEADER_MAX]
        yield blob_fields(head, f"{what}: patch {p}", version)
