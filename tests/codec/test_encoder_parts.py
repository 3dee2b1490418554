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
    sizes = [5, 1, 7, 2, 2, 9]
    groups = list(_groups(sizes, 8))
    assert [p for g in groups for p in g] == list(range(len(sizes)))
    assert all(sum(sizes[p] for p in g[:-1]) < 8 for g in groups)


@given(st.integers(0, 200))
def test_gram_runs_are_even_consecutive_and_bounded(n_chunks):
    from coddyac_batch.encoder import GRAM_MIN_TASKS, GRAM_RUN, _gram_runs
    spans = _chunks(n_chunks * 10, 10)
    runs = _gram_runs(spans)
    assert [s for r in runs for s in r] == spans
    sizes = [len(r) for r in runs]
    assert all(0 < k <= GRAM_RUN for k in sizes)
    assert max(sizes, default=0) - min(sizes, default=0) <= 1
    assert len(runs) >= min(n_chunks, GRAM_MIN_TASKS)
