"""Polygons cut into triangles for coding: a fan where that is safe, ear clipping elsewhere.

The codec works on triangles; formats such as USD carry polygons of any corner count. A reader
cuts each polygon of ``n >= 4`` corners into ``n - 2`` triangles, keeping the polygon structure
aside so that an output can restore it exactly:

- a triangle passes through, corners in their order;
- a polygon that is strictly convex seen along its Newell normal (projected on its plane every
  turn goes the same way, once around) is cut into the fan from its first corner, vectorised
  over every polygon of the same corner count: the common case (quads, planar or slightly
  warped as animated meshes' quads are) costs a few array operations. For a planar polygon
  that is "convex"; a warped one has no inside of its own, and its fan lies inside its
  projection;
- any other polygon (concave, degenerate) is projected on the plane of its Newell normal and
  cut by ear clipping there, one polygon at a time: for a simple planar polygon no triangle lies
  outside it, and the triangles cover it. A polygon without a proper ear (self-intersecting,
  collinear or repeated corners) takes its least bad corner instead, so every polygon always
  gives ``n - 2`` triangles.

Every triangle keeps the polygon's orientation: its corners appear in the polygon's cyclic order.
"""

from __future__ import annotations

import numpy as np

__all__ = ["reverse_winding", "triangulate"]

#: Smallest turn at a corner (the cross product of its edges over the squared size) that counts
#: as convex: collinear corners would give the fan a zero-area triangle.
_CONVEX_TOLERANCE = 1e-9
#: Corners whose shapes are tested at once (a batch's float64 work is some 10 copies of them).
_BATCH_CORNERS = 1 << 18


