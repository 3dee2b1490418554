"""Malformed streams: every truncation, trailing bytes, bit flips and garbage.

The flush makes the set of streams the encoder can write prefix-free and the decoder accepts
exactly that set, so truncation and trailing bytes are always detected.  A flipped bit can turn
one valid stream into another one (any range coder has that), so flips must give either
CorruptArchiveError or a result of the right shape -- never another exception, never a hang.
"""

from __future__ import annotations

import zlib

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
)
from coddyac_batch.errors import CorruptArchiveError
from tests.entropy._entropy_strategies import residual_matrices


def _streams():
    rng = np.random.default_rng(21)
    res = np.round(rng.laplace(0, 1.5, (40, 12))).astype(np.int64)
    res[3, 4] = 123456789
    res[9, 0] = -(2**62 - 1)
    vals = np.round(rng.laplace(0, 4.0, 300)).astype(np.int64)
    ctx = rng.integers(0, 4, vals.size).astype(np.int32)
    sym = rng.choice(5, 600, p=[0.5, 0.38, 0.05, 0.05, 0.02]).astype(np.uint8)
    return [
        ("residuals", encode_residual_matrix(res), lambda d: decode_residual_matrix(d, *res.shape),
         res.shape),
        ("ints", encode_ints(vals, ctx, 4), lambda d: decode_ints(d, ctx, 4), vals.shape),
        ("symbols", encode_symbols(sym, 5, 2), lambda d: decode_symbols(d, sym.size, 5, 2),
         sym.shape),
        ("symbols-o0", encode_symbols(sym, 5, 0), lambda d: decode_symbols(d, sym.size, 5, 0),
         sym.shape),
    ]


STREAMS = _streams()


@pytest.mark.parametrize("name,data,decode,shape", STREAMS, ids=[s[0] for s in STREAMS])
def test_every_truncated_prefix_is_rejected(name, data, decode, shape):
    decode(data)  # the intact stream decodes
    for k in range(len(data)):
        with pytest.raises(CorruptArchiveError):
            decode(data[:k])


@pytest.mark.parametrize("name,data,decode,shape", STREAMS, ids=[s[0] for s in STREAMS])
def test_trailing_bytes_are_rejected(name, data, decode, shape):
    for extra in (b"\x00", b"\xff", b"\x00\x00\x00", bytes(range(7))):
        with pytest.raises(CorruptArchiveError, match="canonical flush|impossible|truncated"):
            decode(data + extra)


@pytest.mark.parametrize("name,data,decode,shape", STREAMS, ids=[s[0] for s in STREAMS])
def test_bit_flips_never_crash(name, data, decode, shape):
    rng = np.random.default_rng(zlib.crc32(name.encode()))
    detected = 0
    trials = 400
    for _ in range(trials):
        b = bytearray(data)
        for _ in range(int(rng.integers(1, 3))):
            i = int(rng.integers(len(b)))
            b[i] ^= 1 << int(rng.integers(8))
        try:
            out = decode(bytes(b))
        except CorruptArchiveError:
            detected += 1
        else:
            assert out.shape == shape
    # Not a guarantee of the format, but a canary: the end check catches nearly all flips.
    assert detected >= 0.9 * trials


@given(st.binary(max_size=64), st.integers(1, 5000))
def test_garbage_terminates(data, n):
    for decode in (
        lambda: decode_residual_matrix(data, n, 3),
        lambda: decode_ints(data, np.zeros(n, np.int32), 1),
        lambda: decode_symbols(data, n, 5, 2),
        lambda: decode_symbols(data, n, 256, 1),
    ):
        try:
            out = decode()
        except CorruptArchiveError:
            continue
        assert out.size in (n, 3 * n)


@given(residual_matrices(max_rows=6, max_cols=10), st.data())
def test_residual_corruptions_hypothesis(res, data_strategy):
    data = encode_residual_matrix(res)
    if not data:
        with pytest.raises(CorruptArchiveError):
            decode_residual_matrix(b"\x00", *res.shape)
        return
    k = data_strategy.draw(st.integers(0, len(data) - 1))
    with pytest.raises(CorruptArchiveError):
        decode_residual_matrix(data[:k], *res.shape)
    i = data_strategy.draw(st.integers(0, len(data) - 1))
    bit = data_strategy.draw(st.integers(0, 7))
    b = bytearray(data)
    b[i] ^= 1 << bit
    try:
        out = decode_residual_matrix(bytes(b), *res.shape)
    except CorruptArchiveError:
        return
    assert out.shape == res.shape


def test_empty_stream_with_bytes_is_rejected():
    with pytest.raises(CorruptArchiveError, match="0 values"):
        decode_ints(b"\x00", np.zeros(0, np.int32), 1)
    with pytest.raises(CorruptArchiveError, match=r"\(0, 4\)"):
        decode_residual_matrix(b"ab", 0, 4)
    with pytest.raises(CorruptArchiveError, match="0 symbols"):
        decode_symbols(b"\x01", 0, 5, 1)


def test_error_messages_name_the_failure():
    data = STREAMS[0][1]
    with pytest.raises(CorruptArchiveError, match="residual stream: stream truncated"):
        decode_residual_matrix(data[:-2], 40, 12)
    # Asking for more values than were written reads past the end.
    with pytest.raises(CorruptArchiveError, match="residual stream"):
        decode_residual_matrix(data, 80, 12)
    # 0xFF.. as the first code word lies above every symbol of a fresh model.
    with pytest.raises(CorruptArchiveError, match="impossible symbol"):
        decode_symbols(b"\xff\xff\xff\xff\xff", 3, 5, 0)


def test_impossible_counts_are_rejected_before_allocating():
    # 2 bytes cannot hold 10**12 values: rejected upfront instead of allocating 8 TB.
    with pytest.raises(CorruptArchiveError, match="cannot hold"):
        decode_residual_matrix(b"\x00\x00", 10**6, 10**6)
    with pytest.raises(CorruptArchiveError, match="cannot hold"):
        decode_ints(b"\x00" * 3, np.zeros(20000, np.int32), 1)
    with pytest.raises(CorruptArchiveError, match="cannot hold"):
        decode_symbols(b"\x00\x00", 10**9, 5, 2)


def test_count_bound_is_safe_for_the_cheapest_streams():
    # All zeros is the cheapest data there is; such streams must pass the upfront check.
    res = np.zeros((100_000, 20), np.int64)
    data = encode_residual_matrix(res)
    np.testing.assert_array_equal(decode_residual_matrix(data, *res.shape), res)
    s = np.zeros(2_000_000, np.uint8)
    data = encode_symbols(s, 2, 0)
    np.testing.assert_array_equal(decode_symbols(data, s.size, 2, 0), s)
