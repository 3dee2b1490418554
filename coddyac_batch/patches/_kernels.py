"""numba kernels of the mesh partition (private; the public wrapper is ``partition.py``).

Every array is allocated by the caller and contiguous; vertex ids, adjacency and per-vertex work
arrays are int32 (callers check that the vertex count fits), CSR row starts and face arrays int64.
Membership of the vertex set a search is restricted to is ``stamp[v] == tag``: marking a set is
one pass over it, and nothing has to be cleared between searches. The kernels release the GIL,
so the encoder cuts the mesh on a thread while it codes the connectivity.
"""

import numpy as np
from numba import njit

from coddyac_batch.patches._constants import MAX_TAG  # noqa: F401 - the kernels' tag bound

#: Runs (vertex stars, level sets) up to this length are sorted by insertion, longer in numba.
_SMALL_ROW = 32


@njit(cache=True, nogil=True)
def _sort_row(a, lo, hi):
    """Sort ``a[lo:hi]`` in place."""
    if hi - lo > _SMALL_ROW:
        a[lo:hi].sort()
        return
    for i in range(lo + 1, hi):
        x = a[i]
        j = i - 1
        while j >= lo and a[j] > x:
            a[j + 1] = a[j]
            j -= 1
        a[j + 1] = x


# ----------------------------------------------------------------------------- graph
@njit(cache=True, nogil=True)
def adjacency_count(faces, n, degree):
    """``degree[v]`` (n + 1 entries, shifted by one) = directed triangle edges leaving v."""
    for v in range(n + 1):
        degree[v] = 0
    for f in range(faces.shape[0]):
        for k in range(3):
            a = faces[f, k]
            b = faces[f, (k + 1) % 3]
            if a != b:
                degree[a + 1] += 1
                degree[b + 1] += 1


@njit(cache=True, nogil=True)
def adjacency_fill(faces, n, indptr, indices):
    """Vertex graph of the triangle edges as CSR, rows sorted, without repeats or self loops.

    ``indptr`` holds the prefix sums of :func:`adjacency_count` on entry (room for every directed
    edge); on exit it holds the row starts of the deduplicated rows, packed at the front of
    ``indices``. Returns the number of entries used.
    """
    pos = indptr[:n].copy()
    for f in range(faces.shape[0]):
        for k in range(3):
            a = faces[f, k]
            b = faces[f, (k + 1) % 3]
            if a != b:
                indices[pos[a]] = b
                pos[a] += 1
                indices[pos[b]] = a
                pos[b] += 1
    out = 0
    for v in range(n):
        lo = indptr[v]
        hi = indptr[v + 1]
        indptr[v] = out
        _sort_row(indices, lo, hi)
        last = -1
        for i in range(lo, hi):
            w = indices[i]
            if w != last:
                indices[out] = w
                out += 1
                last = w
    indptr[n] = out
    return out


# ----------------------------------------------------------------------------- search
@njit(cache=True, nogil=True)
def bfs(indptr, indices, source, stamp, tag, dist, queue, start):
    """Breadth-first search from ``source`` over the vertices with ``stamp == tag``.

    Writes ``dist`` (hops) of every vertex reached and lists them, in visiting order, in
    ``queue[start:start + count]``; reached vertices get ``stamp = tag + 1``. Returns count.
    """
    queue[start] = source
    stamp[source] = tag + 1
    dist[source] = 0
    head = start
    tail = start + 1
    while head < tail:
        v = queue[head]
        head += 1
        dv = dist[v] + 1
        for i in range(indptr[v], indptr[v + 1]):
            w = indices[i]
            if stamp[w] == tag:
                stamp[w] = tag + 1
                dist[w] = dv
                queue[tail] = w
                tail += 1
    return tail - start


@njit(cache=True, nogil=True)
def _farthest(queue, lo, hi, dist):
    """Vertex of ``queue[lo:hi]`` farthest by ``dist``, the lowest id among ties."""
    best = queue[lo]
    for i in range(lo + 1, hi):
        v = queue[i]
        if dist[v] > dist[best] or (dist[v] == dist[best] and v < best):
            best = v
    return best


