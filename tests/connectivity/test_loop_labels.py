"""The boundary-loop labels of the manifold preparation against scipy's connected components
(what they replaced: the same labels, in the order of each loop's lowest edge)."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from coddyac_batch.connectivity._manifold_kernels import _loop_labels


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 60), st.integers(0, 2 ** 32 - 1))
def test_loop_labels_match_connected_components(n, seed):
    succ = np.random.default_rng(seed).permutation(n).astype(np.int64)
    labels = np.empty(n, dtype=np.int64)
    count = _loop_labels(succ, labels)
    graph = coo_matrix((np.ones(n, dtype=np.int8), (np.arange(n), succ)), shape=(n, n))
    want_count, want = connected_components(graph, directed=False) if n else (0, np.zeros(0))
    assert count == want_count
    assert np.array_equal(labels, want)
