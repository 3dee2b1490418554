"""The polygon stream: which restored triangles form each input polygon, and where its corners
start (format: docs/format/polygons.md).

A mesh of polygons is coded as triangles (each polygon cut into ``n - 2`` of them, fanned from its
first corner where that is safe: :func:`coddyac_batch.io.triangulate.triangulate`). The decoder has
the triangles back in its own order (:func:`restore_faces`); this stream lets it glue them into
the input's polygons again, each with its corners in the input's cyclic order, starting at the
input's first corner (the order of the polygons is the decoder's).

Both sides walk the restored triangles in order: the first triangle in no polygon yet starts the
next polygon, whose size is coded; its other triangles are gathered across edges (one binary
symbol per edge the walk may cross, none where only one way is left); its corners are the
boundary of the triangles gathered, and a rank says which of them comes first. Where a
neighbour quad is finished, a quad grid written consistently predicts both the diagonal and the
first corner (their symbols then go to sub-streams of their own, which cost almost nothing when
the prediction holds): an all-quad mesh from an exporter costs well under a bit a quad. A polygon
the walk cannot rebuild exactly (repeated corners, triangles joined through non-manifold or
duplicate edges, a boundary that is not one simple cycle) is coded explicitly: its triangles and
its corners. The encoder runs the decoder's walk itself (one kernel, :mod:`._polygon_kernels`),
so every polygon it codes implicitly decodes to exactly the input's.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from coddyac_batch.common.kernels import Kernel
from coddyac_batch.common.varint import get_varint, put_varint
from coddyac_batch.connectivity import _polygon_constants as P
from coddyac_batch.entropy import decode_ints, decode_symbols, encode_ints, encode_symbols_shortest
from coddyac_batch.errors import CorruptArchiveError, InputError

_code_polygons = Kernel("coddyac_batch.connectivity._polygon_kernels", "_code_polygons")

__all__ = ["PolygonEncoding", "decode_polygons", "edge_mates", "encode_mesh_polygons", "encode_polygons",
           "pack_polygon_stream", "polygon_of_triangle", "polygon_symbols", "polygons_of_restored_faces"]

#: First bytes of a polygon stream.
POLYGON_MAGIC = b"CBpg"
#: Stream version written by this code (the only one it reads).
POLYGON_VERSION = 1
#: Header fields, in stream order (each an unsigned LEB128 varint).
POLYGON_FIELDS = (
    "n_polygons",  # P >= 1
    "n_joins_predicted", "n_joins", "n_starts_predicted", "n_starts",  # symbols in those sub-streams
    "sizes_order", "joins_predicted_order", "joins_order", "starts_predicted_order", "starts_order",
    "sizes_bytes", "joins_predicted_bytes", "joins_bytes", "starts_predicted_bytes", "starts_bytes",
    "size_ints_bytes", "explicit_bytes",
)
#: The symbol sub-streams: (name, alphabet, highest context order).
SYMBOL_STREAMS = (("sizes", 16, 2), ("joins_predicted", 2, 6), ("joins", 2, 6),
                  ("starts_predicted", 16, 2), ("starts", 16, 2))
#: Contexts of the size ints: an explicit polygon's n - 3, an escaped size's n - 17.
SIZE_INT_CONTEXTS = 2
#: Contexts of the explicit ints: triangle gaps, corner differences, escaped start ranks.
EXPLICIT_CONTEXTS = 3

_MESSAGES = {
    P.ST_POLYGONS: "more polygons than triangles",
    P.ST_SYMBOLS: "a sub-stream ends before the polygons do",
    P.ST_SIZE: "a polygon has more corners than the triangles left can hold",
    P.ST_GROWTH: "a polygon's triangles cannot be reached from its first one",
    P.ST_CYCLE: "a polygon's triangles do not bound one simple cycle",
    P.ST_RANK: "a start corner beyond the polygon's corners",
    P.ST_EXPLICIT: "an explicit polygon names a taken or missing triangle, or a vertex out of range",
    P.ST_LEFTOVER: "triangles left in no polygon",
}


@dataclass(frozen=True, eq=False)
class PolygonEncoding:
    """Result of :func:`encode_polygons`.

    Attributes
    ----------
    stream : bytes
        The polygon stream.
    stats : dict
        Polygon counts (explicit ones among them), the symbols and bytes of every sub-stream.
    """

    stream: bytes
    stats: dict = field(default_factory=dict)


def polygon_of_triangle(sizes) -> np.ndarray:
    """(sum(sizes - 2),) int64: the polygon of every triangle of a triangulation that cuts polygon
    0 into its ``sizes[0] - 2`` triangles first, then polygon 1, ... (what
    :func:`coddyac_batch.io.triangulate.triangulate` gives)."""
    sizes = np.asarray(sizes, dtype=np.int64)
    return np.repeat(np.arange(len(sizes), dtype=np.int64), sizes - 2)


def _canonical_rotations(faces: np.ndarray) -> np.ndarray:
    """Each triangle rotated to its lexicographically smallest rotation (orientation kept)."""
    best = faces
    for k in (1, 2):
        cand = np.roll(faces, -k, axis=1)
        smaller = (cand[:, 0] < best[:, 0]) | ((cand[:, 0] == best[:, 0]) & (
            (cand[:, 1] < best[:, 1]) | ((cand[:, 1] == best[:, 1]) & (cand[:, 2] < best[:, 2]))))
        best = np.where(smaller[:, None], cand, best)
    return best


def polygons_of_restored_faces(faces, polygon_of_face, restored) -> np.ndarray:
    """The input polygon of every restored triangle.

    ``restored`` holds the same oriented triangles as ``faces`` in another order and rotation
    (:func:`restore_faces`); a triangle repeated (same corners, same orientation) may go to any
    of the polygons holding it, which only the explicit coding of those polygons tells apart.

    Parameters
    ----------
    faces : (T, 3) int array, the triangles as cut from the input's polygons
    polygon_of_face : (T,) int, the polygon of each
    restored : (T, 3) int array

    Returns
    -------
    (T,) int64
    """
    a = _canonical_rotations(np.asarray(faces, dtype=np.int64))
    b = _canonical_rotations(np.asarray(restored, dtype=np.int64))
    order_a = np.lexsort(a.T[::-1])
    order_b = np.lexsort(b.T[::-1])
    if a.shape != b.shape or not np.array_equal(a[order_a], b[order_b]):
        raise ValueError("the restored faces are not the input's triangles")
    out = np.empty(len(b), dtype=np.int64)
    out[order_b] = np.asarray(polygon_of_face, dtype=np.int64)[order_a]
    return out


def edge_mates(faces: np.ndarray, n_vertices: int) -> np.ndarray:
    """(3T,) int32 (int64 past 2**31 edges): for triangle-edge ``3 t + i`` (from ``faces[t, i]``
    to ``faces[t, i + 1]``), the triangle-edge running the other way, where both directed edges
    occur exactly once among the triangles with three distinct corners; else -1."""
    faces = np.asarray(faces, dtype=np.int64)
    tails = faces.reshape(-1)
    heads = np.roll(faces, -1, axis=1).reshape(-1)
    proper = np.repeat((faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 0] != faces[:, 2]), 3)
    edges = np.flatnonzero(proper)
    keys = tails[edges] * n_vertices + heads[edges]
    order = np.argsort(keys, kind="stable")
    sorted_keys = keys[order]
    single = np.ones(len(sorted_keys), dtype=bool)
    single[1:] &= sorted_keys[1:] != sorted_keys[:-1]
    single[:-1] &= sorted_keys[:-1] != sorted_keys[1:]
    unique_edges, unique_keys = edges[order][single], sorted_keys[single]
    reverse = heads[unique_edges] * n_vertices + tails[unique_edges]
    at = np.searchsorted(unique_keys, reverse)
    found = at < len(unique_keys)
    found[found] = unique_keys[at[found]] == reverse[found]
    mates = np.full(len(tails), -1, dtype=np.int32 if len(tails) < 2 ** 31 else np.int64)
    mates[unique_edges[found]] = unique_edges[at[found]]
    return mates


def _walk_faces(faces, n_vertices: int) -> np.ndarray:
    """The triangles as the walk's kernel takes them: int32 when every id fits (what the
    encoder and the decoder hold: one compiled kernel, half the memory of int64)."""
    faces = np.asarray(faces)
    return np.ascontiguousarray(faces, dtype=np.int32 if n_vertices < 2 ** 31 else np.int64)


def _shortest(symbols: np.ndarray, alphabet: int, highest: int) -> tuple[bytes, int]:
    """The symbol stream in the context order that codes it shortest (only orders with no more
    contexts than symbols: the others cannot learn)."""
    if symbols.size == 0:
        return b"", 0
    return encode_symbols_shortest(symbols, alphabet, [o for o in range(highest + 1) if alphabet ** o <= symbols.size])


def encode_polygons(faces, n_vertices: int, sizes, corners, polygon_of_face) -> PolygonEncoding:
    """Code the input's polygons over the restored triangles.

    Parameters
    ----------
    faces : (T, 3) int array
        The triangles as the decoder restores them (``restore_faces``), original vertex ids.
    n_vertices : int
    sizes : (P,) int array, each >= 3, summing to T + 2P
    corners : (sum(sizes),) int array: the polygons one after the other, each in its cyclic order
    polygon_of_face : (T,) int array: the polygon each of ``faces`` belongs to (each polygon of n
        corners has n - 2 of them: :func:`polygons_of_restored_faces`)

    Returns
    -------
    PolygonEncoding

    Raises
    ------
    ValueError
        Inconsistent arrays.
    """
    arrays = polygon_symbols(faces, n_vertices, sizes, corners, polygon_of_face)
    stream, values = pack_polygon_stream(len(arrays[0]), *arrays)
    stats = {"polygons": len(arrays[0]), "explicit": int(np.count_nonzero(arrays[0] == P.SIZE_EXPLICIT)),
             "stream_bytes": len(stream), **{k: v for k, v in values.items() if k != "n_polygons"}}
    return PolygonEncoding(stream, stats)


def polygon_symbols(faces, n_vertices: int, sizes, corners, polygon_of_face) -> tuple[np.ndarray, ...]:
    """What the encoder's walk writes (the arguments: :func:`encode_polygons`'): the size
    symbols, size ints, predicted joins, joins, predicted starts, starts, explicit ints and
    escaped start ranks, each in the order the decoder's walk reads it."""
    faces = _walk_faces(faces, n_vertices)
    sizes = np.asarray(sizes, dtype=np.int64)
    corners = np.ascontiguousarray(corners, dtype=np.int64)
    truth = np.ascontiguousarray(polygon_of_face, dtype=np.int64)
    n_faces, n_polygons = len(faces), len(sizes)
    if n_polygons == 0 or sizes.min() < 3 or int((sizes - 2).sum()) != n_faces or len(corners) != sizes.sum() \
            or truth.shape != (n_faces,) or np.any(np.bincount(truth, minlength=n_polygons) != sizes - 2):
        raise ValueError(f"{n_polygons} polygons of {int(sizes.sum())} corners do not cut into these {n_faces} "
                         "triangles")
    offsets = np.concatenate([[0], np.cumsum(sizes)])
    by_polygon = np.argsort(truth, kind="stable")  # each polygon's triangles in increasing index
    triangle_offsets = np.concatenate([[0], np.cumsum(sizes - 2)])
    streams = P.Streams(np.zeros(n_polygons, np.uint8), np.zeros(n_polygons, np.int64),
                        np.zeros(n_polygons, np.uint8), np.zeros(n_faces, np.uint8), np.zeros(n_polygons, np.uint8),
                        np.zeros(n_polygons, np.uint8), np.zeros(2 * n_faces + 2 * n_polygons, np.int64),
                        np.zeros(n_polygons, np.int64), np.zeros(8, np.int64))
    status, at = _code_polygons(True, P.Mesh(faces, edge_mates(faces, n_vertices), int(n_vertices)), n_polygons,
                                  int(sizes.max()), P.Truth(truth, offsets, corners, by_polygon, triangle_offsets),
                                  streams, np.zeros(0, np.int64), np.zeros(0, np.int64))
    if status != P.ST_OK:  # pragma: no cover - every polygon has an explicit coding
        raise AssertionError(f"internal error in the polygon encoder (status {status} at polygon {at})")
    return tuple(a[:n] for a, n in zip(streams[:-1], streams.pos))


