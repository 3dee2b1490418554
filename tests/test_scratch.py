"""The coefficient scratch: each chunk's rows written once, each patch's rows read back in id order."""

import tempfile

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from coddyac_batch.storage.scratch import CoefficientScratch, ScratchRows, row_starts


@settings(max_examples=25, deadline=None)
@given(st.integers(1, 900), st.integers(1, 300), st.integers(1, 7), st.integers(0, 4), st.integers(0, 2 ** 16))
def test_every_patch_reads_back_its_rows_in_increasing_id(n, chunk, n_patches, n_cols, seed):
    rng = np.random.default_rng(seed)
    owner = rng.integers(0, n_patches, n)
    wide = seed % 2 == 1  # int64 values beyond int32, or int32 ones
    values = rng.integers(-2 ** 40, 2 ** 40, size=(n, n_cols)) if wide else \
        rng.integers(-99, 99, size=(n, n_cols)).astype(np.int32)
    with tempfile.TemporaryDirectory() as root:
        scratch = CoefficientScratch(root)
        written = [scratch.write(c, owner[a:a + chunk], values[a:a + chunk], n_patches)
                   for c, a in enumerate(range(0, n, chunk))]
        counts = np.stack([c for c, _ in written])
        itemsizes = np.array([size for _, size in written])
        assert counts.sum() == n and set(itemsizes) == {values.dtype.itemsize}
        starts = row_starts(counts)
        for p in range(n_patches):
            got = ScratchRows(scratch, p, counts, itemsizes, n_cols).load()
            assert got.shape == (np.count_nonzero(owner == p), n_cols)
            assert np.array_equal(got, values[owner == p])
            # Given the starts of every patch, the same rows; pickled, only its own chunks' runs.
            rows = ScratchRows(scratch, p, counts, itemsizes, n_cols, starts)
            assert np.array_equal(rows.load(), got)
            assert len(rows.chunks) == np.count_nonzero(counts[:, p])
            assert np.array_equal(scratch.read(p, counts, itemsizes, n_cols), got)
