"""Golden streams of format version 1 (docs/format/connectivity.md), and of the vertex-order mode
added by archive format version 4.

These bytes are the format: if a change to the code alters them, the change breaks every
archive already written.  Only a new format version may add new golden streams; these stay.
"""

from __future__ import annotations

import numpy as np
import pytest

from coddyac_batch.connectivity import clers_string, decode_connectivity, encode_vertex_order
from tests.connectivity._conn_helpers import assert_same_decoded, round_trip

MESSY = [
    [5, 4, 1], [1, 5, 2], [2, 5, 3], [0, 3, 2], [7, 6, 3], [3, 7, 4], [8, 7, 4], [5, 8, 4],
    [5, 8, 6], [5, 6, 3], [6, 0, 1], [6, 1, 7], [7, 1, 2], [7, 2, 8], [0, 2, 8], [8, 0, 6],
    [10, 4, 1], [9, 10, 1], [3, 10, 9], [0, 3, 9], [12, 11, 3], [4, 12, 3], [13, 12, 4],
    [10, 13, 4], [11, 13, 10], [3, 11, 10], [1, 0, 11], [12, 1, 11], [9, 1, 12], [12, 9, 13],
    [0, 9, 13], [11, 0, 13], [1, 0, 0], [14, 18, 19], [15, 19, 20], [21, 20, 16],
    [17, 21, 14], [14, 19, 15], [15, 20, 16], [16, 21, 17], [18, 14, 17],
]  # fmt: skip  (genus 2 with flipped faces, a repeated-index face, a Moebius strip, 2 isolated)

GOLDEN = [
    # (faces, n_vertices, CLERS, connectivity stream, vertex-order stream)
    ([[0, 1, 2]], 3, "DRE", "4342636e010b0100010300000300000000a30925", "01000003000000"),
    (
        [[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]],
        6,
        "CCRCRRE",
        "4342636e010b080001070000040000000017040c1b",
        "0100000500bd5ebfdc0f6e",
    ),
    (
        MESSY,
        24,
        None,
        "4342636e010b290102300200140707050013252615801db1223455f675c418e2a9e9e0c10e5dcb995d8383"
        "6c80cea1cfa038452c5614d50b",
        "01000011132950c0261cd432844be318672c0a83e0190087de2dd21241",
    ),
]


@pytest.mark.parametrize("case", GOLDEN, ids=["triangle", "octahedron", "messy"])
def test_golden(case):
    faces, n, clers, stream_hex, order_hex = case
    faces = np.array(faces, dtype=np.int64)
    enc = round_trip(faces, n)
    if clers is not None:
        assert clers_string(enc.symbols) == clers
    assert enc.stream.hex() == stream_hex
    assert encode_vertex_order(enc.decoded_to_original, n).hex() == order_hex
    # The version-1 stream decodes, forever, to what the encoder means.
    assert_same_decoded(enc.decoded, decode_connectivity(bytes.fromhex(stream_hex)))


# Three interleaved id ranges (how a traversal meets a subdivided mesh's vertices).
INTERLEAVED = [0, 20, 1, 21, 40, 2, 22, 41, 3, 42, 23, 4, 43, 5, 24, 44, 6, 25, 7, 45]

GOLDEN_ORDER_MODES = [
    # (mode, slots, threshold bits, stream): each mode's stream of INTERLEAVED, forced.
    (1, None, None, "0101000d0059a20ca6c1a01410473b7eed9482d70a"),  # PREV2 (format version 1)
    (3, 3, 4, "0103030402054c98c17454000300f77a0003000000000300000094626f"),  # RECENT (version 4)
]


@pytest.mark.parametrize("case", GOLDEN_ORDER_MODES, ids=["prev2", "recent"])
def test_golden_order_modes(case):
    from types import SimpleNamespace

    from coddyac_batch.connectivity import decode_vertex_order
    from coddyac_batch.connectivity.vertex_order import _encode_mode, _encode_recent

    mode, slots, near_bits, stream_hex = case
    ids = np.array(INTERLEAVED, np.int64)
    data = _encode_recent(ids, slots, near_bits) if slots else _encode_mode(ids, mode)
    assert data.hex() == stream_hex
    decoded = SimpleNamespace(is_dummy=np.zeros(ids.size, bool))
    np.testing.assert_array_equal(decode_vertex_order(bytes.fromhex(stream_hex), decoded, 46, complete=False), ids)
