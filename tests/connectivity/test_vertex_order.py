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
)
from coddyac_batch.connectivity.vertex_order import _classify, _differences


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


@pytest.mark.parametrize("mode", [ORDER_MODE_PREV, ORDER_MODE_PREV2, ORDER_MODE_ABS])
def test_each_mode_is_chosen_where_it_is_best(mode):
    rng = np.random.default_rng(3)
    n = 4000
    if mode == ORDER_MODE_PREV:
        ids = np.arange(n)
    elif mode == ORDER_MODE_PREV2:
        ids = np.stack([np.arange(n // 2), n // 2 + np.arange(n // 2)], 1).ravel()
    else:
        ids = rng.permutation(n)
    data = encode_vertex_order(ids, n)
    assert data[1] == mode
    np.testing.assert_array_equal(
        decode_vertex_order(data, SimpleNamespace(is_dummy=np.zeros(n, bool)), n), ids)


def test_costs():
    n = 50000
    coherent = 8 * len(encode_vertex_order(np.arange(n), n)) / n
    shuffled = 8 * len(encode_vertex_order(np.random.default_rng(0).permutation(n), n)) / n
    assert coherent < 0.1
    assert shuffled < np.log2(n) + 0.5


@given(st.lists(st.integers(-(2**33), 2**33), max_size=50), st.integers(0, 2))
def test_classify_inverts(values, mode):
    from coddyac_batch.connectivity import _kernels as K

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
