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
