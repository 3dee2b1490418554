"""Spatially coherent vertex chunks ("patches") that can be coded on their own.

Two cuts are tried: runs of consecutive vertex ids (free to describe, and spatially coherent when
the input numbers its vertices coherently, as scanners and subdivision do), and runs along a
Morton (Z-order) curve of the rest positions (frame 0), coherent whatever the numbering but costing
about ``log2(patches)`` bits per vertex to say which vertex is where. The one with the lower
estimated cost wins. Neighbouring vertices mostly land in the same patch, so most triangles have
all three corners in one patch. Each triangle is assigned to one patch, the one
holding most of its corners (ties: the lowest patch number); its corners owned by other patches
are that patch's *ghost* vertices: they take part in its connectivity but their coefficients are
coded (once) by their owner, so a patch never needs another patch to decode.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Bits per axis of the Morton code (3 x 21 = 63 bits fit in int64).
MORTON_BITS = 21


def _spread_bits(x: np.ndarray) -> np.ndarray:
    """Insert two zero bits between the low 21 bits of each value."""
    x = x.astype(np.uint64) & np.uint64(0x1FFFFF)
    for shift, mask in ((32, 0x1F00000000FFFF), (16, 0x1F0000FF0000FF), (8, 0x100F00F00F00F00F),
                        (4, 0x10C30C30C30C30C3), (2, 0x1249249249249249)):
        x = (x | (x << np.uint64(shift))) & np.uint64(mask)
    return x


def morton_order(points: np.ndarray) -> np.ndarray:
    """Indices sorting (V, 3) points along a Z-order curve of their bounding box (stable)."""
    p = np.asarray(points, dtype=np.float64)
    if len(p) == 0:
        return np.zeros(0, dtype=np.int64)
    lo, hi = p.min(axis=0), p.max(axis=0)
    scale = (2 ** MORTON_BITS - 1) / np.maximum(hi - lo, 1e-300)
    cells = np.clip(((p - lo) * scale).astype(np.int64), 0, 2 ** MORTON_BITS - 1)
    code = _spread_bits(cells[:, 0]) | (_spread_bits(cells[:, 1]) << np.uint64(1)) \
        | (_spread_bits(cells[:, 2]) << np.uint64(2))
    return np.argsort(code, kind="stable").astype(np.int64)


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
        vertex = faces.ravel()
        foreign = self.owner[vertex] != corner_patch
        pairs = corner_patch[foreign] * len(self.owner) + vertex[foreign]
        return int(np.unique(pairs).size)

    def estimated_bits(self, faces: np.ndarray) -> float:
        """Rough cost of the cut: ghosts (an id, a vertex-order jump, lost predictions: about 40
        bits each, measured on dance) plus the entropy of the owner of consecutive vertex ids."""
        changes = np.count_nonzero(np.diff(self.owner)) + 1
        owner_bits = changes * (np.log2(max(len(self.owner), 2)) + np.log2(max(self.n_patches, 2)))
        return 40.0 * self.ghost_count(faces) + min(owner_bits, len(self.owner) * np.log2(self.n_patches) + 64)


def partition(rest_positions: np.ndarray, faces: np.ndarray, chunk_vertices: int) -> Partition:
    """Cut the vertices into patches of at most ``chunk_vertices`` and assign every face.

    Parameters
    ----------
    rest_positions : (V, 3) float, positions in one frame (the first)
    faces : (T, 3) int64
    chunk_vertices : int >= 1
    """
    if chunk_vertices < 1:
        raise ValueError(f"chunk_vertices must be at least 1, got {chunk_vertices}")
    n = len(rest_positions)
    n_patches = max(1, -(-n // chunk_vertices))
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    by_range = np.arange(n) // chunk_vertices
    if n_patches == 1:
        return _assign(by_range, f, 1)
    by_morton = np.empty(n, dtype=np.int64)
    by_morton[morton_order(rest_positions)] = np.arange(n) // chunk_vertices
    candidates = [_assign(by_range, f, n_patches), _assign(by_morton, f, n_patches)]
    return min(candidates, key=lambda c: c.estimated_bits(f))


def _assign(owner: np.ndarray, faces: np.ndarray, n_patches: int) -> Partition:
    if len(faces) == 0:
        return Partition(owner, np.zeros(0, dtype=np.int64), n_patches)
    corners = owner[faces]
    a, b, c = corners[:, 0], corners[:, 1], corners[:, 2]
    # Majority owner; without a majority (three different patches) the lowest patch number.
    majority = np.where((a == b) | (a == c), a, np.where(b == c, b, np.minimum(np.minimum(a, b), c)))
    return Partition(owner, majority, n_patches)
