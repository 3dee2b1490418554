from hypothesis import given
from hypothesis import strategies as st

from coddyac_batch.codec.encoder import GRAM_MIN_TASKS, GRAM_RUN, _gram_runs


@given(st.integers(0, 200))
def test_gram_runs_are_even_consecutive_and_bounded(n_chunks):
    spans = [(a, a + 10) for a in range(0, n_chunks * 10, 10)]
    runs = _gram_runs(spans)
    assert [s for r in runs for s in r] == spans
    sizes = [len(r) for r in runs]
    assert all(0 < k <= GRAM_RUN for k in sizes)
    assert max(sizes, default=0) - min(sizes, default=0) <= 1
    assert len(runs) >= min(n_chunks, GRAM_MIN_TASKS)