def pack_polygon_stream(n_polygons: int, sizes, size_ints, joins_predicted, joins, starts_predicted, starts,
                        explicit, long_ranks) -> tuple[bytes, dict]:
    """The polygon stream of the walk's symbols and ints (each sub-stream's values in the order
    the walk reads them: docs/format/polygons.md), and its header's fields. Any values: the tests
    build malformed streams with it."""
    symbols = dict(zip((name for name, _, _ in SYMBOL_STREAMS), (sizes, joins_predicted, joins, starts_predicted,
                                                                   starts)))
    coded = {name: _shortest(np.asarray(symbols[name], np.uint8), alphabet, highest)
             for name, alphabet, highest in SYMBOL_STREAMS}
    sizes = np.asarray(sizes, np.uint8)
    size_ints, explicit, long_ranks = (np.asarray(a, np.int64) for a in (size_ints, explicit, long_ranks))
    size_data = encode_ints(size_ints, _size_int_contexts(sizes), SIZE_INT_CONTEXTS)
    explicit_data = encode_ints(np.concatenate([explicit, long_ranks]),
                                _explicit_contexts(sizes, size_ints, len(long_ranks)), EXPLICIT_CONTEXTS)
    values = {"n_polygons": n_polygons, "n_joins_predicted": len(joins_predicted), "n_joins": len(joins),
              "n_starts_predicted": len(starts_predicted), "n_starts": len(starts),
              "size_ints_bytes": len(size_data), "explicit_bytes": len(explicit_data)}
    for name, (data, order) in coded.items():
        values[f"{name}_order"], values[f"{name}_bytes"] = order, len(data)
    head = bytearray(POLYGON_MAGIC)
    head.append(POLYGON_VERSION)
    for name in POLYGON_FIELDS:
        put_varint(head, int(values[name]))
    values["header_bytes"] = len(head)
    return bytes(head) + b"".join(data for data, _ in coded.values()) + size_data + explicit_data, values


