"""The polygon stream: round trips over the connectivity coder's restored triangles (exact
polygons, each from its first corner in its orientation), the kernel against the slow twin in
tests/naive/polygon_stream.py, the explicit fallback, what it costs, and malformed streams (each a
CorruptArchiveError, never another exception)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from coddyac_batch.connectivity import polygon_stream as P
from coddyac_batch.errors import CorruptArchiveError
from coddyac_batch.io.triangulate import triangulate
from coddyac_batch.patches import code_connectivity
from coddyac_batch.testing.polygons import mixed_grid, polygon_meshes, quad_grid, quad_sphere, with_defects
from tests.naive import polygon_stream as naive


def _coded(points, sizes, corners):
    """(restored triangles, what the encoder gives the walk, the stream) of a polygon mesh."""
    triangles, _ = triangulate(sizes, corners, points)
    _, restored, _ = code_connectivity(triangles, len(points))
    restored = restored.astype(np.int64)
    truth = P.polygons_of_restored_faces(triangles, P.polygon_of_triangle(sizes), restored)
    return restored, truth, P.encode_polygons(restored, len(points), sizes, corners, truth)


def polygon_set(sizes, corners) -> list:
    offsets = np.concatenate([[0], np.cumsum(sizes)])
    return sorted(tuple(int(c) for c in corners[offsets[k]:offsets[k + 1]]) for k in range(len(sizes)))


MESHES = {
    "grid": lambda rng: quad_grid(12, 9),
    "grid random starts": lambda rng: quad_grid(12, 9, "random", rng),
    "sphere": lambda rng: quad_sphere(6),
    "mixed": lambda rng: mixed_grid(10, 8, rng),
    "mixed random starts": lambda rng: mixed_grid(10, 8, rng, "random"),
    "defects": lambda rng: with_defects(*mixed_grid(4, 3, rng), rng, 2),
}


@pytest.mark.parametrize("name", sorted(MESHES))
def test_round_trip_gives_back_the_input_polygons(name):
    points, sizes, corners = MESHES[name](np.random.default_rng(11))
    restored, _, encoding = _coded(points, sizes, corners)
    got_sizes, got_corners = P.decode_polygons(encoding.stream, restored, len(points))
    assert got_sizes.dtype == np.int32 and got_corners.dtype == np.int64
    assert polygon_set(got_sizes, got_corners) == polygon_set(sizes, corners)
    assert encoding.stats["explicit"] == (6 if name == "defects" else 0)


def test_the_defects_are_coded_explicitly_and_nothing_else():
    """The quad repeating a corner and both copies of the quad given twice (whose triangles have
    no mates) are coded explicitly; the triangle given in both orientations, the fin's quads and
    the star are rebuilt from their triangles."""
    rng = np.random.default_rng(3)
    points, sizes, corners = with_defects(*mixed_grid(4, 3, rng), rng, 1)
    restored, truth, encoding = _coded(points, sizes, corners)
    assert encoding.stats["explicit"] == 3
    explicit_sizes = P.polygon_symbols(restored, len(points), sizes, corners, truth)[1]
    assert sorted(explicit_sizes + 3) == [4, 4, 4]


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(polygon_meshes())
def test_kernel_matches_the_slow_twin_both_ways(mesh):
    points, sizes, corners = mesh
    restored, truth, encoding = _coded(points, sizes, corners)
    symbols = P.polygon_symbols(restored, len(points), sizes, corners, truth)
    twin = naive.encode_walk(restored, sizes, corners, truth)
    for name, values in zip(naive.STREAMS, symbols):
        assert list(values) == twin[name], name
    decoded = P.decode_polygons(encoding.stream, restored, len(points))
    twin_sizes, twin_corners = naive.decode_walk(restored, len(sizes), twin, len(points))
    assert np.array_equal(decoded[0], twin_sizes) and np.array_equal(decoded[1], twin_corners)
    assert polygon_set(*decoded) == polygon_set(sizes, corners)


def test_mates_match_the_slow_twin():
    rng = np.random.default_rng(5)
    restored, _, _ = _coded(*with_defects(*mixed_grid(6, 4, rng), rng, 2))
    twin = naive.mates(restored)
    mates = P.edge_mates(restored, int(restored.max()) + 1)
    assert {e: int(m) for e, m in enumerate(mates) if m >= 0} == twin


def test_one_quad_stream_is_pinned():
    """docs/format/polygons.md section 7."""
    triangles = np.array([[0, 1, 2], [0, 2, 3]])
    _, restored, _ = code_connectivity(triangles, 4)
    assert restored.tolist() == [[0, 1, 2], [2, 3, 0]]
    encoding = P.encode_mesh_polygons(triangles, restored, 4, [4], [0, 1, 2, 3])
    assert encoding.stream.hex(" ") == ("43 42 70 67 01 01 00 00 00 01 00 00 00 00 00 02 00 00 00 02 00 00 "
                                        "20 00 00 00")


def test_an_exporters_quads_cost_under_a_tenth_of_a_bit_each():
    points, sizes, corners = quad_grid(60, 60)
    _, _, encoding = _coded(points, sizes, corners)
    assert 8 * len(encoding.stream) / len(sizes) < 0.1
    points, sizes, corners = quad_sphere(24)
    _, _, encoding = _coded(points, sizes, corners)
    assert 8 * len(encoding.stream) / len(sizes) < 0.5


def test_long_polygons_and_ranks_escape():
    """A 40-gon starting at its 20th corner: a size int and an escaped start rank."""
    t = np.linspace(0, 2 * np.pi, 40, endpoint=False)
    points = np.stack([np.cos(t), np.sin(t), 0 * t], axis=1)
    corners = np.roll(np.arange(40), -20)
    restored, truth, encoding = _coded(points, np.array([40]), corners)
    symbols = P.polygon_symbols(restored, 40, np.array([40]), corners, truth)
    assert symbols[0].tolist() == [15] and symbols[1].tolist() == [40 - 17]
    assert P.decode_polygons(encoding.stream, restored, 40)[1].tolist() == corners.tolist()


def test_the_encoder_refuses_polygons_that_are_not_its_triangles():
    restored, truth, _ = _coded(*quad_grid(2, 2))
    with pytest.raises(ValueError):
        P.encode_polygons(restored, 9, np.array([4, 4, 4]), np.arange(12) % 9, truth[:6])
    with pytest.raises(ValueError):
        P.polygons_of_restored_faces(restored[::-1, ::-1], np.zeros(len(restored)), restored)


# --------------------------------------------------------------------------------- malformed
@pytest.fixture(scope="module")
def coded():
    rng = np.random.default_rng(8)
    points, sizes, corners = with_defects(*mixed_grid(6, 4, rng, "random"), rng, 1)
    restored, truth, encoding = _coded(points, sizes, corners)
    return restored, len(points), encoding.stream, P.polygon_symbols(restored, len(points), sizes, corners, truth)


def test_every_truncated_prefix_is_corrupt(coded):
    faces, n_vertices, stream, _ = coded
    for length in range(len(stream)):
        with pytest.raises(CorruptArchiveError):
            P.decode_polygons(stream[:length], faces, n_vertices)
    with pytest.raises(CorruptArchiveError):
        P.decode_polygons(stream + b"\x00", faces, n_vertices)


def test_flipped_bytes_are_corrupt_or_give_other_polygons_never_a_crash(coded):
    faces, n_vertices, stream, _ = coded
    for at in range(len(stream)):
        for bit in (0, 3, 7):
            bad = bytearray(stream)
            bad[at] ^= 1 << bit
            try:
                sizes, corners = P.decode_polygons(bytes(bad), faces, n_vertices)
            except CorruptArchiveError:
                continue
            # What decodes is still polygons of these triangles' vertices.
            assert int(sizes.sum()) == len(faces) + 2 * len(sizes) and corners.max() < n_vertices


def _repacked(symbols, **changes):
    arrays = dict(zip(naive.STREAMS, (np.array(a) for a in symbols)))
    arrays.update({k: np.asarray(v) for k, v in changes.items()})
    return P.pack_polygon_stream(len(arrays["sizes"]), *(arrays[k] for k in naive.STREAMS))[0]


def _first_gap(sizes, size_ints) -> int:
    """Where, in the explicit ints, the first triangle gap of the first explicit polygon of 4 or
    more corners is."""
    escaped = sizes[(sizes == 0) | (sizes == 15)]
    at = 0
    for n in size_ints[escaped == 0] + 3:
        if n >= 4:
            return at
        at += 2 * n - 3
    raise AssertionError("no explicit polygon of 4 corners")


@pytest.mark.parametrize("case", ["rank beyond the corners", "a polygon too large", "a polygon too many",
                                  "a polygon too few", "a start left over", "a join missing",
                                  "an escaped rank missing", "explicit corner out of range",
                                  "explicit triangle beyond the mesh", "explicit triangle taken", "negative gap",
                                  "negative size"])
def test_out_of_range_values_are_corrupt(coded, case):
    faces, n_vertices, _, symbols = coded
    sizes, size_ints, joins_p, joins, starts_p, starts, explicit, long_ranks = (np.array(a) for a in symbols)
    gap = _first_gap(sizes, size_ints)

    def gap_set(value):
        changed = explicit.copy()
        changed[gap] = value
        return _repacked(symbols, explicit=changed)

    streams = {
        # Every polygon here has fewer than 15 corners: rank 14 is beyond any.
        "rank beyond the corners": lambda: _repacked(symbols, starts=np.full(len(starts), 14),
                                                     starts_predicted=np.full(len(starts_p), 14)),
        "a polygon too large": lambda: _repacked(symbols, sizes=np.concatenate([[14], sizes[1:]])),
        "a polygon too many": lambda: _repacked(symbols, sizes=np.concatenate([sizes, [1]])),
        "a polygon too few": lambda: _repacked(symbols, sizes=sizes[:-1]),
        "a start left over": lambda: _repacked(symbols, starts=np.concatenate([starts, [0]])),
        "a join missing": lambda: _repacked(symbols, joins=joins[:-1]),
        "an escaped rank missing": lambda: _repacked(symbols, starts=np.concatenate([[15], starts[1:]])),
        "explicit corner out of range": lambda: _repacked(
            symbols, explicit=np.concatenate([explicit[:-1], [n_vertices]])),
        "explicit triangle beyond the mesh": lambda: gap_set(len(faces)),
        # A gap of 0 names the triangle after the polygon's first; shifted by one, each later
        # explicit polygon's triangles overlap another's or leave one free.
        "explicit triangle taken": lambda: gap_set(explicit[gap] - 1 if explicit[gap] else explicit[gap] + 1),
        "negative gap": lambda: gap_set(-1),
        "negative size": lambda: _negative_size(symbols),
    }
    with pytest.raises(CorruptArchiveError):
        P.decode_polygons(streams[case](), faces, n_vertices)


def _negative_size(symbols):
    """The first explicit polygon's size int -1 (the explicit ints then as many as that counts)."""
    sizes, size_ints, *_, explicit, long_ranks = (np.array(a) for a in symbols)
    size_ints[0] = -1
    kept = len(P._explicit_contexts(sizes, size_ints, len(long_ranks))) - len(long_ranks)
    return _repacked(symbols, size_ints=size_ints, explicit=explicit[:kept])


