"""Format version 1 golden vectors, and the symbol orders added by archive format version 4:
these bytes are frozen (docs/format/entropy.md).

If one of these fails, the stream format changed: that needs a new format version, not a new
expected value.
"""

from __future__ import annotations

import zlib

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
from tests.naive import entropy as ref

SMALL = [
    ("ints", lambda: encode_ints([0], [0], 1), "0000"),
    ("ints", lambda: encode_ints([0, -1, 5, 1000, -(2**62 - 1)], [0, 0, 1, 1, 0], 2),
     "096b5fcbcadadb50d9ffffffff6238"),
    ("residuals", lambda: encode_residual_matrix(np.array([[3, -1, 0, 0], [20, 2, -2, 1]])),
     "5b3de354b24bc9"),
    ("symbols", lambda: encode_symbols(np.array([0, 1, 2, 0, 0, 4, 1], np.uint8), 5, 2),
     "2cdba913"),
    # Order 4 (from archive format version 4: CLERS streams take orders up to 6).
    ("symbols", lambda: encode_symbols(np.array([0, 1, 0, 1, 2, 0, 1, 0, 1, 3, 0, 1, 0, 1, 2, 7, 0, 1, 0, 1, 2],
                                                np.uint8), 8, 4), "190501f5bb01a4a3a2da"),
]


@pytest.mark.parametrize("kind,make,hexbytes", SMALL)
def test_small_vectors(kind, make, hexbytes):
    assert make().hex() == hexbytes


def _pattern():
    """Deterministic data with no RNG: small values, zeros, sign changes and rare huge escapes."""
    i = np.arange(3000, dtype=np.int64)
    x = (i * 2654435761 + 12345) % 4294967296
    v = np.where(x % 2 == 0, 1, -1) * ((x >> 1) % 7) * ((x >> 4) % 3 == 0)
    v = v + ((x >> 8) % 1000 == 0) * (x << 20)
    s = ((x >> 3) % 5).astype(np.uint8)
    s[(x >> 7) % 4 == 0] = 0
    return x, v, s


def test_pattern_vectors():
    x, v, s = _pattern()
    res = v.reshape(100, 30)
    d = encode_residual_matrix(res)
    assert (len(d), zlib.crc32(d)) == (755, 0xAB3335C0)
    assert d == ref.encode_residual_matrix(res)
    np.testing.assert_array_equal(decode_residual_matrix(d, 100, 30), res)

    ctx = ((x >> 12) % 5).astype(np.int32)
    d = encode_ints(v, ctx, 5)
    assert (len(d), zlib.crc32(d)) == (761, 0x7CD1E9BB)
    np.testing.assert_array_equal(decode_ints(d, ctx, 5), v)

    for order, expected in ((0, (823, 0x5783E16F)), (1, (689, 0x67B5D1E5)), (2, (629, 0x7850934C))):
        d = encode_symbols(s, 5, order)
        assert (len(d), zlib.crc32(d)) == expected
        np.testing.assert_array_equal(decode_symbols(d, s.size, 5, order), s)

    d = encode_symbols((x % 256).astype(np.uint8), 256, 1)
    assert (len(d), zlib.crc32(d)) == (855, 0x80232930)


def test_order4_vector_decodes():
    s = np.array([0, 1, 0, 1, 2, 0, 1, 0, 1, 3, 0, 1, 0, 1, 2, 7, 0, 1, 0, 1, 2], np.uint8)
    np.testing.assert_array_equal(decode_symbols(bytes.fromhex(SMALL[-1][2]), s.size, 8, 4), s)
