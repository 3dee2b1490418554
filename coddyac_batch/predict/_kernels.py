"""numba kernels of the integer predictor (private: see predict.codec for the wrappers). They
release the GIL, so that worker threads predict several patches at once."""

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def _predict_row(q, s, ptr, refs, weights, den, out):
    n = q.shape[1]
    for k in range(n):
        out[k] = 0
    for j in range(ptr[s], ptr[s + 1]):
        r = refs[j]
        w = weights[j]
        for k in range(n):
            out[k] += w * q[r, k]
    d = den[s]
    if d != 1:
        half = d // 2
        for k in range(n):
            out[k] = (out[k] + half) // d


@njit(cache=True, nogil=True)
def _residuals(q, ptr, refs, weights, den, residuals):
    """residuals[s] = q[s] - prediction(s); q is fully known (encoder). Returns 0."""
    pred = np.empty(q.shape[1], dtype=np.int64)
    for s in range(q.shape[0]):
        _predict_row(q, s, ptr, refs, weights, den, pred)
        for k in range(q.shape[1]):
            residuals[s, k] = q[s, k] - pred[k]
    return 0


@njit(cache=True, nogil=True)
def _reconstruct(residuals, ptr, refs, weights, den, q):
    """q[s] = residuals[s] + prediction(s) in coding order (decoder). Returns 0."""
    pred = np.empty(q.shape[1], dtype=np.int64)
    for s in range(q.shape[0]):
        _predict_row(q, s, ptr, refs, weights, den, pred)
        for k in range(q.shape[1]):
            q[s, k] = residuals[s, k] + pred[k]
    return 0


# Adaptive parallelogram weights (predictor "weighted-parallelogram", format version 6): a vertex
# predicted by d >= 2 parallelograms weighs parallelogram j, for coefficient k, by how well it
# predicted the vertex's coefficients 0..k-1, which the decoder has by then. All integers, so both
# sides agree on every machine: E_j = sum of min(diff^2, ERR_CAP), saturated at ERR_CAP;
# w_j = WEIGHT_ONE // (E_j + ERR_FLOOR); prediction floor((sum w_j p_j + W // 2) / W). |p_j| <=
# 3 * 2^40 and w_j <= 2^14, so the sum of up to MAX_WEIGHTED terms stays below 2^59.
WEIGHT_ONE = 1 << 16
ERR_FLOOR = 4
ERR_CAP = 1 << 20
MAX_WEIGHTED = 16


@njit(cache=True, nogil=True)
def _is_weighted(ptr, weights, den, s):
    """Whether vertex s's terms are d >= 2 parallelograms (x, y, o) with weights (1, 1, -1)."""
    d = den[s]
    a = ptr[s]
    if d < 2 or d > MAX_WEIGHTED or ptr[s + 1] - a != 3 * d:
        return False
    for j in range(d):
        if weights[a + 3 * j] != 1 or weights[a + 3 * j + 1] != 1 or weights[a + 3 * j + 2] != -1:
            return False
    return True


