"""Hypothesis strategies (and the plain generators behind them) for triangle meshes.

Every strategy draws ``(faces, n_vertices)``: ``faces`` a (T, 3) int64 array of indices in
``[0, n_vertices)``.  The generators are vectorised numpy and deterministic, so benchmarks can
build large meshes with them too.

Coverage: closed genus 0 (subdivided octahedra and icosahedra), tori and multi-handle surfaces,
open grids with random faces removed (boundaries, holes, pinched vertices), Moebius strips, many
components, non-manifold edges (fins), non-manifold vertices (closed surfaces touching at a
vertex), and the defects found in real files: flipped faces, faces with a repeated index,
duplicate faces in either orientation, stray faces on random vertices (zero-area or otherwise),
isolated vertices, shuffled vertex and face order.  ``meshes()`` combines them all.
"""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st

__all__ = [
    "octahedron",
    "icosahedron",
    "subdivide",
    "grid",
    "grid_torus",
    "multi_torus",
    "moebius_strip",
    "touching_at_vertex",
    "concat",
    "closed_genus0_meshes",
    "handle_meshes",
    "open_meshes",
    "nonmanifold_meshes",
    "clean_meshes",
    "meshes",
]


# ----------------------------------------------------------------------------- generators
def octahedron() -> tuple[np.ndarray, int]:
    """Closed genus-0, 8 faces, outward (counter-clockwise) orientation."""
    f = [[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]]
    return np.array(f, dtype=np.int64), 6


def icosahedron() -> tuple[np.ndarray, int]:
    """Closed genus-0, 20 faces, consistently oriented."""
    f = [
        [0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11],
        [1, 5, 9], [5, 11, 4], [11, 10, 2], [10, 7, 6], [7, 1, 8],
        [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9],
        [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1],
    ]  # fmt: skip
    return np.array(f, dtype=np.int64), 12


def subdivide(faces: np.ndarray, n_vertices: int, times: int = 1) -> tuple[np.ndarray, int]:
    """Split every triangle in four (edge midpoints become new vertices) ``times`` times."""
    f = np.asarray(faces, dtype=np.int64)
    n = int(n_vertices)
    for _ in range(times):
        a, b, c = f[:, 0], f[:, 1], f[:, 2]
        e = np.stack([np.stack([a, b], 1), np.stack([b, c], 1), np.stack([c, a], 1)], 1)
        key = np.sort(e, axis=2).reshape(-1, 2)
        uniq, inv = np.unique(key, axis=0, return_inverse=True)
        mid = (n + inv.reshape(-1)).reshape(-1, 3)
        ab, bc, ca = mid[:, 0], mid[:, 1], mid[:, 2]
        f = np.concatenate(
            [np.stack(x, 1) for x in ([a, ab, ca], [ab, b, bc], [ca, bc, c], [ab, bc, ca])]
        )
        n += uniq.shape[0]
    return f, n


def grid(nx: int, ny: int) -> tuple[np.ndarray, int]:
    """Open planar grid of ``nx`` x ``ny`` cells (two triangles each); one boundary loop."""
    i, j = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    i, j = i.ravel(), j.ravel()

    def v(a, b):
        return a * (ny + 1) + b

    p00, p10, p11, p01 = v(i, j), v(i + 1, j), v(i + 1, j + 1), v(i, j + 1)
    f = np.concatenate([np.stack([p00, p10, p11], 1), np.stack([p00, p11, p01], 1)])
    return f.astype(np.int64), (nx + 1) * (ny + 1)


def grid_torus(nx: int, ny: int) -> tuple[np.ndarray, int]:
    """Closed genus-1 torus of ``nx`` x ``ny`` cells (``nx, ny >= 3``), ``2 nx ny`` faces.

    Faces of cell ``(i, j)`` are at rows ``2 (i ny + j)`` and ``2 (i ny + j) + 1``.
    """
    if nx < 3 or ny < 3:
        raise ValueError("a grid torus needs at least 3 x 3 cells")
    i, j = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    i, j = i.ravel(), j.ravel()

    def v(a, b):
        return (a % nx) * ny + (b % ny)

    p00, p10, p11, p01 = v(i, j), v(i + 1, j), v(i + 1, j + 1), v(i, j + 1)
    f = np.empty((2 * nx * ny, 3), dtype=np.int64)
    f[0::2] = np.stack([p00, p10, p11], 1)
    f[1::2] = np.stack([p00, p11, p01], 1)
    return f, nx * ny