@njit(cache=True, nogil=True)
def _geodesic_order(indptr, indices, perm, lo, hi, stamp, tag, dist_a, dist_b, queue, keys):
    """Order ``perm[lo:hi]``, one connected vertex set, by ``(d_a - d_b, d_a, id)``.

    On entry the set has ``stamp == tag + 1`` and ``dist_a`` holds hops from some vertex of it
    (the search that found it). The seeds: ``a`` farthest from that vertex, ``b`` farthest from
    ``a`` (ties: lowest id). ``d_a - d_b`` is constant along a branch of the set hanging off the
    rest at one place (a limb): if the cut falls in such a plateau, ``d_a`` cuts it across,
    which an order by id would not. Uses stamps ``tag + 1 .. tag + 3``.
    """
    n = hi - lo
    a = _farthest(perm, lo, hi, dist_a)
    bfs(indptr, indices, a, stamp, tag + 1, dist_a, queue, lo)
    b = _farthest(perm, lo, hi, dist_a)
    bfs(indptr, indices, b, stamp, tag + 2, dist_b, queue, lo)
    # |d_a - d_b| <= d_a(b) and d_a <= d_a(b) (b is the farthest from a): a counting sort by
    # d_a - d_b, then each level set (short: a border) by (d_a, id) packed in one int64.
    reach = np.int64(dist_a[b])
    n_ids = np.int64(stamp.size)
    start = np.zeros(2 * reach + 2, dtype=np.int64)
    for i in range(n):
        v = perm[lo + i]
        start[dist_a[v] - dist_b[v] + reach + 1] += 1
    for j in range(2 * reach + 1):
        start[j + 1] += start[j]
    for i in range(n):
        v = perm[lo + i]
        j = dist_a[v] - dist_b[v] + reach
        keys[start[j]] = np.int64(dist_a[v]) * n_ids + v
        start[j] += 1
    level_lo = 0
    for j in range(2 * reach + 1):
        _sort_row(keys, level_lo, start[j])
        level_lo = start[j]
    for i in range(n):
        perm[lo + i] = keys[i] % n_ids


@njit(cache=True, nogil=True)
def _split(indptr, indices, perm, lo, hi, n_left, stamp, tag, dist_a, dist_b, queue, comp, keys):
    """Reorder ``perm[lo:hi]`` so that its first ``n_left`` vertices make the left part.

    The connected components of the set (in the graph restricted to it) are packed in the order
    of their lowest vertex id; the one component the cut at ``n_left`` falls inside, if any, is
    ordered geodesically (:func:`_geodesic_order`), the others keep their search order. Uses
    stamps ``tag .. tag + 3``; ``comp`` is scratch of at least ``hi - lo`` entries.
    """
    for i in range(lo, hi):
        stamp[perm[i]] = tag
    # Components, each listed contiguously in queue[lo:hi] in search order; comp[c] = its start.
    n_comp = 0
    end = lo
    for i in range(lo, hi):
        v = perm[i]
        if stamp[v] == tag:
            comp[n_comp] = end
            n_comp += 1
            end += bfs(indptr, indices, v, stamp, tag, dist_a, queue, end)
    if n_comp == 1:
        perm[lo:hi] = queue[lo:hi]
        _geodesic_order(indptr, indices, perm, lo, hi, stamp, tag, dist_a, dist_b, queue, keys)
        return
    # Components by lowest vertex id (keys: min id * (n_comp) + component).
    for c in range(n_comp):
        c_lo = comp[c]
        c_hi = comp[c + 1] if c + 1 < n_comp else hi
        m = queue[c_lo]
        for i in range(c_lo + 1, c_hi):
            m = min(m, queue[i])
        keys[c] = np.int64(m) * n_comp + c
    keys[:n_comp].sort()
    out = lo
    cut_lo = -1
    cut_hi = -1
    for j in range(n_comp):
        c = keys[j] % n_comp
        c_lo = comp[c]
        c_hi = comp[c + 1] if c + 1 < n_comp else hi
        if out - lo < n_left < out - lo + c_hi - c_lo:
            cut_lo = out
            cut_hi = out + c_hi - c_lo
        for i in range(c_lo, c_hi):
            perm[out] = queue[i]
            out += 1
    if cut_lo >= 0:
        # The cut component's distances (from its search start) are still in dist_a.
        _geodesic_order(indptr, indices, perm, cut_lo, cut_hi, stamp, tag, dist_a, dist_b, queue, keys)


@njit(cache=True, nogil=True)
def bisect(indptr, indices, n_patches, cell, perm, stamp, dist_a, dist_b, queue, comp, keys, max_tag):
    """Recursive geodesic bisection of all ``cell.size`` vertices into ``n_patches`` cells.

    A set that must become ``k`` cells gives its first ``round(size * (k // 2) / k)`` vertices
    (halves rounded up), in :func:`_split` order, to a left part of ``k // 2`` cells and the rest
    to a right part of ``k - k // 2``; cells are numbered left to right. Writes ``cell``;
    ``perm`` (n) ends up listing the vertices cell by cell. Scratch: ``stamp``, ``dist_a``,
    ``dist_b``, ``queue`` (n int32), ``comp`` (n int32), ``keys`` (n int64). Stamps are cleared
    when the tag would pass ``max_tag`` (``MAX_TAG`` for int32 stamps; smaller in tests).
    """
    start_bisection(perm, stamp)
    return bisect_range(indptr, indices, 0, cell.size, n_patches, 0, 0, cell, perm, stamp, dist_a, dist_b, queue,
                        comp, keys, max_tag)


@njit(cache=True, nogil=True)
def start_bisection(perm, stamp):
    """Every vertex in ``perm``, in id order; no stamp set."""
    for v in range(perm.size):
        perm[v] = v
        stamp[v] = 0


