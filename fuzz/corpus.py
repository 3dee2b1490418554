"""Seed inputs of every fuzz target: valid streams of the golden archives (tests/fixtures/vN) and
of small generated meshes, each behind the parameter prefix that makes its target decode it.

``python -m fuzz.corpus DIR [TARGET ...]`` writes them to ``DIR/<target>/seed-<hash>`` (what
``make fuzz`` gives atheris), with the regression inputs of ``tests/fuzz/regressions``; the
Hypothesis tests mutate them in memory.
"""

from __future__ import annotations

import argparse
import functools
import hashlib
from pathlib import Path

import numpy as np

from coddyac_batch import connectivity, entropy
from coddyac_batch.archive.blob import unpack_blob
from coddyac_batch.archive.format import header_cells
from coddyac_batch.codec import readers
from coddyac_batch.common.varint import get_varint
from coddyac_batch.connectivity._constants import (
    N_INT_CTX,
    N_OPS,
    ORDER_CLASSES,
    ORDER_MODE_ABS,
    ORDER_MODE_PREV,
    ORDER_MODE_PREV2,
)
from coddyac_batch.connectivity.codec import _header, _parse_header
from coddyac_batch.connectivity.traversal import _side_int_layout
from coddyac_batch.connectivity.vertex_order import _encode_mode, _encode_recent
from coddyac_batch.pca.storage import COLUMN_HEADER, MAX_CONTEXTS
from coddyac_batch.testing import strategies as ms

from .targets import (
    TARGETS,
    archive_part_bytes,
    archive_parts,
    golden_archives,
    golden_contents,
    golden_views,
    order_contexts,
    params,
    patch_contexts,
    polygon_contexts,
)


def _generated_meshes():
    """Small meshes with every feature the connectivity coder has: handles (M), boundaries (D),
    fins, flipped, degenerate and duplicate faces (extra faces), isolated vertices."""
    rng = np.random.default_rng(9)
    messy, n = ms.concat(ms.multi_torus(2), ms.grid(4, 3), ms.touching_at_vertex(ms.octahedron(), ms.icosahedron()),
                         ms.moebius_strip(5))
    messy, n = ms.add_fins(messy, n, rng, 2)
    messy = ms.add_duplicates(ms.add_degenerate(ms.flip_faces(messy, rng, 0.1), n, rng, 2), rng, 2)
    messy, n = ms.shuffle_vertices(*ms.add_isolated(messy, n, rng, 3), rng)
    return [ms.octahedron(), ms.grid(4, 3), ms.grid_torus(6, 4), ms.subdivide(*ms.grid_torus(4, 3), times=1),
            (messy, n)]


def with_clers_order(stream: bytes, order: int) -> bytes:
    """The same connectivity stream with its CLERS symbols recoded at context ``order``."""
    values, pos = _parse_header(stream)
    clers = stream[pos:pos + values["clers_bytes"]]
    symbols = entropy.decode_symbols(clers, values["n_symbols"], N_OPS, values["clers_order"])
    recoded = entropy.encode_symbols(symbols, N_OPS, order)
    rest = stream[pos + values["clers_bytes"]:]
    return _header(dict(values, clers_order=order, clers_bytes=len(recoded))) + recoded + rest


@functools.cache
def _connectivity_streams() -> tuple[bytes, ...]:
    """Whole-mesh and patch connectivity streams of the golden archives, then generated ones,
    each also at CLERS context order 5 (archive version 4 on: no golden stream has it)."""
    streams = []
    for path in golden_archives():
        contents = golden_contents(path)
        version = contents.header["format_version"]
        if "connectivity" in contents.streams:
            streams.append(contents.streams["connectivity"])
        elif version <= 4:
            streams += [unpack_blob(blob, "patch", version)[1]["connectivity"] for blob in _blobs(contents)]
    for faces, n in _generated_meshes():
        stream = connectivity.encode_connectivity(faces, n).stream
        streams += [stream, with_clers_order(stream, 5)]
    return tuple(streams)


def _blobs(contents) -> list[bytes]:
    """The patch blobs of a golden archive of version 2 on (version 2 keeps them in a stream)."""
    reader = readers.reader_for(contents.header["format_version"])
    return [readers.read_blob(stored) for stored in reader.blobs(contents, "archive")]


def connectivity_seeds() -> list[bytes]:
    return list(_connectivity_streams())


