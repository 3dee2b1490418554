"""Choosing the basis size N and the step q for a target KG error.

Two facts make the error known before anything is coded:

* truncation: the discarded eigenvalues of the Gram matrix sum to ``||A - A_N||_F^2``;
* quantization: the prediction runs on integers, so every decoded coefficient is exactly
  ``q * round(c / q)`` whatever the predictor, and its error ``c - q round(c / q)`` lies in the
  span of the (orthonormal) basis, orthogonal to the truncation error.

So ``||A - A'||^2 = truncation(N) + sum (c - q round(c / q))^2`` can be evaluated for any (N, q)
from the coefficients alone, and the rate can be measured by coding the residuals for real.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from ._ratecontrol_kernels import quantization_error_kernel


def quantization_error(coefficients: np.ndarray, step: float) -> float:
    """``sum (c - q round(c / q))^2`` over a (V, N) coefficient array (rate control evaluates it
    over a 65536-vertex sample for every step it tries: a kernel, not numpy temporaries)."""
    c = np.asarray(coefficients, dtype=np.float64)
    if c.ndim != 2:
        c = c.reshape(len(c), -1) if c.ndim else c.reshape(1, 1)
    return float(quantization_error_kernel(c, float(step)))


def _quantization_error_reference(coefficients: np.ndarray, step: float) -> float:
    c = np.asarray(coefficients, dtype=np.float64)
    return float(np.sum((c - step * np.round(c / step)) ** 2))


def step_for_budget(coefficients: np.ndarray, budget: float, iterations: int = 8) -> float:
    """Largest step (to within about 5%) whose quantization error stays within ``budget``.

    Parameters
    ----------
    coefficients : (V, N) float64
    budget : float, squared error allowed for quantization (> 0)
    """
    if not budget > 0:
        raise ValueError(f"quantization budget must be positive, got {budget}")
    count = max(coefficients.size, 1)
    # The uniform-noise model q^2 / 12 per value overestimates the error of small coefficients,
    # so its step is (almost always) feasible: start there and grow.
    lo = math.sqrt(12.0 * budget / count)
    if quantization_error(coefficients, lo) > budget:
        hi = lo
        while quantization_error(coefficients, lo) > budget and lo > 1e-300:
            hi, lo = lo, lo / 2
    else:
        hi = lo * 1.5
        grow = 0
        while quantization_error(coefficients, hi) <= budget and grow < 60:
            lo, hi = hi, hi * 1.5
            grow += 1
    for _ in range(iterations):
        mid = math.sqrt(lo * hi)
        if quantization_error(coefficients, mid) <= budget:
            lo = mid
        else:
            hi = mid
    return lo


def choose_basis_and_step(eigenvalues: np.ndarray, coefficients: np.ndarray, budget: float,
                          measure_bits: Callable[[int, float], int], basis_size: int | None = None,
                          step: float | None = None, patience: int = 4,
                          coefficient_share: float = 1.0) -> tuple[int, float]:
    """N and q meeting ``truncation(N) + quantization(N, q) <= budget`` with the fewest bits.

    Parameters
    ----------
    eigenvalues : (3F,) descending eigenvalues of the Gram matrix that was decomposed
    coefficients : (V, N_max) float64 projections onto the first N_max eigenvectors
    budget : float, allowed squared error ``(kg / 100)^2 * ||A - E(A)||^2``
    measure_bits : callable (N, q) -> bits of the archive parts that depend on them
    basis_size, step : fixed by the user, or None to choose
    patience : stop growing N after this many sizes without improvement
    coefficient_share : part of the room left by truncation given to the coefficients' rounding
        (the rest goes to rounding the basis)

    Returns
    -------
    (N, q)
    """
    n_max = coefficients.shape[1]
    tails = np.concatenate([np.cumsum(eigenvalues[::-1])[::-1], [0.0]])
    truncation = lambda n: float(tails[n]) if n < len(tails) else 0.0  # noqa: E731
    if basis_size is not None and step is not None:
        return basis_size, step
    if basis_size is not None:
        n = min(basis_size, n_max)
        room = budget - truncation(n)
        # An N too small for the target still gets a step: one that adds 5% to its truncation error.
        room = room if room > 0 else 0.05 * max(truncation(n), 1e-300)
        return basis_size, step_for_budget(coefficients[:, :n], coefficient_share * room)
    candidates = [n for n in range(1, n_max + 1) if truncation(n) < budget] or [n_max]
    tried: dict[int, tuple[int, float]] = {}

    def evaluate(n: int):
        if n not in tried:
            if step is not None:
                if truncation(n) + quantization_error(coefficients[:, :n], step) / coefficient_share > budget \
                        and n != candidates[-1]:
                    tried[n] = (None, step)
                    return
                q = step
            else:
                q = step_for_budget(coefficients[:, :n], coefficient_share * (budget - truncation(n)))
            tried[n] = (measure_bits(n, q), q)

    def best() -> int:
        feasible = [n for n, (bits, _) in tried.items() if bits is not None]
        return min(feasible, key=lambda n: (tried[n][0], n)) if feasible else candidates[-1]

    # Coarse: every `stride`-th size until `patience` of them bring nothing; then halve the
    # stride around the best size found so far. The rate is close to unimodal in N, so this finds
    # its minimum with a logarithmic number of evaluations.
    stride = max(1, len(candidates) // 16)
    stale = 0
    for n in candidates[::stride]:
        before = best() if tried else None
        evaluate(n)
        stale = 0 if before is None or best() != before else stale + 1
        if stale >= patience:
            break
    lo, hi = candidates[0], candidates[-1]
    while stride > 1:
        stride = max(1, stride // 2)
        centre = best()
        for n in (centre - stride, centre + stride):
            if lo <= n <= hi:
                evaluate(n)
    centre = best()
    for n in (centre - 1, centre + 1):
        if lo <= n <= hi:
            evaluate(n)
    n = best()
    if tried.get(n, (None,))[0] is None:
        evaluate(n)
    return n, tried[n][1]