def encode_mesh_polygons(triangles, restored, n_vertices: int, sizes, corners,
                         source: str = "<memory>") -> PolygonEncoding:
    """:func:`encode_polygons` of a source's polygons (``sizes``, ``corners``) whose
    ``triangles`` (T, 3) cut polygon 0 into its ``sizes[0] - 2`` triangles first, then polygon 1,
    ... (a reader's :func:`~coddyac_batch.io.triangulate.triangulate`), over ``restored``, the same
    triangles as the decoder restores them.

    Raises
    ------
    InputError
        Naming ``source``, when the polygons do not cut into those triangles.
    """
    sizes = np.asarray(sizes, dtype=np.int64)
    if len(sizes) == 0 or sizes.min() < 3 or int((sizes - 2).sum()) != len(triangles) or \
            int(sizes.sum()) != len(corners):
        raise InputError(f"{source}: {len(sizes)} polygons of {int(sizes.sum())} corners are not what its "
                         f"{len(triangles)} triangles were cut from")
    truth = polygons_of_restored_faces(triangles, polygon_of_triangle(sizes), restored)
    return encode_polygons(restored, n_vertices, sizes, corners, truth)


def _size_int_contexts(size_symbols: np.ndarray) -> np.ndarray:
    """One int per explicit (context 0) or escaped (context 1) size symbol, in polygon order."""
    escaped = size_symbols[(size_symbols == P.SIZE_EXPLICIT) | (size_symbols == P.SIZE_ESCAPE)]
    return (escaped == P.SIZE_ESCAPE).astype(np.int32)