def clers_seeds() -> list[bytes]:
    """The CLERS strings and side ints of the connectivity seeds (those without extra faces or
    flips, which this target does not code)."""
    seeds = []
    for stream in _connectivity_streams():
        v = _sub_streams(stream)
        decoded = connectivity.decode_connectivity(stream)
        ops = entropy.decode_symbols(v["clers"], v["n_symbols"], N_OPS, v["clers_order"])
        _, _, _, contexts = _side_int_layout(ops)
        start = _header_length(stream) + v["clers_bytes"]
        side = entropy.decode_ints(stream[start:start + v["ints_bytes"]], contexts, N_INT_CTX)
        zigzag = (2 * x if x >= 0 else -2 * x - 1 for x in side.tolist())
        seeds.append(params(decoded.n_components, decoded.n_isolated, v["n_faces"] - v["n_extra"],
                            v["clers_order"], len(ops)) + ops.tobytes() + params(*zigzag))
    return seeds


def _header_length(stream: bytes) -> int:
    return _parse_header(stream)[1]


def vertex_order_seeds() -> list[bytes]:
    """Each context's own stream, and its ids coded in every mode (RECENT with 3 slots)."""
    seeds = []
    for i, context in enumerate(order_contexts()):
        seeds.append(params(i) + context.stream)
        ids = connectivity.decode_vertex_order(context.stream, context.decoded, context.n_original,
                                               complete=context.complete)
        ids = ids[ids >= 0]
        for mode in (ORDER_MODE_PREV, ORDER_MODE_PREV2, ORDER_MODE_ABS):
            seeds.append(params(i) + _encode_mode(ids, mode))
        seeds.append(params(i) + _encode_recent(ids, 3, 10))
    return seeds


def _sub_streams(stream: bytes) -> dict:
    """A connectivity stream's header fields and its CLERS and flip sub-streams."""
    values, pos = _parse_header(stream)
    clers = stream[pos:pos + values["clers_bytes"]]
    pos += values["clers_bytes"] + values["ints_bytes"]
    return dict(values, clers=clers, flips=stream[pos:pos + values["flips_bytes"]])


def symbols_seeds() -> list[bytes]:
    """CLERS and flip streams, class streams of the vertex order, and generated strings at every
    context order."""
    seeds = []
    for stream in _connectivity_streams():
        v = _sub_streams(stream)
        seeds.append(params(v["n_symbols"], N_OPS - 2, v["clers_order"]) + v["clers"])
        if v["flips"]:
            seeds.append(params(v["n_faces"] - v["n_extra"], 0, 1) + v["flips"])
    for context in order_contexts():
        data = context.stream
        if data[1] in (ORDER_MODE_PREV, ORDER_MODE_ABS):  # one class stream, after its length
            size, start = get_varint(data, 3, "seed")
            n = int((~context.decoded.is_dummy).sum())
            seeds.append(params(n, ORDER_CLASSES - 2, data[2]) + data[start:start + size])
    rng = np.random.default_rng(3)
    for alphabet in (2, 5, 8, 84):
        for order in range(7):
            if alphabet ** (order + 1) <= 2 ** 24:
                symbols = rng.choice(alphabet, 300, p=_skewed(alphabet)).astype(np.uint8)
                seeds.append(params(300, alphabet - 2, order) + entropy.encode_symbols(symbols, alphabet, order))
    return seeds


def _skewed(alphabet: int) -> np.ndarray:
    p = 0.6 ** np.arange(alphabet)
    return p / p.sum()


