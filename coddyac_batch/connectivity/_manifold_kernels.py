"""numba kernels of the manifold preparation (private; the wrapper is ``_manifold.py``): grouping
corners by edge, pairing the edges, gluing and cutting fans, orienting components. The corner
table's conventions are in ``_corner_kernels.py``. The kernels never raise: they return a status code
from ``_constants``. They release the GIL (``nogil=True``), so that worker threads code several
patches at once.
"""

import numpy as np
from numba import njit

from coddyac_batch.connectivity._corner_kernels import _nx, _pv


# ----------------------------------------------------------------------------- grouping
@njit(cache=True, nogil=True)
def _bucket_sort(lo, key, n_lo, order, skey, start):
    """Stable order of items by ``(lo, key)``: counting sort on ``lo``, then each bucket by key.

    Writes ``order`` (item indices), ``skey`` (their keys, contiguous so that the bucket sorts
    and the callers' scans read memory in sequence) and ``start`` (``n_lo + 1`` bucket starts).
    Buckets are vertex stars, almost always small: insertion sort, merge sort above 32 items.
    """
    n = lo.size
    for v in range(n_lo + 1):
        start[v] = 0
    for i in range(n):
        start[lo[i] + 1] += 1
    for v in range(n_lo):
        start[v + 1] += start[v]
    pos = start[:n_lo].copy()
    for i in range(n):
        p = pos[lo[i]]
        order[p] = i
        skey[p] = key[i]
        pos[lo[i]] = p + 1
    for v in range(n_lo):
        s = start[v]
        e = start[v + 1]
        if e - s <= 1:
            continue
        if e - s <= 32:
            for j in range(s + 1, e):
                x = order[j]
                kx = skey[j]
                k = j - 1
                while k >= s and skey[k] > kx:
                    order[k + 1] = order[k]
                    skey[k + 1] = skey[k]
                    k -= 1
                order[k + 1] = x
                skey[k + 1] = kx
        else:
            idx = np.argsort(skey[s:e], kind="mergesort")
            sub = order[s:e].copy()
            sk = skey[s:e].copy()
            for j in range(e - s):
                order[s + j] = sub[idx[j]]
                skey[s + j] = sk[idx[j]]


@njit(cache=True, nogil=True)
def _extra_face_mask(faces, n_v, extra):
    """Mark faces with a repeated index, or with the vertex set of an earlier face.

    Parameters
    ----------
    faces : (T, 3) int64
        Indices in ``[0, n_v)``, ``n_v < 2**31``.
    n_v : int
    extra : (T,) uint8, out
    """
    t = faces.shape[0]
    lo = np.empty(t, np.int64)
    key = np.empty(t, np.int64)
    for f in range(t):
        x = faces[f, 0]
        y = faces[f, 1]
        z = faces[f, 2]
        a = min(x, min(y, z))
        c = max(x, max(y, z))
        lo[f] = a
        key[f] = (x + y + z - a - c) * n_v + c
        extra[f] = 1 if (x == y or y == z or x == z) else 0
    order = np.empty(t, np.int64)
    skey = np.empty(t, np.int64)
    start = np.empty(n_v + 1, np.int64)
    _bucket_sort(lo, key, n_v, order, skey, start)
    for v in range(n_v):
        for i in range(start[v] + 1, start[v + 1]):
            if skey[i] == skey[i - 1]:
                extra[order[i]] = 1


@njit(cache=True, inline="always")
def _edge_key(faces, c):
    """(lower end, 2 * higher end + 1 when the edge runs low -> high) of the edge corner ``c``
    faces."""
    f = c // 3
    j = c - 3 * f
    u = faces[f, (j + 1) % 3]
    w = faces[f, (j + 2) % 3]
    if u < w:
        return u, 2 * w + 1
    return w, 2 * u


@njit(cache=True, nogil=True)
def _pair_edges(faces, n_v, mate, same):
    """Pair the corners of faces sharing an undirected edge with exactly one other face.

    Corner ``3f+j`` faces the edge ``faces[f, j+1] -> faces[f, j+2]`` (indices mod 3). The
    corners are bucketed by the lower end of their edge, and each bucket sorted by the higher
    end; the keys are recomputed from the faces rather than stored (a large mesh's peak memory
    is here: one int32 per corner besides the outputs).

    Parameters
    ----------
    faces : (T, 3) int64
        No repeated index within a face; indices in ``[0, n_v)``; ``3 T < 2**31``.
    n_v : int
    mate : (3T,) int64, out
        The other corner of the edge when exactly two faces share it, else -1.
    same : (3T,) uint8, out
        1 when those two faces traverse the edge in the same direction.
    """
    n = 3 * faces.shape[0]
    start = np.zeros(n_v + 1, np.int64)
    for c in range(n):
        lo, _ = _edge_key(faces, c)
        start[lo + 1] += 1
        mate[c] = -1
        same[c] = 0
    for v in range(n_v):
        start[v + 1] += start[v]
    pos = start[:n_v].copy()
    order = np.empty(n, np.int32)
    for c in range(n):
        lo, _ = _edge_key(faces, c)
        order[pos[lo]] = c
        pos[lo] += 1
    for v in range(n_v):
        s = start[v]
        e = start[v + 1]
        if e - s <= 1:
            continue
        if e - s <= 32:
            for j in range(s + 1, e):
                x = order[j]
                kx = _edge_key(faces, x)[1]
                k = j - 1
                while k >= s and _edge_key(faces, order[k])[1] > kx:
                    order[k + 1] = order[k]
                    k -= 1
                order[k + 1] = x
        else:
            keys = np.empty(e - s, np.int64)
            for j in range(e - s):
                keys[j] = _edge_key(faces, order[s + j])[1]
            idx = np.argsort(keys, kind="mergesort")
            sub = order[s:e].copy()
            for j in range(e - s):
                order[s + j] = sub[idx[j]]
        i = s
        while i < e:
            ki = _edge_key(faces, order[i])[1]
            h = ki >> 1
            j = i + 1
            while j < e and (_edge_key(faces, order[j])[1] >> 1) == h:
                j += 1
            if j - i == 2:
                c = order[i]
                d = order[i + 1]
                mate[c] = d
                mate[d] = c
                sd = 1 if (ki & 1) == (_edge_key(faces, d)[1] & 1) else 0
                same[c] = sd
                same[d] = sd
            i = j


