"""Vertex-order stream: exact round trips, every mode, costs on coherent and shuffled orders."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from coddyac_batch.connectivity import decode_vertex_order, encode_vertex_order
from coddyac_batch.connectivity._constants import (
    ORDER_MODE_ABS,
    ORDER_MODE_PREV,
    ORDER_MODE_PREV2,
    ORDER_MODE_RECENT,
    ORDER_RECENT_NEAR_BITS,
    ORDER_RECENT_SLOTS,
)
from coddyac_batch.connectivity.vertex_order import (
    _classify,
    _differences,
    _encode_mode,
    _encode_recent,
)


def _d2o(ids, dummy_at):
    out = list(ids)
    for p in sorted(dummy_at):
        out.insert(min(p, len(out)), -1)
    return np.array(out, np.int64)


@st.composite
def orders(draw):
    n = draw(st.integers(0, 300))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    kind = draw(st.sampled_from(["identity", "reversed", "rows", "shuffled", "blocks"]))
    ids = np.arange(n)
    if kind == "reversed":
        ids = ids[::-1]
    elif kind == "rows" and n >= 2:
        h = n // 2
        ids = np.stack([np.arange(h), h + np.arange(h)], 1).ravel()
        ids = np.concatenate([ids, np.arange(2 * h, n)])
    elif kind == "shuffled":
        ids = rng.permutation(n)
    elif kind == "blocks":
        ids = np.concatenate([b[::-1] if rng.random() < 0.5 else b
                              for b in np.array_split(ids, max(1, n // 7))]) if n else ids
    if n and draw(st.booleans()):  # split copies repeat some ids
        ids = np.concatenate([ids, rng.choice(n, draw(st.integers(1, 5)))])
    dummies = draw(st.lists(st.integers(0, len(ids)), max_size=5))
    return _d2o(ids, dummies), n


@given(orders())
def test_round_trip(case):
    d2o, n = case
    decoded = SimpleNamespace(is_dummy=d2o < 0)
    data = encode_vertex_order(d2o, n)
    np.testing.assert_array_equal(decode_vertex_order(data, decoded, n), d2o)


def _interleaved_ranges(n, n_ranges, seed):
    """Ids of ``n_ranges`` ranges visited in turn at random, each in increasing order with small
    gaps: how a traversal meets the vertices of a subdivided mesh (old vertices, then each
    level's edge points)."""
    rng = np.random.default_rng(seed)
    which = rng.integers(0, n_ranges, n)
    ids = np.empty(n, np.int64)
    for r in range(n_ranges):
        at = which == r
        ids[at] = r * n + np.cumsum(rng.integers(1, 3, at.sum()))
    return ids, n_ranges * n + 2 * n


def _forced_streams(ids):
    """Every stream the encoder considers, by (mode, slots, threshold)."""
    out = {(m, 0, 0): _encode_mode(ids, m) for m in (ORDER_MODE_PREV, ORDER_MODE_PREV2, ORDER_MODE_ABS)}
    out.update({(ORDER_MODE_RECENT, m, t): _encode_recent(ids, m, t)
                for m in ORDER_RECENT_SLOTS for t in ORDER_RECENT_NEAR_BITS})
    return out


@pytest.mark.parametrize("kind", ["identity", "rows", "shuffled", "ranges"])
def test_every_stream_decodes_and_the_shortest_is_kept(kind):
    rng = np.random.default_rng(3)
    n = 4000
    if kind == "identity":
        ids, n_original = np.arange(n), n
    elif kind == "rows":
        ids, n_original = np.stack([np.arange(n // 2), n // 2 + np.arange(n // 2)], 1).ravel(), n
    elif kind == "shuffled":
        ids, n_original = rng.permutation(n), n
    else:
        ids, n_original = _interleaved_ranges(n, 3, 5)
    decoded = SimpleNamespace(is_dummy=np.zeros(n, bool))
    streams = _forced_streams(ids)
    for data in streams.values():
        np.testing.assert_array_equal(decode_vertex_order(data, decoded, n_original, complete=False), ids)
    kept = encode_vertex_order(ids, n_original)
    assert kept in streams.values()
    # The shortest of modes 0-2, or mode RECENT with the settings the entropy estimate prefers
    # (within 1% of the best settings).
    assert len(kept) <= min(len(d) for k, d in streams.items() if k[0] != ORDER_MODE_RECENT)
    assert len(kept) <= 1.01 * min(len(d) for d in streams.values())


@pytest.mark.parametrize("mode, ids", [
    (ORDER_MODE_PREV, np.arange(4000)),
    (ORDER_MODE_PREV2, np.stack([np.arange(50), 50 + np.arange(50)], 1).ravel()),
    (ORDER_MODE_ABS, np.random.default_rng(3).permutation(4000)),
    (ORDER_MODE_RECENT, _interleaved_ranges(4000, 3, 5)[0]),
])
def test_each_mode_is_chosen_where_it_is_best(mode, ids):
    data = encode_vertex_order(ids, int(ids.max()) + 1)
    assert data[1] == mode


def test_recent_mode_codes_interleaved_ranges_far_below_prev2():
    ids, n_original = _interleaved_ranges(20000, 4, 7)
    recent = min(len(_encode_recent(ids, m, t)) for m in ORDER_RECENT_SLOTS for t in ORDER_RECENT_NEAR_BITS)
    prev2 = len(_encode_mode(ids, ORDER_MODE_PREV2))
    # Entropy of this source: 2 bits for the range (uniform of 4), 1 bit for the step (1 or 2);
    # PREV2 pays for a jump across ranges at most steps (measured: 3.05 against 10.5 bits).
    assert 8 * recent / ids.size < 3.3
    assert recent < 0.5 * prev2


def test_costs():
    n = 50000
    coherent = 8 * len(encode_vertex_order(np.arange(n), n)) / n
    shuffled = 8 * len(encode_vertex_order(np.random.default_rng(0).permutation(n), n)) / n
    assert coherent < 0.1
    assert shuffled < np.log2(n) + 0.5


@given(st.lists(st.integers(-(2**33), 2**33), max_size=50), st.integers(0, 2))
def test_classify_inverts(values, mode):
    from coddyac_batch.connectivity import _order_kernels as K

    ids = np.array(values, np.int64)
    delta, choice = _differences(ids, mode)
    cls, e, mant = _classify(delta)
    half = np.where(e >= 1, np.int64(1) << np.maximum(e - 1, 0), 0)
    m = (np.int64(1) << e) - 1 + mant + half
    back = np.where(cls == 0, 1, np.where(cls == 1, 0, np.where(cls % 2 == 0, m + 2, -m - 1)))
    np.testing.assert_array_equal(back, delta)
    assert np.all(np.abs(mant) <= np.maximum(half, 0))
    out = np.empty(ids.size, np.int64)
    K._order_undelta(mode, delta, choice, out)
    np.testing.assert_array_equal(out, ids)


def test_bad_arguments():
    with pytest.raises(ValueError):
        encode_vertex_order(np.zeros((2, 2), np.int64), 2)
    with pytest.raises(ValueError):
        encode_vertex_order(np.array([0, 5]), 3)
    with pytest.raises(ValueError):
        encode_vertex_order(np.array([0, -2]), 3)
    with pytest.raises(ValueError):
        decode_vertex_order("x", SimpleNamespace(is_dummy=np.zeros(1, bool)), 1)