def multi_torus(genus: int, ny: int = 3) -> tuple[np.ndarray, int]:
    """Closed orientable surface of the given genus (>= 1), manifold and consistently oriented.

    Two copies of a grid torus with ``genus - 1`` single-cell holes, the second mirrored, glued
    along the hole boundaries (holes three cells apart, so no two glued vertices share an edge
    that is not a hole edge).
    """
    if genus == 1:
        return grid_torus(3 * 2, ny)
    h = genus - 1
    nx = max(3 * h, 3)
    f, n = grid_torus(nx, ny)
    holes = np.array([2 * (3 * a * ny) + k for a in range(h) for k in (0, 1)])
    keep = np.ones(f.shape[0], dtype=bool)
    keep[holes] = False
    a = f[keep]
    b = f[keep][:, ::-1] + n  # mirrored copy
    hole_v = np.unique(f[holes])
    b = np.where(np.isin(b - n, hole_v), b - n, b)  # glue hole boundary vertices
    out = np.concatenate([a, b])
    _, inv = np.unique(out, return_inverse=True)
    out = inv.reshape(out.shape).astype(np.int64)
    return out, int(out.max()) + 1


def moebius_strip(n: int) -> tuple[np.ndarray, int]:
    """Non-orientable strip of ``n >= 3`` quads (``2 n`` faces) with one half twist."""
    top = np.arange(n)
    bot = n + np.arange(n)
    t1 = np.roll(top, -1)
    b1 = np.roll(bot, -1)
    t1[-1], b1[-1] = bot[0], top[0]  # the twist
    f = np.concatenate([np.stack([top, bot, b1], 1), np.stack([top, b1, t1], 1)])
    return f.astype(np.int64), 2 * n


def concat(*meshes: tuple[np.ndarray, int]) -> tuple[np.ndarray, int]:
    """Disjoint union (vertex ids of each mesh shifted past the previous ones)."""
    fs, off = [], 0
    for f, n in meshes:
        fs.append(np.asarray(f, dtype=np.int64).reshape(-1, 3) + off)
        off += int(n)
    return (np.concatenate(fs) if fs else np.zeros((0, 3), np.int64)), off


def touching_at_vertex(m1, m2) -> tuple[np.ndarray, int]:
    """Two meshes glued at a single vertex (vertex 0 of each): a non-manifold vertex."""
    f, n = concat(m1, m2)
    f = np.where(f == m1[1], 0, f)
    f = np.where(f > m1[1], f - 1, f)
    return f, n - 1


# ----------------------------------------------------------------------------- defects
def add_fins(f, n, rng, count):
    """Extra triangles on random existing edges, each with a new vertex: 3+ faces on an edge."""
    if f.shape[0] == 0 or count == 0:
        return f, n
    rows = rng.integers(0, f.shape[0], count)
    k = rng.integers(0, 3, count)
    a = f[rows, k]
    b = f[rows, (k + 1) % 3]
    new = n + np.arange(count)
    return np.concatenate([f, np.stack([a, b, new], 1)]), n + count


def flip_faces(f, rng, frac):
    flip = rng.random(f.shape[0]) < frac
    g = f.copy()
    g[flip] = g[flip][:, ::-1]
    return g


def add_degenerate(f, n, rng, count):
    if n == 0 or count == 0:
        return f
    a = rng.integers(0, n, count)
    b = rng.integers(0, n, count)
    kind = rng.integers(0, 3, count)
    extra = np.where(
        kind[:, None] == 0,
        np.stack([a, a, b], 1),
        np.where(kind[:, None] == 1, np.stack([a, b, a], 1), np.stack([a, a, a], 1)),
    )
    return np.concatenate([f, extra])


def add_duplicates(f, rng, count):
    if f.shape[0] == 0 or count == 0:
        return f
    d = f[rng.integers(0, f.shape[0], count)].copy()
    rev = rng.random(count) < 0.5
    d[rev] = d[rev][:, ::-1]
    d = np.roll(d, 1, axis=1) if rng.random() < 0.5 else d
    return np.concatenate([f, d])


