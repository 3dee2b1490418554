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
