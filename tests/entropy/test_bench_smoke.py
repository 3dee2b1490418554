"""The benchmark script stays importable and runnable (figures are not checked: no timing tests)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

BENCH = Path(__file__).resolve().parents[2] / "benchmarks" / "bench_entropy.py"


def test_bench_entropy_runs_small():
    spec = importlib.util.spec_from_file_location("bench_entropy", BENCH)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    result = mod.run(repeats=1, n_values=30_000)
    assert set(result["cases"]) == {"residual_matrix", "ints_30_contexts", "symbols_order2"}
    for case in result["cases"].values():
        assert case["encode_msym_s"] > 0 and case["decode_msym_s"] > 0
        # Compression is deterministic: within a few % of the empirical entropy.
        assert case["bits_per_value"] < 1.06 * case["entropy_bits_per_value"] + 0.05