@njit(cache=True, nogil=True)
def first_split(indptr, indices, n_patches, perm, stamp, dist_a, dist_b, queue, comp, keys):
    """The first cut of :func:`bisect` (after :func:`start_bisection`, with tag 4): its left part
    is ``perm[:n_left]``, returned. The two parts then bisect independently
    (:func:`bisect_range`, the left one from tag 4 on these stamps, the right one from tag 0 on
    stamps of its own), which gives :func:`bisect`'s cells."""
    n = perm.size
    k_left = n_patches // 2
    n_left = (2 * n * k_left + n_patches) // (2 * n_patches)
    _split(indptr, indices, perm, 0, n, n_left, stamp, 4, dist_a, dist_b, queue, comp, keys)
    return n_left


@njit(cache=True, nogil=True)
def bisect_range(indptr, indices, lo, hi, n_patches, first_cell, tag, cell, perm, stamp, dist_a, dist_b, queue,
                 comp, keys, max_tag):
    """:func:`bisect` of the vertices ``perm[lo:hi]`` into cells ``first_cell ..
    first_cell + n_patches - 1``, the stamps' last tag being ``tag``; returns the next cell.
    ``_split`` reads only what it wrote for the set it cuts, so disjoint ranges may run at once
    on scratch of their own (``cell`` and ``perm`` shared)."""
    depth = 1
    k = n_patches
    while k > 1:
        depth += 1
        k = k - k // 2
    stack = np.empty((2 * depth + 2, 3), dtype=np.int64)
    stack[0, 0] = lo
    stack[0, 1] = hi
    stack[0, 2] = n_patches
    top = 1
    next_cell = first_cell
    while top > 0:
        top -= 1
        lo = stack[top, 0]
        hi = stack[top, 1]
        k = stack[top, 2]
        if k == 1:
            for i in range(lo, hi):
                cell[perm[i]] = next_cell
            next_cell += 1
            continue
        k_left = k // 2
        n_left = (2 * (hi - lo) * k_left + k) // (2 * k)
        tag += 4
        if tag > max_tag:  # start again: older stamps must stay below the tag
            stamp[:] = 0
            tag = 4
        _split(indptr, indices, perm, lo, hi, n_left, stamp, tag, dist_a, dist_b, queue, comp, keys)
        # Right part below the left one: the left part is cut first, cells numbered in order.
        stack[top, 0] = lo + n_left
        stack[top, 1] = hi
        stack[top, 2] = k - k_left
        stack[top + 1, 0] = lo
        stack[top + 1, 1] = lo + n_left
        stack[top + 1, 2] = k_left
        top += 2
    return next_cell


# ----------------------------------------------------------------------------- assignment
@njit(cache=True, nogil=True)
def face_lowest_cell(faces, cell, face_patch):
    """Each face's patch: the lowest cell among its corners."""
    for f in range(faces.shape[0]):
        face_patch[f] = min(cell[faces[f, 0]], cell[faces[f, 1]], cell[faces[f, 2]])


@njit(cache=True, nogil=True)
def incidence_count(faces, n, start):
    """``start[v + 1]`` = faces at v (a face repeating v counts once)."""
    for v in range(n + 1):
        start[v] = 0
    for f in range(faces.shape[0]):
        a = faces[f, 0]
        b = faces[f, 1]
        c = faces[f, 2]
        start[a + 1] += 1
        if b != a:
            start[b + 1] += 1
        if c != a and c != b:
            start[c + 1] += 1


@njit(cache=True, nogil=True)
def vertex_owner(faces, face_patch, cell, start, patches, owner):
    """Each vertex's owner: its cell when that patch codes one of its faces, else the patch of
    most of its faces (ties: the lowest); a vertex without faces keeps its cell. ``start``
    holds the prefix sums of :func:`incidence_count`; ``patches`` is scratch of ``start[n]``
    int32."""
    n = cell.size
    pos = start[:n].copy()
    for f in range(faces.shape[0]):
        p = face_patch[f]
        a = faces[f, 0]
        b = faces[f, 1]
        c = faces[f, 2]
        patches[pos[a]] = p
        pos[a] += 1
        if b != a:
            patches[pos[b]] = p
            pos[b] += 1
        if c != a and c != b:
            patches[pos[c]] = p
            pos[c] += 1
    for v in range(n):
        lo = start[v]
        hi = start[v + 1]
        own = cell[v]
        if hi > lo:
            _sort_row(patches, lo, hi)
            best = -1
            best_count = 0
            i = lo
            while i < hi:
                p = patches[i]
                j = i + 1
                while j < hi and patches[j] == p:
                    j += 1
                if p == own:
                    best = p
                    break
                # Runs come in increasing patch order: a tie keeps the lower one.
                if j - i > best_count:
                    best = p
                    best_count = j - i
                i = j
            own = best
        owner[v] = own
