"""Invalid caller arguments raise ValueError naming the shape or dtype."""

from __future__ import annotations

import numpy as np
import pytest

from coddyac_batch.entropy import (
    decode_ints,
    decode_residual_matrix,
    decode_symbols,
    encode_ints,
    encode_residual_matrix,
    encode_symbols,
)

CTX = np.zeros(3, np.int32)


@pytest.mark.parametrize(
    "values,contexts,n_contexts,match",
    [
        (np.zeros((3, 1), np.int64), CTX, 1, r"shape \(3, 1\)"),
        (np.zeros(3, np.float64), CTX, 1, "float64"),
        (np.zeros(3, bool), CTX, 1, "bool"),
        (np.array([2**62, 0, 0], np.int64), CTX, 1, r"2\*\*62"),
        (np.array([-(2**62), 0, 0], np.int64), CTX, 1, r"2\*\*62"),
        (np.array([2**63, 0, 0], np.uint64), CTX, 1, r"2\*\*62"),
        (np.zeros(3, np.int64), np.zeros(4, np.int32), 1, r"\(3,\).*\(4,\)"),
        (np.zeros(3, np.int64), np.zeros((3, 1), np.int32), 1, r"shape \(3, 1\)"),
        (np.zeros(3, np.int64), np.zeros(3, np.float32), 1, "float32"),
        (np.zeros(3, np.int64), np.array([0, 1, 2], np.int32), 2, r"\[0, 2\]"),
        (np.zeros(3, np.int64), np.array([0, -1, 0], np.int32), 2, r"\[-1, 0\]"),
        (np.zeros(3, np.int64), CTX, 0, "n_contexts"),
        (np.zeros(3, np.int64), CTX, 2**21, "n_contexts"),
        (np.zeros(3, np.int64), CTX, 1.0, "n_contexts"),
        (np.zeros(3, np.int64), CTX, True, "n_contexts"),
    ],
)
def test_encode_ints_rejects(values, contexts, n_contexts, match):
    with pytest.raises(ValueError, match=match):
        encode_ints(values, contexts, n_contexts)


def test_decode_ints_rejects():
    with pytest.raises(ValueError, match="contexts"):
        decode_ints(b"", np.zeros((2, 2), np.int32), 1)
    with pytest.raises(ValueError, match="n_contexts"):
        decode_ints(b"", CTX, 0)
    with pytest.raises(ValueError, match="bytes"):
        decode_ints("abc", CTX, 1)
    with pytest.raises(ValueError, match=r"int64 array of shape \(2,\)"):
        decode_ints(np.zeros(2, np.int64), CTX, 1)


@pytest.mark.parametrize(
    "res,match",
    [
        (np.zeros(5, np.int64), r"2-D.*shape \(5,\)"),
        (np.zeros((2, 2, 2), np.int64), r"shape \(2, 2, 2\)"),
        (np.zeros((2, 2), np.float32), "float32"),
        (np.full((2, 2), 2**62, np.int64), r"2\*\*62"),
    ],
)
def test_encode_residual_matrix_rejects(res, match):
    with pytest.raises(ValueError, match=match):
        encode_residual_matrix(res)


@pytest.mark.parametrize("m,n", [(-1, 3), (3, -1), (2.0, 3), (None, 3), (2**31, 2**31)])
def test_decode_residual_matrix_rejects(m, n):
    with pytest.raises(ValueError):
        decode_residual_matrix(b"", m, n)


@pytest.mark.parametrize(
    "symbols,alphabet,order,match",
    [
        (np.array([0, 5], np.uint8), 5, 0, r"\[0, 5\]"),
        (np.zeros((2, 2), np.uint8), 5, 0, r"shape \(2, 2\)"),
        (np.zeros(2, np.float64), 5, 0, "float64"),
        (np.zeros(2, np.uint8), 0, 0, "alphabet_size"),
        (np.zeros(2, np.uint8), 257, 0, "alphabet_size"),
        (np.zeros(2, np.uint8), 5, 7, "order"),
        (np.zeros(2, np.uint8), 200, 3, "model entries"),
        (np.zeros(2, np.uint8), 5, -1, "order"),
    ],
)
def test_encode_symbols_rejects(symbols, alphabet, order, match):
    with pytest.raises(ValueError, match=match):
        encode_symbols(symbols, alphabet, order)


def test_decode_symbols_rejects():
    with pytest.raises(ValueError, match="n must"):
        decode_symbols(b"", -1, 5, 0)
    with pytest.raises(ValueError, match="alphabet_size"):
        decode_symbols(b"", 3, 300, 0)
    with pytest.raises(ValueError, match="order"):
        decode_symbols(b"", 3, 5, 7)
