import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from coddyac_batch.codec.ratecontrol import (
    choose_basis_and_step,
    grid_index,
    grid_step,
    quantization_error,
    step_for_budget,
)


@given(st.integers(0, 2**32 - 1), st.floats(1e-6, 10.0))
def test_step_for_budget_is_feasible_and_nearly_maximal(seed, budget_scale):
    rng = np.random.default_rng(seed)
    coeffs = rng.laplace(scale=rng.uniform(0.1, 5.0), size=(200, 4))
    budget = budget_scale * coeffs.size * 1e-3
    q = step_for_budget(coeffs, budget)
    assert quantization_error(coeffs, q) <= budget
    k = grid_index(q)
    assert grid_step(k) == q, "a step of the grid"
    if quantization_error(coeffs, 1e9) <= budget:
        return  # any step fits: the error saturates at the data's energy
    # What step_for_budget promises: the next grid step (0.27% coarser) breaks the budget; and as
    # the error grows with the step but for small wiggles (a few percent), so does 10% coarser.
    assert quantization_error(coeffs, grid_step(k + 1)) > budget
    assert quantization_error(coeffs, 1.1 * q) > budget


def test_choice_respects_the_error_budget_and_prefers_fewer_bits():
    rng = np.random.default_rng(3)
    eigenvalues = np.array([100.0, 30.0, 5.0, 1.0, 0.2, 0.05])
    coeffs = rng.normal(size=(500, 6)) * np.sqrt(eigenvalues / 500)
    budget = 1.5
    seen = []

    def bits(n, q):
        seen.append((n, q))
        # more coefficients cost more, coarser steps cost less
        return int(n * 500 * max(0.0, np.log2(1 + 1 / q)) + 1000 * n)

    n, q = choose_basis_and_step(eigenvalues, coeffs, budget, bits)
    tail = eigenvalues[n:].sum()
    assert tail + quantization_error(coeffs[:, :n], q) <= budget
    tried = list(seen)
    assert bits(n, q) == min(bits(m, p) for m, p in tried)
    assert all(eigenvalues[m:].sum() < budget for m, _ in tried)


def test_user_fixed_values_are_kept():
    eig = np.array([4.0, 1.0, 0.5])
    coeffs = np.ones((10, 3))
    assert choose_basis_and_step(eig, coeffs, 1.0, lambda n, q: 0, basis_size=2, step=0.25) == (2, 0.25)
    n, q = choose_basis_and_step(eig, coeffs, 1.0, lambda n, q: 0, basis_size=1)
    assert n == 1 and q > 0  # N too small for the budget: still a usable step


@given(st.integers(0, 30), st.integers(0, 6), st.floats(1e-3, 10), st.integers(0, 2 ** 16), st.booleans())
def test_quantization_error_kernel_matches_numpy(rows, cols, step, seed, fortran):
    from tests.naive.ratecontrol import quantization_error_reference
    rng = np.random.default_rng(seed)
    c = rng.normal(scale=5, size=(rows, cols))
    halves = rng.random(c.shape) < 0.2
    c[halves] = step * (np.floor(c[halves]) + 0.5)  # ties: both must round half to even
    if fortran:
        c = np.asfortranarray(c)
    got, want = quantization_error(c, step), quantization_error_reference(c, step)
    # Each residual c - q k may be rounded once (a fused multiply-add, where numba's target has
    # one) or twice (numpy): they differ by up to an ulp of c, so a residual much smaller than
    # c differs relatively more (seen: 1.4e-12 at c = 1.73, q = 0.001).
    cancellation = 2 * np.finfo(np.float64).eps * step * float(np.abs(c).sum())
    assert got == pytest.approx(want, rel=1e-12, abs=max(cancellation, 1e-300))