def ints_seeds() -> list[bytes]:
    """Residual streams (whole mesh and patches), the basis and mean values, generated ints in
    every context layout."""
    seeds = []
    for _, contents in golden_views():
        h = contents.header
        if "residuals" in contents.streams:
            seeds.append(params(1, h["vertices"], h["basis_size"]) + contents.streams["residuals"])
        cells = header_cells(h)
        if h["format_version"] >= 2:
            sizes = [cell.basis_size for cell in cells for _ in range(cell.patches)]
            for blob, n in zip(_blobs(contents), sizes):
                fields, streams = unpack_blob(blob, "patch", h["format_version"])
                seeds.append(params(1, fields["owned"], n) + streams["residuals"])
        # (Several cells' columns are in the contexts of their ranks, which no layout here has.)
        for name, k in (("basis", h["basis_size"]), ("mean", 1)):
            if name in contents.streams and len(cells) == 1:
                rows = 3 * h["frames"]
                values = contents.streams[name][COLUMN_HEADER.size * k:]
                seeds.append(params(0, rows * k, MAX_CONTEXTS, 2, rows) + values)
    rng = np.random.default_rng(5)
    values = np.round(rng.laplace(0, 6.0, 200)).astype(np.int64)
    values[7] = 2 ** 40  # an escape with raw bits
    for pattern, n_contexts in ((0, 1), (1, 3), (2, 4)):
        contexts = np.zeros(200, np.int32) if pattern == 0 else \
            (np.arange(200) % 3 if pattern == 1 else np.minimum(np.arange(200) // 60, 3)).astype(np.int32)
        seeds.append(params(0, 200, n_contexts - 1, pattern, 60) + entropy.encode_ints(values, contexts, n_contexts))
    return seeds


def columns_seeds() -> list[bytes]:
    """The quantized basis and mean streams of the golden archives."""
    seeds = []
    for _, contents in golden_views():
        h = contents.header
        sizes = [cell.basis_size for cell in header_cells(h)]
        if "basis" in contents.streams:
            layout = params(h["frames"] - 1, 0, len(sizes) - 1, *(n - 1 for n in sizes))
            seeds.append(layout + contents.streams["basis"])
        if "mean" in contents.streams:
            seeds.append(params(h["frames"] - 1, 1, len(sizes) - 1) + contents.streams["mean"])
    return seeds


def patch_blob_seeds() -> list[bytes]:
    return [params(i) + job.blob() for i, (job, _, _) in enumerate(patch_contexts())]


def archive_seeds(one_per_kind: bool = False) -> list[bytes]:
    """Every part of every golden archive, as it is (``one_per_kind``: only the first part of
    each kind, which is what a check that the seeds decode needs)."""
    seeds = []
    for i, source in enumerate(golden_archives()):
        kinds = set()
        for j, part in enumerate(archive_parts(source)):
            if not (one_per_kind and part.kind in kinds):
                seeds.append(params(i, j) + archive_part_bytes(source, part))
                kinds.add(part.kind)
    return seeds


def polygon_seeds() -> list[bytes]:
    """Each golden archive of polygons' stream, with its restored triangles."""
    return [params(i) + stream for i, (_, _, stream) in enumerate(polygon_contexts())]


_SEEDS = {
    "connectivity": connectivity_seeds,
    "clers": clers_seeds,
    "vertex_order": vertex_order_seeds,
    "ints": ints_seeds,
    "symbols": symbols_seeds,
    "patch_blob": patch_blob_seeds,
    "columns": columns_seeds,
    "archive": archive_seeds,
    "polygons": polygon_seeds,
}
assert set(_SEEDS) == set(TARGETS)


@functools.cache
def seeds(target: str) -> tuple[bytes, ...]:
    """The seed inputs of a target (no duplicates, in a fixed order)."""
    return tuple(dict.fromkeys(_SEEDS[target]()))


#: Inputs that found bugs, one folder per target (file names say what each found); the fuzz
#: tests replay them.
REGRESSIONS = Path(__file__).resolve().parents[1] / "tests" / "fuzz" / "regressions"


def regressions(target: str) -> list[tuple[str, bytes]]:
    """(name, input) of every regression input of a target, by name."""
    folder = REGRESSIONS / target
    return [(f.name, f.read_bytes()) for f in sorted(folder.iterdir()) if f.is_file()] if folder.is_dir() else []


def write(directory: Path, targets) -> None:
    """Write every target's seeds to ``directory/<target>/seed-<sha1>``."""
    for target in targets:
        folder = Path(directory) / target
        folder.mkdir(parents=True, exist_ok=True)
        for seed in seeds(target) + tuple(data for _, data in regressions(target)):
            (folder / f"seed-{hashlib.sha1(seed).hexdigest()[:16]}").write_bytes(seed)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("directory", type=Path)
    parser.add_argument("targets", nargs="*", metavar="TARGET", help=f"default: all of {', '.join(TARGETS)}")
    args = parser.parse_args(argv)
    unknown = set(args.targets) - set(TARGETS)
    if unknown:
        parser.error(f"unknown targets {sorted(unknown)}; choose from {', '.join(TARGETS)}")
    write(args.directory, args.targets or list(TARGETS))


if __name__ == "__main__":
    main()