def add_random_faces(f, n, rng, count):
    """Triangles on random distinct vertices (slivers, zero-area faces, arbitrary non-manifold)."""
    if n < 3 or count == 0:
        return f
    extra = np.stack([rng.choice(n, 3, replace=False) for _ in range(count)])
    return np.concatenate([f, extra.astype(np.int64)])


def add_isolated(f, n, rng, count):
    """``count`` unreferenced vertex ids spread among the referenced ones."""
    if count == 0:
        return f, n
    total = n + count
    keep = np.sort(rng.choice(total, n, replace=False)) if n else np.zeros(0, np.int64)
    return (keep[f] if f.size else f), total


def shuffle_vertices(f, n, rng):
    perm = rng.permutation(n)
    return (perm[f] if f.size else f), n


def remove_random_faces(f, rng, frac):
    keep = rng.random(f.shape[0]) >= frac
    return f[keep]


# ----------------------------------------------------------------------------- strategies
@st.composite
def closed_genus0_meshes(draw):
    """Subdivided octahedra / icosahedra (closed, genus 0, consistently oriented)."""
    base = draw(st.sampled_from([octahedron, icosahedron]))()
    return subdivide(*base, times=draw(st.integers(0, 2)))


@st.composite
def handle_meshes(draw):
    """Tori (grid tori of random sizes) and closed surfaces of genus 2 to 4."""
    if draw(st.booleans()):
        return grid_torus(draw(st.integers(3, 9)), draw(st.integers(3, 9)))
    return multi_torus(draw(st.integers(2, 4)), ny=draw(st.integers(3, 5)))


@st.composite
def open_meshes(draw):
    """Grids (one boundary) with random faces removed: holes, several loops, pinched vertices."""
    f, n = grid(draw(st.integers(1, 8)), draw(st.integers(1, 8)))
    frac = draw(st.sampled_from([0.0, 0.1, 0.3]))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    g = remove_random_faces(f, rng, frac)
    return (g if g.shape[0] else f), n


@st.composite
def nonmanifold_meshes(draw):
    """Fins (3+ faces on an edge), closed surfaces touching at a vertex, Moebius strips."""
    kind = draw(st.integers(0, 2))
    if kind == 0:
        f, n = draw(closed_genus0_meshes())
        rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
        return add_fins(f, n, rng, draw(st.integers(1, 4)))
    if kind == 1:
        return touching_at_vertex(draw(closed_genus0_meshes()), draw(closed_genus0_meshes()))
    return moebius_strip(draw(st.integers(3, 12)))


def clean_meshes():
    """Closed consistently oriented manifolds of any genus (no defects)."""
    return st.one_of(closed_genus0_meshes(), handle_meshes())


@st.composite
def meshes(draw, max_components: int = 4):
    """Any combination: several components of every kind, then random defects."""
    parts = draw(
        st.lists(
            st.one_of(
                closed_genus0_meshes(), handle_meshes(), open_meshes(), nonmanifold_meshes()
            ),
            min_size=1,
            max_size=max_components,
        )
    )
    f, n = concat(*parts)
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    if draw(st.booleans()):
        f = flip_faces(f, rng, draw(st.sampled_from([0.05, 0.5])))
    if draw(st.booleans()):
        f = add_degenerate(f, n, rng, draw(st.integers(1, 3)))
    if draw(st.booleans()):
        f = add_duplicates(f, rng, draw(st.integers(1, 3)))
    if draw(st.booleans()):
        f = add_random_faces(f, n, rng, draw(st.integers(1, 3)))
    if draw(st.booleans()):
        f, n = add_fins(f, n, rng, draw(st.integers(1, 2)))
    if draw(st.booleans()):
        f, n = add_isolated(f, n, rng, draw(st.integers(1, 5)))
    if draw(st.booleans()):
        f, n = shuffle_vertices(f, n, rng)
    if draw(st.booleans()):
        f = f[rng.permutation(f.shape[0])]
    return np.ascontiguousarray(f, dtype=np.int64), int(n)
