"""Hypothesis strategies shared by the entropy tests."""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st

MAX_ABS = 2**62 - 1

# Mostly small magnitudes (the common case), with heavy tails and the extremes mixed in.
int_values = st.one_of(
    st.integers(-3, 3),
    st.integers(-40, 40),
    st.integers(-(2**20), 2**20),
    st.integers(-MAX_ABS, MAX_ABS),
    st.sampled_from(
        [MAX_ABS, -MAX_ABS, MAX_ABS - 1, -MAX_ABS + 1, 2**62 - 16, -(2**61), 15, -8, 8, -9]
    ),
)


@st.composite
def ints_with_contexts(draw, max_size=60):
    n_contexts = draw(st.integers(1, 6))
    values = draw(st.lists(int_values, min_size=0, max_size=max_size))
    n = len(values)
    contexts = draw(st.lists(st.integers(0, n_contexts - 1), min_size=n, max_size=n))
    return (
        np.array(values, dtype=np.int64),
        np.array(contexts, dtype=np.int32),
        n_contexts,
    )


@st.composite
def residual_matrices(draw, max_rows=8, max_cols=24):
    m = draw(st.integers(0, max_rows))
    n = draw(st.integers(0, max_cols))
    flat = draw(st.lists(int_values, min_size=m * n, max_size=m * n))
    return np.array(flat, dtype=np.int64).reshape(m, n)


@st.composite
def symbol_strings(draw, max_size=80):
    alphabet = draw(st.one_of(st.integers(1, 6), st.integers(1, 256)))
    # Small alphabets take orders up to 6 (as EdgeBreaker ops do); 256 symbols at order 2 would
    # allocate 64 MiB of models per call: slow, not more interesting.
    order = draw(st.integers(0, 6 if alphabet <= 6 else 1 if alphabet == 256 else 2))
    symbols = draw(st.lists(st.integers(0, alphabet - 1), min_size=0, max_size=max_size))
    return np.array(symbols, dtype=np.uint8), alphabet, order
