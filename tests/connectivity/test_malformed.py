"""Malformed streams: a clean CorruptArchiveError (or a wrong result), never a crash or a hang."""

from __future__ import annotations

import contextlib

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from coddyac_batch.connectivity import (
    decode_connectivity,
    decode_vertex_order,
    encode_connectivity,
    encode_vertex_order,
)
from coddyac_batch.connectivity._constants import CONN_MAGIC, MAX_ITEMS_PER_BYTE
from coddyac_batch.connectivity.vertex_order import _encode_recent
from coddyac_batch.errors import CorruptArchiveError
from coddyac_batch.testing import strategies as ms
from tests.connectivity._conn_helpers import assert_same_decoded


def _messy_mesh():
    """Every feature at once: handles, boundaries, fins, flips, extras, isolated, shuffled."""
    rng = np.random.default_rng(7)
    f, n = ms.concat(
        ms.multi_torus(2),
        ms.grid(4, 3),
        ms.touching_at_vertex(ms.octahedron(), ms.icosahedron()),
        ms.moebius_strip(5),
    )
    f, n = ms.add_fins(f, n, rng, 2)
    f = ms.flip_faces(f, rng, 0.1)
    f = ms.add_degenerate(f, n, rng, 2)
    f = ms.add_duplicates(f, rng, 2)
    f, n = ms.add_isolated(f, n, rng, 3)
    f, n = ms.shuffle_vertices(f, n, rng)
    return f, n


@pytest.fixture(scope="module")
def messy():
    f, n = _messy_mesh()
    enc = encode_connectivity(f, n)
    s = enc.stats
    assert s["n_M"] >= 2 and s["n_D"] >= 1 and s["n_flipped"] and enc.decoded.n_isolated == 3
    return f, n, enc


def _decode_or_corrupt(data):
    try:
        return decode_connectivity(data)
    except CorruptArchiveError:
        return None


def test_every_truncated_prefix(messy):
    _, _, enc = messy
    for k in range(len(enc.stream)):
        with pytest.raises(CorruptArchiveError):
            decode_connectivity(enc.stream[:k])


def test_trailing_bytes_bad_magic_bad_version(messy):
    _, _, enc = messy
    for bad in (
        enc.stream + b"\x00",
        enc.stream + b"\x01\x02",
        b"XXXX" + enc.stream[len(CONN_MAGIC) :],
        enc.stream[:4] + b"\x02" + enc.stream[5:],
        enc.stream[:5] + b"\x0c" + enc.stream[6:],
        b"",
    ):
        with pytest.raises(CorruptArchiveError):
            decode_connectivity(bad)


