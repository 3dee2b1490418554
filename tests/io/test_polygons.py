"""Polygons cut into triangles (coddyac_batch.io.triangulate), checked against a slow reference.

The reference works in the polygon's own 2D coordinates (the tests build each polygon in 2D and
place it in 3D by a random rotation and offset): every triangle of a polygon lies inside it
(points of the triangle pass a ray-casting point-in-polygon test), keeps its orientation (a
non-negative signed area) and the triangles' areas add up to the polygon's (shoelace) area, so
that, all inside and not overlapping beyond what the areas allow, they cover it.
"""

from __future__ import annotations

import numpy as np
import pytest

from coddyac_batch.io.triangulate import reverse_winding, triangulate

# Barycentric points of a triangle tested for being inside the polygon: its centroid and points
# near each corner and each edge (a triangle crossing a reflex corner has one of them outside).
_PROBES = np.array([[1 / 3, 1 / 3, 1 / 3], [0.8, 0.1, 0.1], [0.1, 0.8, 0.1], [0.1, 0.1, 0.8],
                    [0.45, 0.45, 0.1], [0.1, 0.45, 0.45], [0.45, 0.1, 0.45]])


def _inside(point, polygon) -> bool:
    """Ray casting, one edge at a time (the slow reference)."""
    x, y = point
    inside = False
    for i in range(len(polygon)):
        (x0, y0), (x1, y1) = polygon[i - 1], polygon[i]
        if (y0 > y) != (y1 > y) and x < x0 + (y - y0) * (x1 - x0) / (y1 - y0):
            inside = not inside
    return inside


def _signed_area(polygon) -> float:
    return 0.5 * sum(polygon[i - 1][0] * polygon[i][1] - polygon[i][0] * polygon[i - 1][1]
                     for i in range(len(polygon)))


def _placed(polygons_2d, seed: int = 0):
    """sizes, corners, (V, 3) points of 2D polygons rotated and moved into 3D (the corners of
    each polygon are its own vertices, in order)."""
    rng = np.random.default_rng(seed)
    q, _ = np.linalg.qr(rng.standard_normal((3, 3)))
    rotation = q * np.sign(np.linalg.det(q))  # a rotation, not a reflection: orientation kept
    flat = np.array([(x, y, 0.0) for polygon in polygons_2d for x, y in polygon])
    points = flat @ rotation.T + rng.standard_normal(3) * 10
    sizes = [len(p) for p in polygons_2d]
    return sizes, np.arange(sum(sizes)), points


def _check_against_reference(polygons_2d, triangles, owner) -> None:
    start = np.cumsum([0] + [len(p) for p in polygons_2d])
    assert owner.tolist() == [k for k, p in enumerate(polygons_2d) for _ in range(len(p) - 2)]
    for k, polygon in enumerate(polygons_2d):
        mine = triangles[owner == k] - start[k]
        assert mine.min() >= 0 and mine.max() < len(polygon), "a corner of another polygon"
        corners = np.array(polygon, dtype=float)
        winding = np.sign(_signed_area(polygon))  # the triangles must wind the same way
        total = 0.0
        for tri in mine:
            a, b, c = corners[tri]
            area = 0.5 * ((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))
            assert winding * area >= -1e-12, f"polygon {k}: triangle {tri} is flipped"
            total += area
            if winding * area > 1e-9:
                for probe in _PROBES @ np.array([a, b, c]):
                    assert _inside(probe, polygon), f"polygon {k}: triangle {tri} leaves it"
        assert total == pytest.approx(_signed_area(polygon), rel=1e-9, abs=1e-12)


def _star_shaped(rng, n: int):
    """A simple polygon (star-shaped about the origin), often concave, counter-clockwise."""
    # Jittered even angles: consecutive corners less than half a turn apart, so no edge passes
    # on the far side of the origin (which could make it cross another).
    angles = (np.arange(n) + rng.uniform(0, 0.9, n)) * (2 * np.pi / n)
    radii = rng.uniform(0.2, 1.0, n)
    return [(r * np.cos(a), r * np.sin(a)) for r, a in zip(radii, angles)]


def _comb(teeth: int):
    """A deeply concave polygon: a bar with ``teeth`` teeth up, counter-clockwise."""
    top = []
    for t in range(teeth):
        top += [(2 * t, 1.0), (2 * t, 3.0), (2 * t + 1, 3.0), (2 * t + 1, 1.0)]
    return [(0.0, 0.0), (2 * teeth - 1.0, 0.0)] + top[::-1]


def test_the_reference_catches_a_fan_leaving_a_concave_polygon():
    # The fan of a dart from a neighbour of its reflex corner leaves it: the checker must say so.
    dart = [(0.0, 0.0), (2.0, 1.0), (0.0, 2.0), (0.5, 1.0)]
    fan = np.array([[0, 1, 2], [0, 2, 3]])
    with pytest.raises(AssertionError):
        _check_against_reference([dart], fan, np.zeros(2, np.int64))


def test_triangles_pass_through():
    points = np.random.default_rng(1).standard_normal((5, 3))
    triangles, owner = triangulate([3, 3], [0, 1, 2, 4, 3, 2], points)
    assert triangles.tolist() == [[0, 1, 2], [4, 3, 2]]
    assert owner.tolist() == [0, 1]


def test_a_convex_quad_gives_the_two_triangles_of_its_fan():
    square = [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)]
    sizes, corners, points = _placed([square])
    triangles, owner = triangulate(sizes, corners, points)
    assert triangles.tolist() == [[0, 1, 2], [0, 2, 3]]
    assert owner.tolist() == [0, 0]


