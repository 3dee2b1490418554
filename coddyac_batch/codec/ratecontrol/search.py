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
from collections.abc import Callable

import numpy as np

from coddyac_batch.codec.ratecontrol._kernels import quantization_error_kernel


def quantization_error(coefficients: np.ndarray, step: float) -> float:
    """``sum (c - q round(c / q))^2`` over a (V, N) coefficient array (rate control evaluates it
    over a 65536-vertex sample for every step it tries: a kernel, not numpy temporaries)."""
    c = np.asarray(coefficients, dtype=np.float64)
    if c.ndim != 2:
        c = c.reshape(len(c), -1) if c.ndim else c.reshape(1, 1)
    return float(quantization_error_kernel(c, float(step)))


#: Steps the rate control chooses from: the powers of 2^(1/STEP_GRID), 0.27% apart. A step on a
#: fixed grid is the same number on every machine and scheduler unless one of its comparisons
#: with the budget falls within rounding of a tie, and the header stores it exactly.
STEP_GRID = 256


def grid_step(k: int) -> float:
    """The k-th step of the grid, ``2^(k / STEP_GRID)``."""
    return 2.0 ** (k / STEP_GRID)


def grid_index(step: float) -> int:
    """The largest k whose grid step is at most ``step`` (> 0)."""
    k = math.floor(math.log2(step) * STEP_GRID)
    # log2 of a grid step may come out a hair either side of k: settle on the exact powers.
    while grid_step(k + 1) <= step:
        k += 1
    while k > -2 ** 20 and grid_step(k) > step:
        k -= 1
    return k


def step_for_budget(coefficients: np.ndarray, budget: float) -> float:
    """Largest step of the grid (:data:`STEP_GRID`) whose quantization error stays within
    ``budget``: the next grid step, 0.27% coarser, exceeds it (where the error grows with the step,
    as it does but for small wiggles; the search brackets and bisects).

    Parameters
    ----------
    coefficients : (V, N) float64
    budget : float, squared error allowed for quantization (> 0)
    """
    if not budget > 0:
        raise ValueError(f"quantization budget must be positive, got {budget}")

    def fits(k: int) -> bool:
        return quantization_error(coefficients, grid_step(k)) <= budget

    count = max(coefficients.size, 1)
    # The uniform-noise model q^2 / 12 per value overestimates the error of small coefficients,
    # so its step is (almost always) feasible: start there and grow by about 1.5x at a time.
    jump = round(STEP_GRID * math.log2(1.5))
    lo = grid_index(math.sqrt(12.0 * budget / count))
    if fits(lo):
        start, hi = lo, lo + jump
        while fits(hi) and hi - start < 60 * jump:
            lo, hi = hi, hi + jump
    else:
        hi = lo
        while not fits(lo) and lo > -1000 * STEP_GRID:
            hi, lo = lo, lo - STEP_GRID
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if fits(mid):
            lo = mid
        else:
            hi = mid
    return grid_step(lo)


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
    basis_size, step : fixed by the user, or None to choose (a basis size past N_max counts as
        N_max)
    patience : stop growing N after this many sizes without improvement
    coefficient_share : part of the room left by truncation given to the coefficients' rounding
        (the rest goes to rounding the basis)

    Returns
    -------
    (N, q)
    """
    n_max = coefficients.shape[1]
    if basis_size is not None:
        # The caller offers no more sizes than the motion has directions.
        basis_size = min(basis_size, n_max)
    tails = np.concatenate([np.cumsum(eigenvalues[::-1])[::-1], [0.0]])
    truncation = lambda n: float(tails[n]) if n < len(tails) else 0.0  # noqa: E731
    if basis_size is not None and step is not None:
        return basis_size, step

    def room(n: int) -> float:
        # An N too small for the target still gets a step: one that adds 5% to its truncation error.
        left = budget - truncation(n)
        return left if left > 0 else 0.05 * max(truncation(n), 1e-300)

    if basis_size is not None:
        return basis_size, step_for_budget(coefficients[:, :basis_size], coefficient_share * room(basis_size))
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
                q = step_for_budget(coefficients[:, :n], coefficient_share * room(n))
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