@njit(cache=True, nogil=True)
def _weighted_value(q, k, a, d, refs, err, parallelograms):
    """The prediction of coefficient k from the d parallelograms at refs[a:a + 3d], weighted by
    their errors so far (``err``); fills ``parallelograms`` with each one's value."""
    num = 0
    total = 0
    for j in range(d):
        p = q[refs[a + 3 * j], k] + q[refs[a + 3 * j + 1], k] - q[refs[a + 3 * j + 2], k]
        parallelograms[j] = p
        w = WEIGHT_ONE // (err[j] + ERR_FLOOR)
        num += w * p
        total += w
    if total == 0:  # every parallelogram failed badly so far: their plain average
        num = 0
        for j in range(d):
            num += parallelograms[j]
        total = d
    return (num + total // 2) // total


@njit(cache=True, nogil=True)
def _update_errors(value, d, err, parallelograms):
    # |diff| <= 2^10 keeps diff^2 <= ERR_CAP = 2^20 (and a corrupt stream's huge values from
    # overflowing the square).
    for j in range(d):
        diff = parallelograms[j] - value
        sq = diff * diff if -1024 <= diff <= 1024 else ERR_CAP
        e = err[j] + sq
        err[j] = e if e < ERR_CAP else ERR_CAP


@njit(cache=True, nogil=True)
def _weighted(values, ptr, refs, weights, den, out, decoding):
    """:func:`_residuals` (``decoding`` False: ``values`` the coefficients, ``out`` the residuals)
    or :func:`_reconstruct` (True: the other way round, in coding order) with adaptive weights
    where a vertex has several parallelograms. One kernel for both sides: they must agree."""
    q = out if decoding else values
    pred = np.empty(q.shape[1], dtype=np.int64)
    err = np.zeros(MAX_WEIGHTED, dtype=np.int64)
    parallelograms = np.zeros(MAX_WEIGHTED, dtype=np.int64)
    sign = 1 if decoding else -1
    d = 0
    for s in range(q.shape[0]):
        weighted = _is_weighted(ptr, weights, den, s)
        if weighted:
            d = den[s]
            err[:d] = 0
        else:
            _predict_row(q, s, ptr, refs, weights, den, pred)
        for k in range(q.shape[1]):
            p = _weighted_value(q, k, ptr[s], d, refs, err, parallelograms) if weighted else pred[k]
            out[s, k] = values[s, k] + sign * p
            if weighted:
                _update_errors(q[s, k], d, err, parallelograms)
    return 0


# ----------------------------------------------------------------------------- plans
@njit(cache=True, nogil=True)
def _across(faces):
    """The tip of the corner across the edge each corner faces, -1 on a border: corner 3f+k
    faces the edge (faces[f, k+1], faces[f, k+2]); the corners of one edge are found by a stable
    sort of the edge keys (lower end, higher end), and consecutive equal keys paired in both
    directions (first every pair's first corner, then every pair's second: where an edge has
    three corners, the middle one keeps its predecessor's tip). The sort is a counting sort on
    the lower end, then a stable sort of each end's few corners on the higher end."""
    t = faces.shape[0]
    n = 3 * t
    span = np.int64(faces.max()) + 1
    low = np.empty(n, np.int64)
    high = np.empty(n, np.int64)
    start = np.zeros(span + 1, np.int64)
    for f in range(t):
        for k in range(3):
            a = np.int64(faces[f, (k + 1) % 3])
            b = np.int64(faces[f, (k + 2) % 3])
            low[3 * f + k] = min(a, b)
            high[3 * f + k] = max(a, b)
            start[min(a, b) + 1] += 1
    for v in range(span):
        start[v + 1] += start[v]
    fill = start[:span].copy()
    order = np.empty(n, np.int64)
    for c in range(n):
        order[fill[low[c]]] = c
        fill[low[c]] += 1
    for v in range(span):
        s, e = start[v], start[v + 1]
        if e - s > 32:
            sub = order[s:e].copy()
            keys = high[sub]
            idx = np.argsort(keys, kind="mergesort")
            for j in range(e - s):
                order[s + j] = sub[idx[j]]
            continue
        for j in range(s + 1, e):
            x = order[j]
            k = j - 1
            while k >= s and high[order[k]] > high[x]:
                order[k + 1] = order[k]
                k -= 1
            order[k + 1] = x
    across = np.full(n, -1, np.int64)
    for i in range(n - 1):
        c, d = order[i], order[i + 1]
        if low[c] == low[d] and high[c] == high[d]:
            across[c] = faces[d // 3, d % 3]
    for i in range(n - 1):
        c, d = order[i], order[i + 1]
        if low[c] == low[d] and high[c] == high[d]:
            across[d] = faces[c // 3, c % 3]
    return across


@njit(cache=True, nogil=True)
def _sort_quads(quads, lo, hi):
    """Sort rows lo..hi of ``quads`` (x, y, o) lexicographically (insertion sort: a vertex has
    few parallelograms; stable argsorts from the last column when it has many)."""
    if hi - lo > 32:
        block = quads[lo:hi].copy()
        perm = np.arange(hi - lo)
        for col in range(2, -1, -1):
            perm = perm[np.argsort(block[perm, col], kind="mergesort")]
        for i in range(hi - lo):
            quads[lo + i] = block[perm[i]]
        return
    for i in range(lo + 1, hi):
        x0, x1, x2 = quads[i, 0], quads[i, 1], quads[i, 2]
        j = i - 1
        while j >= lo and (quads[j, 0] > x0 or (quads[j, 0] == x0 and (
                quads[j, 1] > x1 or (quads[j, 1] == x1 and quads[j, 2] > x2)))):
            quads[j + 1, 0], quads[j + 1, 1], quads[j + 1, 2] = quads[j, 0], quads[j, 1], quads[j, 2]
            j -= 1
        quads[j + 1, 0], quads[j + 1, 1], quads[j + 1, 2] = x0, x1, x2


@njit(cache=True, nogil=True)
def multi_parallelogram_terms(faces, slot_of_decoded, n_slots, single_ptr, single_refs, single_weights,
                              single_den):
    """(ptr, refs, weights, den) of predictor "multi-parallelogram": each slot's parallelograms
    (x, y, o) in increasing order, weights (1, 1, -1), den their count; a slot with none keeps
    the single plan's terms. A parallelogram of slot s is a corner whose tip, edge ends and
    across tip are all coded before s."""
    counts = np.zeros(n_slots, np.int64)
    t = faces.shape[0]
    across = _across(faces) if t else np.empty(0, np.int64)
    target = np.full(3 * t, -1, np.int64)
    for c in range(3 * t):
        if across[c] < 0:
            continue
        f, k = c // 3, c % 3
        s = slot_of_decoded[faces[f, k]]
        x = slot_of_decoded[faces[f, (k + 1) % 3]]
        y = slot_of_decoded[faces[f, (k + 2) % 3]]
        o = slot_of_decoded[across[c]]
        if s >= 0 and 0 <= x < s and 0 <= y < s and 0 <= o < s:
            target[c] = s
            counts[s] += 1
    first = np.zeros(n_slots + 1, np.int64)
    for s in range(n_slots):
        first[s + 1] = first[s] + counts[s]
    quads = np.empty((first[n_slots], 3), np.int64)
    fill = first[:n_slots].copy()
    for c in range(3 * t):
        s = target[c]
        if s >= 0:
            f, k = c // 3, c % 3
            i = fill[s]
            quads[i, 0] = slot_of_decoded[faces[f, (k + 1) % 3]]
            quads[i, 1] = slot_of_decoded[faces[f, (k + 2) % 3]]
            quads[i, 2] = slot_of_decoded[across[c]]
            fill[s] += 1
    ptr = np.zeros(n_slots + 1, np.int64)
    den = np.empty(n_slots, np.int64)
    for s in range(n_slots):
        if counts[s]:
            ptr[s + 1] = ptr[s] + 3 * counts[s]
            den[s] = counts[s]
        else:
            ptr[s + 1] = ptr[s] + single_ptr[s + 1] - single_ptr[s]
            den[s] = single_den[s]
    refs = np.empty(ptr[n_slots], np.int64)
    weights = np.empty(ptr[n_slots], np.int64)
    for s in range(n_slots):
        p = ptr[s]
        if counts[s]:
            _sort_quads(quads, first[s], first[s + 1])
            for i in range(first[s], first[s + 1]):
                refs[p], refs[p + 1], refs[p + 2] = quads[i, 0], quads[i, 1], quads[i, 2]
                weights[p], weights[p + 1], weights[p + 2] = 1, 1, -1
                p += 3
        else:
            for j in range(single_ptr[s], single_ptr[s + 1]):
                refs[p] = single_refs[j]
                weights[p] = single_weights[j]
                p += 1
    return ptr, refs, weights, den
