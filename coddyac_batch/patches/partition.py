"""Compact, connected vertex chunks ("patches") that can be coded on their own.

Each patch is EdgeBreaker-coded without the others, so every patch border costs bits: the ids of
its ghost vertices (below), extra connectivity symbols where the traversal meets the border, and
predictions lost across it. Cuts along vertex ids or a space-filling curve of the positions are
ragged; the vertices are instead cut by **recursive geodesic bisection** of the mesh graph (the
triangle edges), which gives compact, connected patches with short, smooth borders (about
sqrt(patch size) vertices on a surface) whatever the vertex numbering and the pose:

* a vertex set that must become ``k = ceil(size / chunk_vertices)`` patches is split in two: two
  far-apart seeds (``a`` farthest from some vertex of the set, ``b`` farthest from ``a``, in hops
  within the set; ties: the lowest id), the vertices ordered by ``(d_a - d_b, d_a, id)`` and the
  first ``round(size * (k // 2) / k)`` of them (halves rounded up) given to a left part of
  ``k // 2`` patches, the rest to a right part of ``k - k // 2``; the parts are split again until
  ``k`` is 1. Patches are numbered left to right; each holds at least one and at most
  ``chunk_vertices`` vertices. ``d_a`` breaks the ties because ``d_a - d_b`` is constant over a
  limb hanging off the set between the seeds: a cut falling in it then cuts it across (leaving
  its tip apart from the rest of its side) instead of scattering it by vertex id.
* a set that is not connected has its components (isolated vertices included) packed in the
  order of their lowest vertex id; only the one component the cut falls inside is ordered
  geodesically, so at most one component is cut per split.

The positions are not used: the partition depends on the faces and the vertex count only (not on
their order), and it is fully deterministic. The decoder of format version 5 cuts the decoded mesh
with it, so it is part of that format (FORMAT.md section 5): changing it is a new format version.
It runs in numba kernels (``_kernels``) over an int32 CSR graph, in time and memory
linear in the mesh (about 2 s and 100 MiB for 1.8M vertices); from PARALLEL_BISECTION_VERTICES
vertices the two halves of the first cut are bisected on two threads, each with scratch of its
own (28 bytes a vertex more), which gives the same cells.

The bisection puts each vertex in a *cell*. Each triangle is coded in the patch of the lowest
cell among its corners: the triangles straddling the border of two cells all go to one side, so a
patch border follows edges. (Giving each straddling triangle to the cell of two of its corners
sends them alternately to either side: a zig-zag border, a third of whose vertices have a single
triangle in the patch, and EdgeBreaker fronts that copy the zig-zag inward. On Loop-subdivided
meshes the lowest cell halves the split symbols and cuts the ghosts by a third.)

Each vertex is then *owned* by the patch of its cell when that patch codes one of its triangles,
else by the patch coding most of its triangles (ties: the lowest), so a vertex is always owned by
a patch that has a triangle at it and ghosts only occur on patch borders; a vertex without
triangles is owned by its cell. (Keeping a border vertex in its cell keeps it with the
neighbours that predict its coefficients: owning it where most of its triangles are, which the
lowest-cell rule makes the lower patch along every border, cost 0.3-0.4% more residual bits.) A
patch's *ghost* vertices are the corners of its triangles owned by other patches: they take part
in its connectivity but their coefficients are coded (once) by their owner, so a patch never
needs another patch to decode. A patch may own a few more than ``chunk_vertices`` vertices: the
vertices of other cells whose triangles are all in it.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from coddyac_batch.common.kernels import Kernels
from coddyac_batch.patches._constants import MAX_TAG

_k = Kernels("coddyac_batch.patches._kernels")


@dataclass
class Partition:
    """Vertices and faces of every patch.

    Attributes
    ----------
    owner : (V,) int64 -- patch owning each vertex
    face_patch : (T,) int64 -- patch each face is coded in
    n_patches : int
    """

    owner: np.ndarray
    face_patch: np.ndarray
    n_patches: int

    def owned(self, p: int) -> np.ndarray:
        """Global ids of the vertices patch p owns, increasing."""
        return np.flatnonzero(self.owner == p)

    def patch_faces(self, faces: np.ndarray, p: int) -> np.ndarray:
        """Indices of the faces coded in patch p, increasing."""
        return np.flatnonzero(self.face_patch == p)

    def ghost_count(self, faces: np.ndarray) -> int:
        """Corners of faces coded outside their owner's patch, counted once per (patch, vertex)."""
        if len(faces) == 0:
            return 0
        corner_patch = np.repeat(self.face_patch, 3)
        vertex = np.asarray(faces).ravel()
        foreign = self.owner[vertex] != corner_patch
        pairs = corner_patch[foreign] * len(self.owner) + vertex[foreign]
        return int(np.unique(pairs).size)