def _explicit_contexts(size_symbols: np.ndarray, size_ints: np.ndarray, n_long_ranks: int) -> np.ndarray:
    """Each explicit polygon's n - 3 triangle gaps (context 0) and n corner differences
    (context 1), in polygon order, then the escaped start ranks (context 2)."""
    escaped = size_symbols[(size_symbols == P.SIZE_EXPLICIT) | (size_symbols == P.SIZE_ESCAPE)]
    # (A negative size is refused before the explicit ints are read; it counts as none here.)
    n = np.maximum(size_ints[escaped == P.SIZE_EXPLICIT], 0) + 3
    per_polygon = np.repeat(np.tile([0, 1], len(n)), np.stack([n - 3, n], axis=1).reshape(-1))
    return np.concatenate([per_polygon, np.full(n_long_ranks, 2)]).astype(np.int32)


def _largest(size_symbols: np.ndarray, size_ints: np.ndarray) -> int:
    """The most corners the size symbols and ints give a polygon (at least 3). The ints are
    within [0, T]: the walk's arrays of this size are bounded by the triangles."""
    small = size_symbols[(size_symbols != P.SIZE_EXPLICIT) & (size_symbols != P.SIZE_ESCAPE)]
    escaped = size_symbols[(size_symbols == P.SIZE_EXPLICIT) | (size_symbols == P.SIZE_ESCAPE)]
    n = size_ints[:len(escaped)] + np.where(escaped[:len(size_ints)] == P.SIZE_EXPLICIT, 3, P.SIZE_SMALLEST_ESCAPED)
    return int(max(3, small.max(initial=0) + 2, n.max(initial=0)))


