"""The quantization error of a coefficient array in plain numpy (coddyac_batch.codec.ratecontrol
evaluates it with a numba kernel)."""

import numpy as np


def quantization_error_reference(coefficients, step: float) -> float:
    """``sum (c - q round(c / q))^2``, numpy's round halving to even like the encoder's."""
    c = np.asarray(coefficients, dtype=np.float64)
    return float(np.sum((c - step * np.round(c / step)) ** 2))
