"""numba kernel of the reconstruction (private; the public wrapper is ``pca.reconstruct``).

The product basis x coefficients comes out of BLAS as (3F, n) float64, frame-major rows; the
output is (F, V, 3) float32, vertex-major within a frame. One pass adds the mean, rounds to
float32 and writes every value to its vertex's place, instead of numpy's three (the add, the
transposing copy, and for a cell of scattered vertices the scatter of its result).

No ``fastmath``: the float64 add then the rounding are numpy's, so the values are bit-identical
to ``(x + mean).astype(float32)``. ``nogil=True`` so that threaded schedulers run blocks
concurrently.
"""

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def put_trajectories(product, mean, vertices, out):
    """``out[f, vertices[j], c] = float32(product[3 f + c, j] + mean[3 f + c])``."""
    for f in range(out.shape[0]):
        for c in range(3):
            row = 3 * f + c
            shift = mean[row]
            for j in range(vertices.size):
                out[f, vertices[j], c] = np.float32(product[row, j] + shift)
