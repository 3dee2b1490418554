"""The numba kernels against the slow pure-Python reference: same bytes, same decoder statuses."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from coddyac_batch.entropy import _kernels as K
from coddyac_batch.entropy import (
    coder,
    encode_ints,
    encode_residual_matrix,
    encode_symbols,
)
from tests.entropy._entropy_strategies import ints_with_contexts, residual_matrices, symbol_strings
from tests.naive import entropy as ref


def _kernel_decode_ints(data, contexts, n_contexts):
    out = np.zeros(contexts.size, dtype=np.int64)
    if contexts.size == 0:
        return (K.ST_OK if not data else K.ST_BAD_END), 0, out
    buf = np.frombuffer(data, dtype=np.uint8)
    st_, idx = K._decode_ints(buf, contexts, 0, *coder._int_models(n_contexts), out)
    return st_, idx, out


def _kernel_decode_residuals(data, m, n):
    out = np.zeros((m, n), dtype=np.int64)
    if out.size == 0:
        return (K.ST_OK if not data else K.ST_BAD_END), 0, out
    buf = np.frombuffer(data, dtype=np.uint8)
    st_, idx = K._decode_ints(buf, coder._NO_CONTEXTS, n, *coder._int_models(coder.RES_CONTEXTS),
                              out.reshape(-1))
    return st_, idx, out.reshape(-1)


def _kernel_decode_symbols(data, n, alphabet, order):
    out = np.zeros(n, dtype=np.uint8)
    if n == 0:
        return (K.ST_OK if not data else K.ST_BAD_END), 0, out
    buf = np.frombuffer(data, dtype=np.uint8)
    st_, idx = K._decode_symbols(buf, alphabet, order, *coder._sym_models(alphabet, order), out)
    return st_, idx, out


def _same_decode(kernel_result, ref_result):
    ks, ki, kv = kernel_result
    rs, ri, rv = ref_result
    assert (ks, ki) == (rs, ri)
    # Values decoded before the stop agree too.
    np.testing.assert_array_equal(kv.reshape(-1)[:ri], rv[:ri])


def _mutations(data: bytes, seed: int):
    """A few corrupt variants: truncations, one bit flip, a trailing byte, a byte overwrite."""
    rng = np.random.default_rng(seed)
    out = [data[:k] for k in sorted({0, len(data) // 2, max(len(data) - 1, 0)})]
    if data:
        b = bytearray(data)
        i = int(rng.integers(len(b)))
        b[i] ^= 1 << int(rng.integers(8))
        out.append(bytes(b))
        b = bytearray(data)
        b[int(rng.integers(len(b)))] = int(rng.integers(256))
        out.append(bytes(b))
    out.append(data + bytes([int(rng.integers(256))]))
    out.append(bytes(rng.integers(0, 256, int(rng.integers(0, 12)), dtype=np.uint8)))
    return out


@given(ints_with_contexts(max_size=40), st.integers(0, 2**32 - 1))
def test_ints_kernel_matches_reference(case, seed):
    values, contexts, n_contexts = case
    data = encode_ints(values, contexts, n_contexts)
    assert data == ref.encode_ints(values, contexts, n_contexts)
    for d in [data] + _mutations(data, seed):
        _same_decode(_kernel_decode_ints(d, contexts, n_contexts),
                     ref.decode_ints(d, contexts, n_contexts))


@given(residual_matrices(max_rows=5, max_cols=20), st.integers(0, 2**32 - 1))
def test_residuals_kernel_matches_reference(res, seed):
    data = encode_residual_matrix(res)
    assert data == ref.encode_residual_matrix(res)
    for d in [data] + _mutations(data, seed):
        _same_decode(_kernel_decode_residuals(d, *res.shape),
                     ref.decode_residual_matrix(d, *res.shape))


@given(symbol_strings(max_size=60), st.integers(0, 2**32 - 1))
def test_symbols_kernel_matches_reference(case, seed):
    symbols, alphabet, order = case
    data = encode_symbols(symbols, alphabet, order)
    assert data == ref.encode_symbols(symbols, alphabet, order)
    for d in [data] + _mutations(data, seed):
        _same_decode(_kernel_decode_symbols(d, symbols.size, alphabet, order),
                     ref.decode_symbols(d, symbols.size, alphabet, order))


def test_reference_on_laplacian_block():
    # A longer stream that crosses several model halvings and carry propagations.
    rng = np.random.default_rng(11)
    res = np.round(rng.laplace(0, 2.0, (120, 30))).astype(np.int64)
    res[5, 3] = 2**40
    res[7, 0] = -(2**62 - 1)
    data = encode_residual_matrix(res)
    assert data == ref.encode_residual_matrix(res)
    st_, idx, vals = ref.decode_residual_matrix(data, *res.shape)
    assert st_ == K.ST_OK and idx == res.size
    np.testing.assert_array_equal(vals.reshape(res.shape), res)
    s = rng.choice(5, 4000, p=[0.5, 0.38, 0.05, 0.05, 0.02]).astype(np.uint8)
    assert encode_symbols(s, 5, 2) == ref.encode_symbols(s, 5, 2)
