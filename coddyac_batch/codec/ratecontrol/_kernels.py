"""numba kernel of the rate control (private; ``ratecontrol.quantization_error`` validates)."""

import numpy as np
from numba import njit


# Reassociating the sum (and fusing multiply-adds) lets LLVM vectorise it. The value decides the
# step, so its bits matter: the compiled loop fixes the order of the sum, so every run on the same
# CPU kind gives the same value whatever the threads; another vector width may move its last
# bits, which can only matter where a grid step's error ties with the budget. Multiplying by
# 1/step instead of dividing can only move a rounding at an exact tie, where both choices leave
# the same error.
@njit(cache=True, nogil=True, fastmath={"reassoc", "contract"})
def quantization_error_kernel(c, step):
    """sum over a 2-D float64 array of (c - step * rint(c / step))^2; rint rounds half to even,
    like numpy's round and the encoder's quantizer."""
    inv = 1.0 / step
    total = 0.0
    rows, cols = c.shape
    for j in range(cols):
        col = 0.0
        for i in range(rows):
            x = c[i, j]
            d = x - step * np.rint(x * inv)
            col += d * d
        total += col
    return total