def partition(n_vertices: int, faces: np.ndarray, chunk_vertices: int,
              cells: np.ndarray | None = None) -> Partition:
    """Cut the vertices into ``ceil(V / chunk_vertices)`` patches and assign every face. Only the
    connectivity is used, so the cut is known before any trajectory is read.

    Parameters
    ----------
    n_vertices : V
    faces : (T, 3) int, indices in ``[0, V)``
    chunk_vertices : int >= 1, most vertices of a bisection cell
    cells : (V,) int32 or None -- the cells, when :func:`bisection_cells` already cut them from
        the same vertex graph (the same faces in any order, corners rotated or not)
    """
    n, f, n_patches = _checked(n_vertices, faces, chunk_vertices)
    if n_patches == 1:
        return Partition(np.zeros(n, dtype=np.int64), np.zeros(len(f), dtype=np.int64), 1)
    return _assign(_bisect(f, n, n_patches) if cells is None else cells, f, n_patches)


def bisection_cells(n_vertices: int, faces: np.ndarray, chunk_vertices: int) -> np.ndarray:
    """The cell (V,) int32 of every vertex: the costly part of :func:`partition`, which depends
    on the faces only through the vertex graph (not on their order)."""
    n, f, n_patches = _checked(n_vertices, faces, chunk_vertices)
    return np.zeros(n, dtype=np.int32) if n_patches == 1 else _bisect(f, n, n_patches)


def _checked(n_vertices: int, faces: np.ndarray, chunk_vertices: int) -> tuple[int, np.ndarray, int]:
    """(V, contiguous int64 faces, patch count), validated."""
    if chunk_vertices < 1:
        raise ValueError(f"chunk_vertices must be at least 1, got {chunk_vertices}")
    n = int(n_vertices)
    f = np.ascontiguousarray(np.asarray(faces, dtype=np.int64).reshape(-1, 3))
    if f.size and (f.min() < 0 or f.max() >= n):
        raise ValueError(f"face indices must lie in [0, {n})")
    n_patches = max(1, -(-n // chunk_vertices))
    if n_patches > 1 and n >= 2 ** 31 - 1:
        raise ValueError(f"{n} vertices: at most 2**31 - 2 supported")
    return n, f, n_patches


def _adjacency(faces: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """CSR vertex graph of the triangle edges: row starts (n + 1,) int64, neighbours int32."""
    indptr = np.empty(n + 1, dtype=np.int64)
    _k.adjacency_count(faces, n, indptr)
    np.cumsum(indptr, out=indptr)
    indices = np.empty(int(indptr[n]), dtype=np.int32)
    used = _k.adjacency_fill(faces, n, indptr, indices)
    indices.resize(used, refcheck=False)  # repeats (shared edges) dropped: about half the room
    return indptr, indices


#: Vertices from which the two halves of the first cut are bisected on two threads: below it the
#: thread costs more than it saves.
PARALLEL_BISECTION_VERTICES = 65_536


def _scratch(n: int) -> tuple:
    """One bisection's scratch: stamp (no stamp set), dist_a, dist_b, queue, comp (int32) and
    keys (int64)."""
    return (np.zeros(n, dtype=np.int32), *(np.empty(n, dtype=np.int32) for _ in range(4)),
            np.empty(n, dtype=np.int64))


def _bisect(faces: np.ndarray, n: int, n_patches: int, max_tag: int = MAX_TAG,
            parallel_from: int = PARALLEL_BISECTION_VERTICES) -> np.ndarray:
    """The bisection cell (n,) int32 of every vertex, cells 0 .. n_patches - 1 (``max_tag``:
    see ``_kernels.bisect``). From ``parallel_from`` vertices the halves of the first cut are
    bisected on two threads, each with scratch of its own: the same cells."""
    indptr, indices = _adjacency(faces, n)
    cell, perm = np.empty(n, dtype=np.int32), np.empty(n, dtype=np.int32)
    left = _scratch(n)
    if n_patches < 4 or n < parallel_from:
        _k.bisect(indptr, indices, n_patches, cell, perm, *left, max_tag)
        return cell
    _k.start_bisection(perm, left[0])
    n_left = _k.first_split(indptr, indices, n_patches, perm, *left)
    k_left = n_patches // 2
    right = _scratch(n)
    with ThreadPoolExecutor(1, thread_name_prefix="coddyac-bisect") as pool:
        done = pool.submit(_k.bisect_range, indptr, indices, n_left, n, n_patches - k_left, k_left, 0, cell, perm,
                           *right, max_tag)
        _k.bisect_range(indptr, indices, 0, n_left, k_left, 0, 4, cell, perm, *left, max_tag)
        done.result()
    return cell


def _assign(cell: np.ndarray, faces: np.ndarray, n_patches: int) -> Partition:
    """Faces to the lowest cell of their corners, vertices to the patch of most of their faces."""
    n = len(cell)
    cell = np.ascontiguousarray(cell, dtype=np.int32)
    face_patch = np.empty(len(faces), dtype=np.int64)
    _k.face_lowest_cell(faces, cell, face_patch)
    start = np.empty(n + 1, dtype=np.int64)
    _k.incidence_count(faces, n, start)
    np.cumsum(start, out=start)
    owner = np.empty(n, dtype=np.int64)
    _k.vertex_owner(faces, face_patch, cell, start, np.empty(int(start[n]), dtype=np.int32), owner)
    return Partition(owner, face_patch, n_patches)
