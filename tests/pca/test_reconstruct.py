"""pca.reconstruct (a numba kernel after the BLAS product) against the numpy formula it replaces."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from coddyac_batch.pca import projection, reconstruct


def _reference(coefficients, basis, mean):
    """(F, v, 3) float32 of basis x coefficients + mean, as numpy writes it (float64, then rounded)."""
    x = basis @ coefficients.astype(np.float64).T + mean[:, None]
    return x.reshape(len(mean) // 3, 3, -1).transpose(0, 2, 1).astype(np.float32)


@settings(deadline=None, max_examples=60)
@given(st.integers(1, 5), st.integers(0, 30), st.integers(1, 4), st.integers(0, 2 ** 32 - 1))
def test_bit_identical_to_the_numpy_formula(frames, v, n, seed):
    rng = np.random.default_rng(seed)
    coefficients = rng.normal(size=(v, n)).astype(np.float32)
    basis, mean = rng.normal(size=(3 * frames, n)), rng.normal(size=3 * frames) * 100
    assert np.array_equal(reconstruct(coefficients, basis, mean), _reference(coefficients, basis, mean))


@settings(deadline=None, max_examples=60)
@given(st.integers(1, 4), st.integers(1, 40), st.integers(1, 4), st.integers(0, 2 ** 32 - 1))
def test_vertices_of_several_bases_go_to_their_places(frames, v, cells, seed):
    """Each cell's trajectories written into one output at its vertices' ids: the same values as
    each cell reconstructed alone and put in place by numpy."""
    rng = np.random.default_rng(seed)
    cell_of = rng.integers(0, cells, v)
    out = np.full((frames, v, 3), np.nan, dtype=np.float32)
    expected = np.empty_like(out)
    for k in range(cells):
        ids = np.flatnonzero(cell_of == k)
        n = int(rng.integers(1, 4))
        coefficients = rng.normal(size=(len(ids), n)).astype(np.float32)
        basis, mean = rng.normal(size=(3 * frames, n)), rng.normal(size=3 * frames)
        assert reconstruct(coefficients, basis, mean, out, ids) is out
        expected[:, ids] = _reference(coefficients, basis, mean)
    assert np.array_equal(out, expected)


def test_blocks_of_vertices_cover_every_row(monkeypatch):
    monkeypatch.setattr(projection, "RECONSTRUCT_BLOCK", 3)
    rng = np.random.default_rng(1)
    coefficients, basis, mean = rng.normal(size=(10, 2)), rng.normal(size=(6, 2)), rng.normal(size=6)
    ids = rng.permutation(12)[:10]
    out = reconstruct(coefficients, basis, mean, np.zeros((2, 12, 3), np.float32), ids)
    assert np.array_equal(out[:, ids], _reference(coefficients, basis, mean))


@pytest.mark.parametrize("out, ids, match", [
    (np.zeros((2, 4, 3), np.float64), [0, 1], "no place"),
    (np.zeros((3, 4, 3), np.float32), [0, 1], "no place"),
    (np.zeros((2, 4, 3), np.float32), [0, 4], "no place"),
    (np.zeros((2, 4, 3), np.float32), [0], "no place"),
])
def test_an_output_that_does_not_fit_is_refused(out, ids, match):
    coefficients, basis, mean = np.ones((2, 1)), np.ones((6, 1)), np.zeros(6)
    with pytest.raises(ValueError, match=match):
        reconstruct(coefficients, basis, mean, out, np.array(ids))


def test_coefficients_that_do_not_fit_the_basis_are_refused():
    with pytest.raises(ValueError, match="do not agree"):
        reconstruct(np.ones((2, 3)), np.ones((6, 2)), np.zeros(6))
    with pytest.raises(ValueError, match="do not agree"):
        reconstruct(np.ones((2, 2)), np.ones((6, 2)), np.zeros(3))


@pytest.mark.parametrize("threads", [2, 3, 8])
def test_threads_give_the_same_values(monkeypatch, threads):
    """Blocks on several threads: each block the same single-threaded product, the same bytes."""
    monkeypatch.setattr(projection, "RECONSTRUCT_BLOCK", 7)
    rng = np.random.default_rng(threads)
    q = rng.integers(-500, 500, size=(100, 5))
    basis, mean = rng.normal(size=(12, 5)), rng.normal(size=12)
    ids = rng.permutation(130)[:100]
    one = reconstruct(q, basis, mean, np.zeros((4, 130, 3), np.float32), ids, 0.01)
    several = reconstruct(q, basis, mean, np.zeros((4, 130, 3), np.float32), ids, 0.01, threads)
    assert np.array_equal(one, several)
    assert np.array_equal(one[:, ids], _reference(q * 0.01, basis, mean))
