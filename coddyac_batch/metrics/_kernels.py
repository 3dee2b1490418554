"""numba kernel of the error metrics (private; the public wrapper is ``metrics.error_chunk``).

The pure-numpy twin is ``metrics._error_chunk_reference``; the tests compare them.

One call reads each input element once or twice and allocates nothing of the chunk's size: per
frame, a first pass over its vertices accumulates the squared errors (their sum and the largest
per-vertex value) and the sum of the original's coordinates relative to the frame's shift (its
first vertex); a second pass, over the same frame while it is still in cache, accumulates the
squared deviations from the frame's mean.  Every sum is a float64 scalar, whatever the input
dtypes (numba compiles one specialization per pair of dtypes and layouts; the wrapper reduces the
dtypes to float32 and float64).  The operations on each element are the reference's, in the same
order (float64 conversion, ``d - a``, ``e0*e0 + e1*e1 + e2*e2``; ``(a - shift) - mean``), so the
per-vertex squared distances, hence ``max_sq``, are bit-identical to the reference; only the
summation order of ``sse`` differs (per-frame sequential sums instead of numpy's pairwise sum),
which changes it by rounding only.

No ``fastmath``: it would let LLVM reassociate the sums and drop the NaN semantics that a broken
decode relies on.  ``nogil=True`` so that threaded schedulers (dask) run chunks concurrently.
"""

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def error_chunk_kernel(a, d, shift, mean, m2):
    """Statistics of the (F, n, 3) chunk ``a`` (original) / ``d`` (decoded), n >= 1.

    Writes the (F, 3) float64 arrays ``shift`` (each frame's first vertex), ``mean`` (the frame's
    mean minus ``shift``) and ``m2`` (sum of squared deviations from the mean); returns
    ``(sse, max_sq)``.  ``max_sq`` is NaN exactly when ``sse`` is (some per-vertex value is NaN:
    each is a sum of squares, so NaN sums only come from NaN terms).
    """
    n_frames = a.shape[0]
    n = a.shape[1]
    sse = 0.0
    max_sq = -np.inf
    for f in range(n_frames):
        s0 = np.float64(a[f, 0, 0])
        s1 = np.float64(a[f, 0, 1])
        s2 = np.float64(a[f, 0, 2])
        frame_sse = 0.0
        t0 = 0.0
        t1 = 0.0
        t2 = 0.0
        for i in range(n):
            x0 = np.float64(a[f, i, 0])
            x1 = np.float64(a[f, i, 1])
            x2 = np.float64(a[f, i, 2])
            e0 = np.float64(d[f, i, 0]) - x0
            e1 = np.float64(d[f, i, 1]) - x1
            e2 = np.float64(d[f, i, 2]) - x2
            q = e0 * e0 + e1 * e1 + e2 * e2
            frame_sse += q
            max_sq = max(max_sq, q)
            t0 += x0 - s0
            t1 += x1 - s1
            t2 += x2 - s2
        sse += frame_sse
        mu0 = t0 / n
        mu1 = t1 / n
        mu2 = t2 / n
        u0 = 0.0
        u1 = 0.0
        u2 = 0.0
        for i in range(n):
            y0 = (np.float64(a[f, i, 0]) - s0) - mu0
            y1 = (np.float64(a[f, i, 1]) - s1) - mu1
            y2 = (np.float64(a[f, i, 2]) - s2) - mu2
            u0 += y0 * y0
            u1 += y1 * y1
            u2 += y2 * y2
        shift[f, 0] = s0
        shift[f, 1] = s1
        shift[f, 2] = s2
        mean[f, 0] = mu0
        mean[f, 1] = mu1
        mean[f, 2] = mu2
        m2[f, 0] = u0
        m2[f, 1] = u1
        m2[f, 2] = u2
    if np.isnan(sse):
        max_sq = np.nan
    return sse, max_sq