@pytest.mark.parametrize("seed", range(20))
def test_random_polygons_match_the_reference(seed):
    rng = np.random.default_rng(seed)
    polygons = [_star_shaped(rng, int(n)) for n in rng.integers(4, 12, size=6)]
    polygons.append([(np.cos(a), np.sin(a)) for a in np.linspace(0, 2 * np.pi, 9)[:-1]])
    sizes, corners, points = _placed(polygons, seed)
    triangles, owner = triangulate(sizes, corners, points)
    _check_against_reference(polygons, triangles, owner)


@pytest.mark.parametrize("polygon", [
    [(0.0, 0.0), (2.0, 1.0), (0.0, 2.0), (0.5, 1.0)],  # a dart: one reflex corner
    [(0.5, 1.0), (0.0, 0.0), (2.0, 1.0), (0.0, 2.0)],  # the same, starting at the reflex corner
    [(0, 0), (2, 0), (2, 1), (1, 1), (1, 2), (0, 2)],  # an L
    _comb(5),
    [(0, 0), (1, 0), (2, 0), (2, 1), (0, 1)],  # a straight corner: no fan (a zero-area triangle)
])
def test_concave_and_awkward_polygons_match_the_reference(polygon):
    polygons = [[(float(x), float(y)) for x, y in polygon]]
    sizes, corners, points = _placed(polygons, 3)
    triangles, owner = triangulate(sizes, corners, points)
    _check_against_reference(polygons, triangles, owner)


def test_a_clockwise_polygon_keeps_its_orientation():
    # Its triangles must wind clockwise too (in 3D there is no "clockwise": the triangulation
    # must follow the corner order, whichever way it turns).
    polygons = [_comb(3)[::-1], [(0.0, 0.0), (0.0, 1.0), (1.0, 1.0), (1.0, 0.0)]]
    sizes, corners, points = _placed(polygons, 4)
    triangles, owner = triangulate(sizes, corners, points)
    _check_against_reference(polygons, triangles, owner)


def test_degenerate_and_self_intersecting_polygons_still_give_n_minus_2_triangles():
    pentagram = [(np.cos(a), np.sin(a)) for a in np.linspace(0, 4 * np.pi, 6)[:-1]]
    flat = [(0.0, 0.0), (1.0, 0.0), (2.0, 0.0), (3.0, 0.0)]
    sizes, corners, points = _placed([pentagram, flat])
    triangles, owner = triangulate(sizes, corners, points)
    assert owner.tolist() == [0, 0, 0, 1, 1]
    for k, (a, b) in enumerate([(0, 5), (5, 9)]):
        mine = triangles[owner == k]
        assert ((mine >= a) & (mine < b)).all()
        assert all(len(set(t)) == 3 for t in mine.tolist())  # distinct corners of the polygon


def test_a_warped_quad_convex_on_its_plane_gets_its_fan():
    points = np.array([[0, 0, 0], [1, 0, 0.3], [1, 1, 0], [0, 1, 0.3]], dtype=float)
    triangles, owner = triangulate([4], [0, 1, 2, 3], points)
    assert triangles.tolist() == [[0, 1, 2], [0, 2, 3]] and owner.tolist() == [0, 0]


def test_a_warped_concave_polygon_is_cut_inside_its_projection():
    # The L of the reference lifted off its plane a little, corner by corner: seen along its
    # normal it is the same L, and must be cut the same way.
    polygon = [(0.0, 0.0), (2.0, 0.0), (2.0, 1.0), (1.0, 1.0), (1.0, 2.0), (0.0, 2.0)]
    lift = [0.0, 0.02, -0.01, 0.03, 0.0, -0.02]
    points = np.array([(x, y, z) for (x, y), z in zip(polygon, lift)])
    triangles, owner = triangulate([6], np.arange(6), points)
    _check_against_reference([polygon], triangles, owner)


@pytest.mark.parametrize(("sizes", "corners", "message"), [
    ([2], [0, 1], "polygon 0 has 2 corners"),
    ([4], [0, 1, 2], "add up to 4 corners, but 3"),
    ([3], [0, 1, 7], "corner 2 refers to vertex 7"),
])
def test_bad_polygons_are_refused(sizes, corners, message):
    with pytest.raises(ValueError, match=message):
        triangulate(sizes, corners, np.zeros((4, 3)))


def test_reverse_winding_keeps_the_first_corner_and_undoes_itself():
    sizes, corners = [3, 5, 4], np.array([7, 8, 9, 0, 1, 2, 3, 4, 5, 6, 10, 11])
    reversed_ = reverse_winding(sizes, corners)
    assert reversed_.tolist() == [7, 9, 8, 0, 4, 3, 2, 1, 5, 11, 10, 6]
    assert reverse_winding(sizes, reversed_).tolist() == corners.tolist()


def test_a_reversed_convex_polygon_is_cut_into_the_same_triangles_flipped():
    pentagon = [(np.cos(a), np.sin(a)) for a in np.linspace(0, 2 * np.pi, 6)[:-1]]
    sizes, corners, points = _placed([pentagon], 6)
    mine, _ = triangulate(sizes, reverse_winding(sizes, corners), points)
    theirs, _ = triangulate(sizes, corners, points)
    assert sorted(map(sorted, mine.tolist())) == sorted(map(sorted, theirs.tolist()))
    normal = np.cross(points[1] - points[0], points[2] - points[0])
    for tri in mine:
        a, b, c = points[tri]
        assert np.dot(np.cross(b - a, c - a), normal) < 0