def test_random_bit_flips(messy):
    _, _, enc = messy
    rng = np.random.default_rng(0)
    data = np.frombuffer(enc.stream, np.uint8)
    n_ok = 0
    for _ in range(600):
        d = data.copy()
        for pos in rng.integers(0, d.size * 8, rng.integers(1, 4)):
            d[pos // 8] ^= np.uint8(1 << (pos % 8))
        n_ok += _decode_or_corrupt(d.tobytes()) is not None
    assert n_ok < 600


@given(st.binary(max_size=200))
def test_random_garbage(data):
    _decode_or_corrupt(data)
    _decode_or_corrupt(CONN_MAGIC + b"\x01\x0b" + data)


def test_counts_beyond_stream_length_are_refused():
    # A header that claims a billion symbols in a 30-byte stream is refused before allocating.
    head = bytearray(CONN_MAGIC + b"\x01\x0b")
    for v in (5, 0, 1, 10**9, 0, 2, 0, 0, 0, 0, 0):
        while True:
            b = v & 0x7F
            v >>= 7
            head.append(b | (0x80 if v else 0))
            if not v:
                break
    assert MAX_ITEMS_PER_BYTE * len(head) < 10**9
    with pytest.raises(CorruptArchiveError, match="too large"):
        decode_connectivity(bytes(head))


def test_padding_keeps_regular_meshes_decodable():
    # A perfectly regular torus compresses below 1/64 byte per symbol: the encoder pads.
    f, n = ms.grid_torus(100, 300)
    enc = encode_connectivity(f, n)
    assert enc.stats["pad_bytes"] > 0
    dec = decode_connectivity(enc.stream)
    np.testing.assert_array_equal(dec.traversal_faces, enc.decoded.traversal_faces)
    with pytest.raises(CorruptArchiveError, match="padding"):
        decode_connectivity(enc.stream[:-1] + b"\x01")


def _recent_stream(d2o, n):
    ids = np.asarray(d2o)
    return _encode_recent(ids[ids >= 0], 3, 10)


@pytest.mark.parametrize("encode", [encode_vertex_order, _recent_stream], ids=["shortest", "recent"])
def test_vertex_order_malformed(messy, encode):
    _, n, enc = messy
    dec = enc.decoded
    data = encode(enc.decoded_to_original, n)
    for k in range(len(data)):
        with pytest.raises(CorruptArchiveError):
            decode_vertex_order(data[:k], dec, n)
    for bad in (data + b"\x00", b"\x02" + data[1:], data[:1] + b"\x07" + data[2:]):
        with pytest.raises(CorruptArchiveError):
            decode_vertex_order(bad, dec, n)
    with pytest.raises(CorruptArchiveError):
        decode_vertex_order(data, dec, n + 1)  # an original id would be missing
    with pytest.raises(CorruptArchiveError):
        decode_vertex_order(data, dec, dec.n_decoded + 5)  # more ids than vertices
    rng = np.random.default_rng(1)
    arr = np.frombuffer(data, np.uint8)
    for _ in range(400):
        d = arr.copy()
        pos = rng.integers(0, d.size * 8)
        d[pos // 8] ^= np.uint8(1 << (pos % 8))
        try:
            out = decode_vertex_order(d.tobytes(), dec, n)
        except CorruptArchiveError:
            continue
        # whatever decodes still satisfies the validated invariants
        assert np.array_equal(out < 0, dec.is_dummy)
        assert set(out[out >= 0].tolist()) == set(range(n))


@given(st.binary(max_size=120), st.sampled_from([b"", b"\x01\x03", b"\x01\x03\x03\x0a"]))
def test_vertex_order_garbage(data, prefix):
    # The prefixes reach mode RECENT's header and sub-streams.
    f, n = ms.octahedron()
    enc = encode_connectivity(f, n)
    with contextlib.suppress(CorruptArchiveError):
        decode_vertex_order(prefix + data, enc.decoded, n)


@given(st.data())
def test_well_coded_but_inconsistent_symbols(data):
    """Entropy-valid sub-streams carrying random CLERS strings and ints reach the kernels."""
    from coddyac_batch.connectivity._constants import N_INT_CTX, N_OPS
    from coddyac_batch.connectivity.codec import _header
    from coddyac_batch.connectivity.traversal import _side_int_layout
    from coddyac_batch.entropy import encode_ints, encode_symbols

    ops = np.array(data.draw(st.lists(st.integers(0, N_OPS - 1), min_size=1, max_size=80)),
                   np.uint8)
    _, _, _, ctx = _side_int_layout(ops)
    ints = np.array(data.draw(st.lists(st.integers(-2, 9), min_size=ctx.size,
                                       max_size=ctx.size)), np.int64)
    n_comp = data.draw(st.integers(1, 3))
    clers = encode_symbols(ops, N_OPS, 2)
    side = encode_ints(ints, ctx, N_INT_CTX)
    values = dict(n_faces=data.draw(st.integers(0, 100)), n_extra=0, n_components=n_comp,
                  n_symbols=ops.size, n_isolated=data.draw(st.integers(0, 3)), clers_order=2,
                  clers_bytes=len(clers), ints_bytes=len(side), flips_bytes=0, extra_bytes=0,
                  pad_bytes=0)
    stream = _header(values) + clers + side
    _decode_or_corrupt(stream)


@pytest.mark.parametrize("order", [3, 6, 7])
def test_clers_context_orders(order):
    """Orders up to CLERS_MAX_ORDER (version 4) decode; a higher one is rejected before decoding."""
    from coddyac_batch.connectivity._constants import CLERS_MAX_ORDER, N_OPS
    from coddyac_batch.connectivity.codec import _header, _parse_header
    from coddyac_batch.entropy import encode_symbols

    f, n = ms.grid_torus(12, 9)
    enc = encode_connectivity(f, n)
    values, pos = _parse_header(enc.stream)
    body = enc.stream[pos:]
    clers = encode_symbols(enc.symbols, N_OPS, min(order, CLERS_MAX_ORDER))
    rest = body[values["clers_bytes"]:]
    stream = _header(dict(values, clers_order=order, clers_bytes=len(clers),
                          pad_bytes=0)) + clers + rest[:len(rest) - values["pad_bytes"]]
    if order > CLERS_MAX_ORDER:
        with pytest.raises(CorruptArchiveError, match="inconsistent header"):
            decode_connectivity(stream)
    else:
        assert_same_decoded(enc.decoded, decode_connectivity(stream))
