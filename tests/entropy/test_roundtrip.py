"""Round trips of the three public stream kinds."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from coddyac_batch.entropy import (
    decode_ints,
    decode_residual_matrix,
    decode_symbols,
    encode_ints,
    encode_residual_matrix,
    encode_symbols,
    encode_symbols_shortest,
)
from tests.entropy._entropy_strategies import MAX_ABS, ints_with_contexts, residual_matrices, symbol_strings


@given(ints_with_contexts())
def test_ints_roundtrip(case):
    values, contexts, n_contexts = case
    data = encode_ints(values, contexts, n_contexts)
    out = decode_ints(data, contexts, n_contexts)
    assert out.dtype == np.int64 and out.shape == values.shape
    np.testing.assert_array_equal(out, values)


@given(residual_matrices())
def test_residual_matrix_roundtrip(res):
    data = encode_residual_matrix(res)
    out = decode_residual_matrix(data, *res.shape)
    assert out.dtype == np.int64 and out.shape == res.shape
    np.testing.assert_array_equal(out, res)


@given(symbol_strings())
def test_symbols_roundtrip(case):
    symbols, alphabet, order = case
    data = encode_symbols(symbols, alphabet, order)
    out = decode_symbols(data, symbols.size, alphabet, order)
    assert out.dtype == np.uint8 and out.shape == symbols.shape
    np.testing.assert_array_equal(out, symbols)


@given(symbol_strings())
def test_shortest_symbols_keeps_the_shortest_order(case):
    symbols, alphabet, _ = case
    data, order = encode_symbols_shortest(symbols, alphabet)
    sizes = [len(encode_symbols(symbols, alphabet, k)) for k in (0, 1, 2)]
    assert len(data) == min(sizes) and order == sizes.index(min(sizes))
    np.testing.assert_array_equal(decode_symbols(data, symbols.size, alphabet, order), symbols)
    assert encode_symbols_shortest(symbols, alphabet, (2,)) == (encode_symbols(symbols, alphabet, 2), 2)


@pytest.mark.parametrize("shape", [(0, 0), (0, 5), (5, 0)])
def test_empty_residual_matrix(shape):
    res = np.zeros(shape, dtype=np.int64)
    assert encode_residual_matrix(res) == b""
    out = decode_residual_matrix(b"", *shape)
    assert out.shape == shape and out.dtype == np.int64


def test_empty_ints_and_symbols():
    empty = np.zeros(0, dtype=np.int64)
    ctx = np.zeros(0, dtype=np.int32)
    assert encode_ints(empty, ctx, 3) == b""
    assert decode_ints(b"", ctx, 3).shape == (0,)
    assert encode_symbols(np.zeros(0, np.uint8), 5, 2) == b""
    out = decode_symbols(b"", 0, 5, 2)
    assert out.shape == (0,) and out.dtype == np.uint8


@pytest.mark.parametrize("v", [0, 1, -1, 7, -8, 8, 15, -16, 1000, MAX_ABS, -MAX_ABS])
def test_single_element(v):
    values = np.array([v], dtype=np.int64)
    ctx = np.zeros(1, dtype=np.int32)
    data = encode_ints(values, ctx, 1)
    assert len(data) >= 2
    np.testing.assert_array_equal(decode_ints(data, ctx, 1), values)
    res = values.reshape(1, 1)
    np.testing.assert_array_equal(decode_residual_matrix(encode_residual_matrix(res), 1, 1), res)


def test_all_zeros_is_tiny():
    res = np.zeros((20000, 30), dtype=np.int64)
    data = encode_residual_matrix(res)
    # 600k zeros: the adaptive model drives the cost to ~0.0045 bits each.
    assert len(data) < 600
    np.testing.assert_array_equal(decode_residual_matrix(data, *res.shape), res)
    s = np.zeros(100000, dtype=np.uint8)
    data = encode_symbols(s, 5, 2)
    assert len(data) < 120
    np.testing.assert_array_equal(decode_symbols(data, s.size, 5, 2), s)


def test_heavy_tails_and_extremes_large():
    rng = np.random.default_rng(7)
    n = 20000
    mags = rng.integers(0, 63, n)
    values = (rng.integers(0, 2**62, n, dtype=np.int64) >> (62 - np.minimum(mags, 62)))
    values = np.where(rng.random(n) < 0.5, values, -values)
    values[:4] = [MAX_ABS, -MAX_ABS, MAX_ABS, 0]
    ctx = rng.integers(0, 7, n).astype(np.int32)
    data = encode_ints(values, ctx, 7)
    np.testing.assert_array_equal(decode_ints(data, ctx, 7), values)
    res = values.reshape(-1, 40)
    data = encode_residual_matrix(res)
    np.testing.assert_array_equal(decode_residual_matrix(data, *res.shape), res)


def test_random_62bit_needs_encoder_retry():
    # ~ 8 bytes per value: more than the first output guess (2 bytes/value), so the wrapper has
    # to re-run the kernel with the exact size.
    rng = np.random.default_rng(8)
    values = rng.integers(-MAX_ABS, MAX_ABS, 5000, dtype=np.int64)
    ctx = np.zeros(values.size, dtype=np.int32)
    data = encode_ints(values, ctx, 1)
    assert len(data) > 2 * values.size + 64
    np.testing.assert_array_equal(decode_ints(data, ctx, 1), values)


def test_symbols_large_alphabet_order2():
    rng = np.random.default_rng(9)
    s = rng.integers(0, 256, 3000).astype(np.uint8)
    data = encode_symbols(s, 256, 2)
    np.testing.assert_array_equal(decode_symbols(data, s.size, 256, 2), s)


def test_other_integer_dtypes_and_inputs():
    rng = np.random.default_rng(10)
    v32 = rng.integers(-100, 100, 500).astype(np.int32)
    ctx64 = rng.integers(0, 3, 500)  # int64 contexts are accepted too
    data = encode_ints(v32, ctx64, 3)
    assert data == encode_ints(v32.astype(np.int64), ctx64.astype(np.int32), 3)
    np.testing.assert_array_equal(decode_ints(bytearray(data), ctx64, 3), v32)
    np.testing.assert_array_equal(decode_ints(np.frombuffer(data, np.uint8), ctx64, 3), v32)
    res = rng.integers(-5, 5, (30, 7)).astype(np.int16)
    f_order = np.asfortranarray(res)
    assert encode_residual_matrix(f_order) == encode_residual_matrix(res.astype(np.int64))
    u = np.array([0, 1, 2**62 - 1], dtype=np.uint64)
    np.testing.assert_array_equal(decode_ints(encode_ints(u, np.zeros(3, np.int32), 1),
                                              np.zeros(3, np.int32), 1), u.astype(np.int64))
    as_list = encode_symbols([0, 1, 2, 1], 3, 1)
    assert as_list == encode_symbols(np.array([0, 1, 2, 1], np.uint8), 3, 1)


@given(st.integers(1, 5), st.integers(0, 2))
def test_symbols_order_uses_history(alphabet, order):
    # A periodic string is cheap exactly when the model sees enough history.
    period = np.arange(alphabet, dtype=np.uint8)
    s = np.tile(period, 2000 // alphabet + 1)[:2000]
    data = encode_symbols(s, alphabet, order)
    np.testing.assert_array_equal(decode_symbols(data, s.size, alphabet, order), s)
    if alphabet >= 3 and order >= 1:
        assert len(data) < len(encode_symbols(s, alphabet, 0)) / 4