def triangulate(sizes, corners, points) -> tuple[np.ndarray, np.ndarray]:
    """Cut polygons into triangles (see the module documentation for the rules).

    Parameters
    ----------
    sizes : (P,) array_like of integers
        Corners of each polygon, every one at least 3 (USD's ``faceVertexCounts``).
    corners : (sum(sizes),) array_like of integers
        The polygons' vertex indices one polygon after the other, each in its cyclic order
        (USD's ``faceVertexIndices``), within ``[0, len(points))``.
    points : (V, 3) array_like of real numbers
        Vertex positions the shapes are judged by (a reader passes its first frame).

    Returns
    -------
    triangles : (sum(sizes - 2), 3) int64
        The triangles of polygon 0, then of polygon 1, ...
    polygon_of_triangle : (sum(sizes - 2),) int64
        The polygon each triangle comes from (non-decreasing).

    Raises
    ------
    ValueError
        A size below 3, ``corners`` of another length than ``sum(sizes)``, an index outside
        ``points`` or ``points`` not ``(V, 3)``.
    """
    sizes, corners, points = _checked(sizes, corners, points)
    offsets = np.concatenate(([0], np.cumsum(sizes)))
    per_polygon = sizes - 2
    first_triangle = np.concatenate(([0], np.cumsum(per_polygon)))
    triangles = np.empty((int(first_triangle[-1]), 3), np.int64)
    for n in np.unique(sizes).tolist():
        same_size = np.flatnonzero(sizes == n)
        # In batches: the shape tests hold a few float64 copies of the batch's corners.
        for polygons in np.array_split(same_size, -(-same_size.size * n // _BATCH_CORNERS)):
            rings = corners[offsets[polygons, None] + np.arange(n)]
            rows = first_triangle[polygons]
            if n == 3:
                triangles[rows] = rings
                continue
            fan = _convex_on_its_plane(points[rings])
            _write_fans(triangles, rows[fan], rings[fan])
            for row, ring in zip(rows[~fan].tolist(), rings[~fan]):
                triangles[row : row + n - 2] = ring[_ear_clip(_projected(points[ring]))]
    polygon_of_triangle = np.repeat(np.arange(sizes.size, dtype=np.int64), per_polygon)
    return triangles, polygon_of_triangle


def reverse_winding(sizes, corners) -> np.ndarray:
    """Each polygon's corners in the opposite cyclic order, from the same first corner
    (``c0, c1, ..., c_n-1`` becomes ``c0, c_n-1, ..., c1``): a left-handed polygon made
    right-handed, and back (the reversal is its own inverse).

    Parameters
    ----------
    sizes : (P,) array_like of integers
    corners : (sum(sizes),) array_like of integers

    Returns
    -------
    (sum(sizes),) array of the dtype of ``corners``
    """
    sizes = np.asarray(sizes).astype(np.int64, copy=False).reshape(-1)
    corners = np.asarray(corners).reshape(-1)
    starts = np.repeat(np.cumsum(sizes) - sizes, sizes)
    local = np.arange(corners.size) - starts
    return corners[starts + np.where(local == 0, 0, np.repeat(sizes, sizes) - local)]


def _checked(sizes, corners, points) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    sizes = np.asarray(sizes).astype(np.int64, copy=False).reshape(-1)
    corners = np.asarray(corners).astype(np.int64, copy=False).reshape(-1)
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points must be (V, 3), got shape {points.shape}")
    if sizes.size and sizes.min() < 3:
        p = int(np.argmax(sizes < 3))
        raise ValueError(f"polygon {p} has {int(sizes[p])} corners; a polygon needs at least 3")
    if int(sizes.sum()) != corners.size:
        raise ValueError(f"the sizes add up to {int(sizes.sum())} corners, but {corners.size} "
                         "corner indices were given")
    outside = (corners < 0) | (corners >= points.shape[0])
    if outside.any():
        c = int(np.argmax(outside))
        raise ValueError(f"corner {c} refers to vertex {int(corners[c])}, outside "
                         f"[0, {points.shape[0]})")
    return sizes, corners, points


def _newell_normals(rings: np.ndarray) -> np.ndarray:
    """(k, 3) Newell normals (twice the vector area) of (k, n, 3) polygons, centred first so
    that large coordinates do not swamp small polygons."""
    centred = rings - rings.mean(axis=1, keepdims=True)
    return np.cross(centred, np.roll(centred, -1, axis=1)).sum(axis=1)


def _convex_on_its_plane(rings: np.ndarray) -> np.ndarray:
    """Which of (k, n, 3) polygons, projected on the plane of their Newell normal, are strictly
    convex, turning once around."""
    normals = _newell_normals(rings)
    length = np.linalg.norm(normals, axis=1)
    unit = normals / np.where(length > 0, length, 1.0)[:, None]
    size = np.linalg.norm(rings - rings.mean(axis=1, keepdims=True), axis=2).max(axis=1)
    incoming = rings - np.roll(rings, 1, axis=1)
    incoming -= np.einsum("kij,kj->ki", incoming, unit)[..., None] * unit[:, None]  # projected
    outgoing = np.roll(incoming, -1, axis=1)
    turns = np.einsum("kij,kj->ki", np.cross(incoming, outgoing), unit)
    along = np.einsum("kij,kij->ki", incoming, outgoing)
    convex = (turns > _CONVEX_TOLERANCE * (size**2)[:, None]).all(axis=1)
    # Every turn the same way is not enough: a pentagram turns the same way twice around.
    once = np.abs(np.arctan2(turns, along).sum(axis=1) - 2 * np.pi) < 1e-3
    return (length > 0) & convex & once


def _write_fans(triangles: np.ndarray, rows: np.ndarray, rings: np.ndarray) -> None:
    """Triangles ``(c0, c_j, c_j+1)`` of each ring, from row ``rows[i]`` on."""
    for j in range(rings.shape[1] - 2):
        triangles[rows + j] = np.stack((rings[:, 0], rings[:, j + 1], rings[:, j + 2]), axis=1)


def _projected(ring: np.ndarray) -> np.ndarray:
    """(n, 2) coordinates of a (n, 3) polygon on the plane of its Newell normal, oriented so that
    the polygon winds counter-clockwise (positive area) when it is simple."""
    normal = _newell_normals(ring[None])[0]
    length = np.linalg.norm(normal)
    if length == 0:  # no area: any plane will do; the ears are all degenerate anyway
        normal, length = np.array([0.0, 0.0, 1.0]), 1.0
    normal = normal / length
    # u, v, normal right-handed: a turn about the normal is a counter-clockwise turn in (u, v).
    helper = np.eye(3)[int(np.argmin(np.abs(normal)))]
    u = np.cross(helper, normal)
    u /= np.linalg.norm(u)
    v = np.cross(normal, u)
    centred = ring - ring.mean(axis=0)
    return np.stack((centred @ u, centred @ v), axis=1)


def _ear_clip(xy: np.ndarray) -> np.ndarray:
    """(n - 2, 3) corner positions (indices into ``xy``) of a triangulation of a polygon.

    An ear is a convex corner whose triangle with its two neighbours holds no other remaining
    corner (on its boundary counts as inside): cutting it off leaves a simple polygon, so for a
    simple polygon every triangle lies inside it. When no corner is an ear (the polygon is not
    simple, or has collinear or repeated corners), the corner turning most to the left is cut.
    """
    n = xy.shape[0]
    scale = float(np.abs(xy).max()) or 1.0
    tolerance = _CONVEX_TOLERANCE * scale * scale
    remaining = list(range(n))
    out = []
    k = 0
    while len(remaining) > 3:
        m = len(remaining)
        best, best_turn = None, -np.inf
        for step in range(m):
            i = (k + step) % m
            a, b, c = remaining[i - 1], remaining[i], remaining[(i + 1) % m]
            turn = _cross(xy[a], xy[b], xy[c])
            if turn > best_turn:
                best, best_turn = i, turn
            if turn > tolerance and not _holds_a_corner(xy, remaining, a, b, c):
                best = i
                break
        a, b, c = remaining[best - 1], remaining[best], remaining[(best + 1) % len(remaining)]
        out.append((a, b, c))
        del remaining[best]
        # Go on from the corner before the one cut: its ear status is the one most likely to
        # have changed, and scanning on from there keeps the triangles from fanning out of one
        # corner into slivers.
        k = (best - 1) % len(remaining)
    out.append(tuple(remaining))
    return np.array(out, dtype=np.int64)


def _cross(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> float:
    """Twice the signed area of triangle a, b, c (positive: counter-clockwise)."""
    return float((b[0] - a[0]) * (c[1] - b[1]) - (b[1] - a[1]) * (c[0] - b[0]))


def _holds_a_corner(xy: np.ndarray, remaining: list, a: int, b: int, c: int) -> bool:
    """Whether a remaining corner other than a, b, c (and not at their positions) lies inside
    or on triangle a, b, c (counter-clockwise)."""
    others = np.array([i for i in remaining if i not in (a, b, c)], dtype=np.int64)
    p = xy[others]
    tri = xy[[a, b, c]]
    same = (p[:, None, :] == tri[None]).all(axis=2).any(axis=1)  # a repeated corner is no obstacle
    inside = np.ones(len(others), dtype=bool)
    for s, e in ((0, 1), (1, 2), (2, 0)):
        edge = tri[e] - tri[s]
        inside &= edge[0] * (p[:, 1] - tri[s, 1]) - edge[1] * (p[:, 0] - tri[s, 0]) >= 0
    return bool((inside & ~same).any())