def _parse_header(buf: bytes, what: str) -> tuple[dict, int]:
    if len(buf) < len(POLYGON_MAGIC) + 1 or buf[:len(POLYGON_MAGIC)] != POLYGON_MAGIC:
        raise CorruptArchiveError(f"{what}: bad magic (not a polygon stream)")
    if buf[len(POLYGON_MAGIC)] != POLYGON_VERSION:
        raise CorruptArchiveError(f"{what}: unsupported version {buf[len(POLYGON_MAGIC)]} (this reader: "
                                  f"{POLYGON_VERSION})")
    values, pos = {}, len(POLYGON_MAGIC) + 1
    for name in POLYGON_FIELDS:
        values[name], pos = get_varint(buf, pos, what)
    return values, pos


def decode_polygons(stream, faces, n_vertices: int, what: str = "polygon stream") -> tuple[np.ndarray, np.ndarray]:
    """Decode a polygon stream over the restored triangles it was written for.

    Parameters
    ----------
    stream : bytes
    faces : (T, 3) int array
        The restored triangles (original vertex ids), as :func:`encode_polygons` was given them.
    n_vertices : int
    what : str
        The stream's name in messages.

    Returns
    -------
    sizes : (P,) int32
        Corners of each polygon, in the decoder's polygon order.
    corners : (sum(sizes),) int64
        The polygons one after the other, each from the input's first corner in its cyclic order.

    Raises
    ------
    CorruptArchiveError
        When ``stream`` is not one the encoder writes for these triangles (every count is bounded
        by the triangles and the stream's length before anything is allocated for it).
    """
    buf = bytes(stream)
    faces = _walk_faces(faces, n_vertices)
    n_faces = len(faces)
    v, pos = _parse_header(buf, what)
    lengths = [v[f"{name}_bytes"] for name, _, _ in SYMBOL_STREAMS] + [v["size_ints_bytes"], v["explicit_bytes"]]
    if pos + sum(lengths) != len(buf):
        raise CorruptArchiveError(f"{what}: {len(buf)} bytes, its header announces {pos + sum(lengths)}")
    counts = {"sizes": v["n_polygons"], "joins_predicted": v["n_joins_predicted"], "joins": v["n_joins"],
              "starts_predicted": v["n_starts_predicted"], "starts": v["n_starts"]}
    if not 1 <= v["n_polygons"] <= n_faces or v["n_joins_predicted"] + v["n_joins"] > n_faces or \
            v["n_starts_predicted"] + v["n_starts"] > v["n_polygons"]:
        raise CorruptArchiveError(f"{what}: {v['n_polygons']} polygons with {v['n_joins_predicted'] + v['n_joins']} "
                                  f"joins and {v['n_starts_predicted'] + v['n_starts']} starts do not fit "
                                  f"{n_faces} triangles")
    parts, at = [], pos
    for length in lengths:
        parts.append(buf[at:at + length])
        at += length
    symbols = []
    for (name, alphabet, highest), data in zip(SYMBOL_STREAMS, parts):
        order = v[f"{name}_order"]
        if order > highest:
            raise CorruptArchiveError(f"{what}: sub-stream '{name}' has context order {order}, at most {highest}")
        symbols.append(decode_symbols(data, counts[name], alphabet, order))
    sizes_s, joins_p, joins, starts_p, starts = symbols
    size_ints = decode_ints(parts[5], _size_int_contexts(sizes_s), SIZE_INT_CONTEXTS)
    if size_ints.size and (size_ints.min() < 0 or size_ints.max() > n_faces):
        raise CorruptArchiveError(f"{what}: a polygon size out of range")
    explicit_n = size_ints[sizes_s[(sizes_s == P.SIZE_EXPLICIT) | (sizes_s == P.SIZE_ESCAPE)] == P.SIZE_EXPLICIT] + 3
    # Each explicit polygon holds n - 2 triangles: their ints number at most 2 T + 2 P.
    if int(explicit_n.sum()) - 2 * len(explicit_n) > n_faces:
        raise CorruptArchiveError(f"{what}: explicit polygons of more corners than the triangles hold")
    n_long = int(np.count_nonzero(starts_p == P.RANK_ESCAPE) + np.count_nonzero(starts == P.RANK_ESCAPE))
    explicit = decode_ints(parts[6], _explicit_contexts(sizes_s, size_ints, n_long), EXPLICIT_CONTEXTS)
    n_explicit_values = len(explicit) - n_long
    arrays = [sizes_s, size_ints, joins_p, joins, starts_p, starts, explicit[:n_explicit_values],
              explicit[n_explicit_values:]]
    n_polygons = v["n_polygons"]
    out_sizes = np.zeros(n_polygons, np.int64)
    out_corners = np.zeros(n_faces + 2 * n_polygons, np.int64)
    read = np.zeros(8, np.int64)
    empty = np.zeros(0, np.int64)
    status, at = _code_polygons(False, P.Mesh(faces, edge_mates(faces, n_vertices), int(n_vertices)), n_polygons,
                                  _largest(sizes_s, size_ints), P.Truth(empty, empty, empty, empty, empty),
                                  P.Streams(*arrays, read), out_sizes, out_corners)
    if status != P.ST_OK:
        raise CorruptArchiveError(f"{what}: {_MESSAGES.get(status, f'status {status}')} (polygon {at})")
    left = [len(a) - int(n) for a, n in zip(arrays, read)]
    if any(left):
        raise CorruptArchiveError(f"{what}: {sum(left)} values left over after the last polygon")
    return out_sizes.astype(np.int32), out_corners
