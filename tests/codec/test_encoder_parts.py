import numpy as np
from hypothesis import given, strategies as st

from coddyac_batch.encoder import ChunkedRows, _chunks, _groups


@given(st.integers(1, 60), st.integers(1, 9), st.data())
def test_chunked_rows_gather_like_indexing(n, chunk, data):
    whole = np.arange(n * 2, dtype=np.int64).reshape(n, 2) * 3 - 7
    spans = _chunks(n, chunk)
    pieces = [whole[a:b].astype(np.int32 if i % 2 else np.int64) for i, (a, b) in enumerate(spans)]
    rows = np.array(sorted(data.draw(st.sets(st.integers(0, n - 1)))), dtype=np.int64)
    got = ChunkedRows(spans, pieces).take(rows)
    assert got.dtype == np.int64
    assert np.array_equal(got, whole[rows])


def test_groups_keep_order_and_cover_everything():
    items = [(None, np.arange(k), None) for k in (5, 1, 7, 2, 2, 9)]
    groups = list(_groups(items, 8))
    assert [x for g in groups for x in g] == items
    assert all(sum(len(i[1]) for i in g[:-1]) < 8 for g in groups)