@pytest.mark.parametrize("field, value", [("n_polygons", 0), ("n_polygons", 10 ** 6), ("n_joins", 10 ** 6),
                                          ("n_starts", 10 ** 6), ("sizes_order", 3), ("joins_order", 7),
                                          ("sizes_bytes", 10 ** 6)])
def test_bad_header_counts_are_corrupt(coded, field, value):
    faces, n_vertices, stream, _ = coded
    values, at = P._parse_header(stream, "test")
    values[field] = value
    head = bytearray(P.POLYGON_MAGIC)
    head.append(P.POLYGON_VERSION)
    for name in P.POLYGON_FIELDS:
        P.put_varint(head, values[name])
    with pytest.raises(CorruptArchiveError):
        P.decode_polygons(bytes(head) + stream[at:], faces, n_vertices)


@pytest.mark.parametrize("head", [b"", b"CBcn\x01", b"CBpg\x02", b"CBpg"])
def test_other_streams_are_refused(coded, head):
    faces, n_vertices, stream, _ = coded
    with pytest.raises(CorruptArchiveError):
        P.decode_polygons(head + stream[len(head):] if len(head) == 5 else head, faces, n_vertices)


@given(st.binary(max_size=64))
@settings(max_examples=200, deadline=None)
def test_random_bytes_are_corrupt(data):
    faces = np.array([[0, 1, 2], [2, 3, 0], [4, 5, 6]])
    try:
        sizes, corners = P.decode_polygons(P.POLYGON_MAGIC + bytes([P.POLYGON_VERSION]) + data, faces, 7)
    except CorruptArchiveError:
        return
    assert int(sizes.sum()) == len(faces) + 2 * len(sizes)
