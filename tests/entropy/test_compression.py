"""Coded sizes against the empirical entropy (deterministic data, no timing)."""

from __future__ import annotations

import numpy as np
import pytest

from coddyac_batch.entropy import encode_ints, encode_residual_matrix, encode_symbols


def _entropy_bits(values, contexts=None) -> float:
    """Zero-order empirical entropy, summed over contexts, in bits."""
    values = np.asarray(values).ravel()
    contexts = np.zeros(values.size, np.int64) if contexts is None else np.asarray(contexts).ravel()
    total = 0.0
    for c in np.unique(contexts):
        _, counts = np.unique(values[contexts == c], return_counts=True)
        total -= float((counts * np.log2(counts / counts.sum())).sum())
    return total


def _assert_near_entropy(n_bytes: int, entropy_bits: float, rel=0.05, slack=64):
    bound = entropy_bits / 8 * (1 + rel) + slack
    assert n_bytes <= bound, f"{n_bytes} bytes > {bound:.0f} (entropy {entropy_bits / 8:.0f} bytes)"


@pytest.mark.parametrize("scale", [0.3, 1.5, 4.0])
def test_iid_laplacian_single_context(scale):
    rng = np.random.default_rng(31)
    v = np.round(rng.laplace(0, scale, 200_000)).astype(np.int64)
    ctx = np.zeros(v.size, np.int32)
    _assert_near_entropy(len(encode_ints(v, ctx, 1)), _entropy_bits(v))


@pytest.mark.parametrize("p", [0.2, 0.6])
def test_iid_geometric(p):
    rng = np.random.default_rng(32)
    v = rng.geometric(p, 200_000).astype(np.int64) - 1  # one-sided: only even zigzag codes
    _assert_near_entropy(len(encode_ints(v, np.zeros(v.size, np.int32), 1)), _entropy_bits(v))


def test_laplacian_many_contexts():
    rng = np.random.default_rng(33)
    n_ctx = 30
    ctx = rng.integers(0, n_ctx, 300_000).astype(np.int32)
    scales = np.geomspace(0.2, 6.0, n_ctx)
    v = np.round(rng.laplace(0, 1, ctx.size) * scales[ctx]).astype(np.int64)
    _assert_near_entropy(len(encode_ints(v, ctx, n_ctx)), _entropy_bits(v, ctx))


def test_residual_matrix_near_entropy():
    rng = np.random.default_rng(34)
    m, n = 10_000, 24
    scale = 2.5 * 0.88 ** np.arange(n)
    res = np.round(rng.laplace(0, 1, (m, n)) * scale).astype(np.int64)
    k = np.minimum(np.arange(n), 15)[None, :].repeat(m, 0)
    _assert_near_entropy(len(encode_residual_matrix(res)), _entropy_bits(res, k))


def test_residual_buckets_help_when_magnitudes_correlate():
    # Per-vertex scale shared by all coefficients (as prediction errors are): the bucket of
    # |r[m, k-1]| should beat contexts made of the coefficient class alone.
    rng = np.random.default_rng(35)
    m, n = 20_000, 30
    scale = np.exp(rng.normal(0, 0.8, m))[:, None] * (3.0 * 0.9 ** np.arange(n))[None, :]
    res = np.round(rng.laplace(0, 1, (m, n)) * scale).astype(np.int64)
    k_only = np.minimum(np.arange(n), 15)[None, :].repeat(m, 0).ravel().astype(np.int32)
    with_buckets = len(encode_residual_matrix(res))
    without = len(encode_ints(res.ravel(), k_only, 16))
    assert with_buckets < 0.985 * without


def test_clers_like_symbols_near_entropy():
    rng = np.random.default_rng(36)
    s = rng.choice(5, 200_000, p=[0.5, 0.38, 0.05, 0.05, 0.02]).astype(np.uint8)
    h0 = _entropy_bits(s)
    _assert_near_entropy(len(encode_symbols(s, 5, 0)), h0)
    # Order 2 has 25 contexts to learn on i.i.d. data: still close to the order-0 entropy.
    _assert_near_entropy(len(encode_symbols(s, 5, 2)), h0)


def test_order2_captures_dependence():
    # A Markov chain of order 2: the order-2 model must get near its conditional entropy.
    rng = np.random.default_rng(37)
    n, a = 100_000, 4
    trans = rng.dirichlet(np.full(a, 0.3), size=a * a)
    s = np.zeros(n, np.uint8)
    for i in range(2, n):
        s[i] = rng.choice(a, p=trans[s[i - 2] * a + s[i - 1]])
    ctx = np.concatenate([[0, s[0]], s[:-2].astype(np.int64) * a + s[1:-1]])
    _assert_near_entropy(len(encode_symbols(s, a, 2)), _entropy_bits(s, ctx))
    assert len(encode_symbols(s, a, 2)) < len(encode_symbols(s, a, 0))
