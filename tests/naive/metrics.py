"""The error statistics of one vertex chunk in plain numpy (coddyac_batch.metrics.error_chunk is
a numba kernel of the same partial: count, squared error, largest squared distance, and per frame
and axis a shift, the mean relative to it and the sum of squared deviations)."""

from __future__ import annotations

import numpy as np


def error_chunk_reference(original_chunk, decoded_chunk) -> dict:
    """Partial error statistics of a (F, v, 3) chunk, from two float64 copies of it."""
    a = np.array(original_chunk, dtype=np.float64, copy=True)
    d = np.array(decoded_chunk, dtype=np.float64, copy=True)
    n_frames, n = a.shape[0], a.shape[1]
    if n == 0:
        zeros = np.zeros((n_frames, 3))
        # No vertex, no distance: the largest squared distance is the identity of max, -inf.
        return {"n": 0, "sse": 0.0, "max_sq": -np.inf, "shift": zeros, "mean": zeros.copy(), "m2": zeros.copy()}
    per_vertex = ((d - a) ** 2).sum(axis=2)
    shift = a[:, 0, :].copy()
    relative = a - shift[:, None, :]
    mean = relative.mean(axis=1)
    m2 = ((relative - mean[:, None, :]) ** 2).sum(axis=1)
    return {"n": n, "sse": float(per_vertex.sum()), "max_sq": float(per_vertex.max()), "shift": shift,
            "mean": mean, "m2": m2}
