"""numba kernels of the spatial partition (private; the public wrapper is ``spatial.py``).

Arrays are allocated by the caller and contiguous; vertex ids and cells are int32. The kernels
release the GIL."""

import numpy as np
from numba import njit


@njit(cache=True, nogil=True, inline="always")
def _less(positions, axis, a, b):
    """Whether vertex a comes before b along ``axis``: ties by id, a total order."""
    pa, pb = positions[a, axis], positions[b, axis]
    return pa < pb or (pa == pb and a < b)


@njit(cache=True, nogil=True)
def _select(order, lo, hi, nth, positions, axis):
    """Reorder ``order[lo:hi]`` so that ``order[lo:nth]`` are its ``nth - lo`` first vertices
    along ``axis`` (quickselect, median-of-three pivots)."""
    while hi - lo > 1:
        mid = (lo + hi - 1) // 2
        last = hi - 1
        # Median of three to the end, as the pivot.
        if _less(positions, axis, order[mid], order[lo]):
            order[mid], order[lo] = order[lo], order[mid]
        if _less(positions, axis, order[last], order[lo]):
            order[last], order[lo] = order[lo], order[last]
        if _less(positions, axis, order[mid], order[last]):
            order[mid], order[last] = order[last], order[mid]
        pivot = order[last]
        store = lo
        for i in range(lo, last):
            if _less(positions, axis, order[i], pivot):
                order[i], order[store] = order[store], order[i]
                store += 1
        order[store], order[last] = order[last], order[store]
        if nth == store:
            return
        if nth < store:
            hi = store
        else:
            lo = store + 1


@njit(cache=True, nogil=True)
def kd_cells(positions, n_cells, order, cell):
    """``cell[v]`` (0 .. n_cells - 1) of every vertex: the set of a range of ``k`` cells is split
    across the longest side of its bounding box, its first ``round(size * (k // 2) / k)``
    vertices along it (halves up) to the ``k // 2`` cells of the left part, the rest to the
    right; ``order`` is scratch (n,) int32."""
    n = positions.shape[0]
    for v in range(n):
        order[v] = v
    stack = np.empty((64 + 2 * n_cells, 4), dtype=np.int64)
    stack[0, 0], stack[0, 1], stack[0, 2], stack[0, 3] = 0, n, n_cells, 0
    top = 1
    while top > 0:
        top -= 1
        lo, hi, k, first = stack[top, 0], stack[top, 1], stack[top, 2], stack[top, 3]
        if k == 1 or hi - lo <= 1:
            for i in range(lo, hi):
                cell[order[i]] = first
            continue
        low = np.full(3, np.inf)
        high = np.full(3, -np.inf)
        for i in range(lo, hi):
            for a in range(3):
                x = positions[order[i], a]
                if x < low[a]:
                    low[a] = x
                if x > high[a]:
                    high[a] = x
        axis = 0
        for a in range(1, 3):
            if high[a] - low[a] > high[axis] - low[axis]:
                axis = a
        size = hi - lo
        left = k // 2
        split = lo + (2 * size * left + k) // (2 * k)
        _select(order, lo, hi, split, positions, axis)
        stack[top, 0], stack[top, 1], stack[top, 2], stack[top, 3] = split, hi, k - left, first + left
        stack[top + 1, 0], stack[top + 1, 1], stack[top + 1, 2], stack[top + 1, 3] = lo, split, left, first
        top += 2


@njit(cache=True, nogil=True)
def assign_faces(faces, cell, face_patch, has_own, lowest):
    """Each face to the lowest cell of its corners (``face_patch``); for every corner, whether a
    face at it is in its own cell's patch (``has_own``) and the lowest patch of its faces
    (``lowest``, which starts at the patch count)."""
    for f in range(faces.shape[0]):
        p = min(cell[faces[f, 0]], min(cell[faces[f, 1]], cell[faces[f, 2]]))
        face_patch[f] = p
        for k in range(3):
            v = faces[f, k]
            if cell[v] == p:
                has_own[v] = 1
            if p < lowest[v]:
                lowest[v] = p


@njit(cache=True, nogil=True)
def owners(cell, has_own, lowest, n_patches):
    """Overwrite ``lowest`` with every vertex's owning patch: its cell's where that patch codes
    one of its faces (or it has none), else the lowest patch among its faces'."""
    for v in range(cell.shape[0]):
        if has_own[v] or lowest[v] >= n_patches:
            lowest[v] = cell[v]