@njit(cache=True, nogil=True)
def _glue(mate, same, flip, co):
    """Opposite corners of the oriented faces: glue each pair that agrees after the flips.

    Reversing face ``f`` (``flip[f] == 1``) swaps its corners 1 and 2.  Pairs that still
    traverse their edge in the same direction are cut (non-orientable surfaces).

    Parameters
    ----------
    mate, same : (3T,)
        From :func:`_pair_edges`.
    flip : (T,) uint8
    co : (3T,) int64, out
        -1 on boundary and cut edges.
    """
    n = mate.size
    for c in range(n):
        co[c] = -1
    for c in range(n):
        m = mate[c]
        if m < c:
            continue
        f = c // 3
        g = m // 3
        if (same[c] ^ flip[f] ^ flip[g]) != 0:
            continue
        jc = c % 3
        jm = m % 3
        rc = 3 * f + 3 - jc if flip[f] and jc != 0 else c
        rm = 3 * g + 3 - jm if flip[g] and jm != 0 else m
        co[rc] = rm
        co[rm] = rc


@njit(cache=True, nogil=True)
def _fan_labels(co, labels):
    """Label the corners of each vertex fan (corners joined across glued edges).

    Parameters
    ----------
    co : (3T,) int64
        Opposite corners, -1 on boundary (cut) edges; consistently oriented.
    labels : (3T,) int64, out
        Fan index of each corner, numbered in order of each fan's lowest corner.

    Returns
    -------
    int
        Number of fans, or -1 when ``co`` is not a valid oriented corner table.
    """
    n = co.size
    for c in range(n):
        labels[c] = -1
    n_lab = 0
    for c in range(n):
        if labels[c] >= 0:
            continue
        lab = n_lab
        n_lab += 1
        labels[c] = lab
        k = c
        closed = False
        guard = 0
        while True:  # swing across the edge ending at the vertex
            o = co[_nx(k)]
            if o < 0:
                break
            k = _nx(o)
            if k == c:
                closed = True
                break
            labels[k] = lab
            guard += 1
            if guard > n:
                return -1
        if not closed:
            k = c
            while True:  # swing the other way, across the edge leaving the vertex
                o = co[_pv(k)]
                if o < 0:
                    break
                k = _pv(o)
                labels[k] = lab
                guard += 1
                if guard > n:
                    return -1
    return n_lab


# ----------------------------------------------------------------------------- orientation
@njit(cache=True, nogil=True)
def _orient_bfs(mate, same, flip, comp):
    """Propagate face orientation over manifold edges, breadth first.

    Parameters
    ----------
    mate : (3T,) int64
        For corner ``c`` (edge ``i`` of face ``c // 3``) the corner of the other face on the same
        undirected edge when exactly two faces share it, else -1.
    same : (3T,) uint8
        1 when the two faces traverse that edge in the same direction (they disagree).
    flip : (T,) uint8, out
        1 for faces to reverse so that each agrees with its BFS parent.
    comp : (T,) int64, out
        Component (BFS tree) index of each face, in order of the lowest face index.

    Returns
    -------
    int
        Number of components.
    """
    n_faces = flip.size
    queue = np.empty(n_faces, np.int64)
    for f in range(n_faces):
        comp[f] = -1
    n_comp = 0
    for root in range(n_faces):
        if comp[root] >= 0:
            continue
        comp[root] = n_comp
        flip[root] = 0
        head = 0
        tail = 0
        queue[tail] = root
        tail += 1
        while head < tail:
            f = queue[head]
            head += 1
            for i in range(3):
                h = 3 * f + i
                m = mate[h]
                if m < 0:
                    continue
                g = m // 3
                if comp[g] >= 0:
                    continue
                comp[g] = n_comp
                flip[g] = flip[f] ^ same[h]
                queue[tail] = g
                tail += 1
        n_comp += 1
    return n_comp


@njit(cache=True, nogil=True)
def _loop_labels(succ, labels):
    """Label the cycles of the permutation ``succ`` (boundary edge -> the next one on its loop)
    0, 1, .. in the order of their lowest edge; returns the number of loops. ``succ`` must be a
    permutation (the caller checked that every edge has one successor and one predecessor)."""
    n = succ.shape[0]
    for i in range(n):
        labels[i] = -1
    count = 0
    for i in range(n):
        if labels[i] >= 0:
            continue
        j = i
        while labels[j] < 0:
            labels[j] = count
            j = succ[j]
        count += 1
    return count
