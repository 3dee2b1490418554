"""Throughput and compression of the entropy coder (plain script, no pytest).

Run ``.venv/bin/python benchmarks/bench_entropy.py`` (or ``run()`` from Python).  Prints, for
residual-like data and CLERS-like symbol strings, the median of ``repeats`` timings of one-thread
encode and decode in million values (symbols) per second, and the coded bits per value against the
zero-order empirical entropy of the same data under the same contexts.
"""

from __future__ import annotations

import os
import platform
import sys
import time

import numpy as np

if __package__ in (None, ""):  # run as a script from anywhere
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from coddyac_batch.entropy import (  # noqa: E402
    decode_ints,
    decode_residual_matrix,
    decode_symbols,
    encode_ints,
    encode_residual_matrix,
    encode_symbols,
)
from coddyac_batch.entropy._constants import RES_BUCKETS, RES_K_CLASSES  # noqa: E402

N_VALUES = 5_000_000
N_COEFFS = 30
SCALE = 1.5
CLERS_P = {"C": 0.50, "R": 0.38, "E": 0.05, "S": 0.05, "L": 0.02}


def _entropy_bits_per_value(values, contexts) -> float:
    """Zero-order empirical entropy per context, averaged over all values (bits/value)."""
    values = np.asarray(values, dtype=np.int64).ravel()
    contexts = np.asarray(contexts, dtype=np.int64).ravel()
    # One pass of np.unique over (context, value) pairs.
    _, inv = np.unique(values, return_inverse=True)
    key = contexts * (int(inv.max()) + 1) + inv
    _, pair_counts = np.unique(key, return_counts=True)
    _, ctx_counts = np.unique(contexts, return_counts=True)
    bits = -(pair_counts * np.log2(pair_counts)).sum() + (ctx_counts * np.log2(ctx_counts)).sum()
    return float(bits / values.size)


def _residual_contexts(res: np.ndarray) -> np.ndarray:
    m, n = res.shape
    a = np.zeros_like(res)
    a[:, 1:] = np.abs(res[:, :-1])
    bucket = np.array([0, 1, 2, 2, 3])[np.minimum(a, 4)]  # min(bit_length(a), 3)
    assert RES_BUCKETS == 4
    k = np.minimum(np.arange(n), RES_K_CLASSES - 1)[None, :]
    return k * RES_BUCKETS + bucket


def _median_time(fn, repeats: int):
    times = []
    result = None
    for _ in range(repeats):
        t0 = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times)), result


def _case(name, n, encode, decode, warmup, check, entropy, repeats):
    warmup()  # compile / load the numba cache outside the timing
    t_enc, data = _median_time(encode, repeats)
    t_dec, out = _median_time(lambda: decode(data), repeats)
    check(out)
    bpv = 8 * len(data) / n
    return {
        "name": name,
        "n": n,
        "encode_msym_s": n / t_enc / 1e6,
        "decode_msym_s": n / t_dec / 1e6,
        "bytes": len(data),
        "bits_per_value": bpv,
        "entropy_bits_per_value": entropy,
        "overhead_pct": 100 * (bpv / entropy - 1) if entropy > 0 else float("nan"),
    }


def run(repeats: int = 5, n_values: int = N_VALUES, seed: int = 0) -> dict:
    """Run the benchmark.

    Returns
    -------
    dict
        ``{"machine": {...}, "cases": {name: {"encode_msym_s", "decode_msym_s", "bytes",
        "bits_per_value", "entropy_bits_per_value", "overhead_pct", ...}}}``.
    """
    rng = np.random.default_rng(seed)
    cases = {}

    # Residual matrix: M vertices x 30 coefficients, i.i.d. Laplacian(1.5) rounded.
    m = n_values // N_COEFFS
    res = np.round(rng.laplace(0, SCALE, (m, N_COEFFS))).astype(np.int64)
    cases["residual_matrix"] = _case(
        f"encode/decode_residual_matrix ({m} x {N_COEFFS}, Laplacian {SCALE})",
        res.size,
        lambda: encode_residual_matrix(res),
        lambda d: decode_residual_matrix(d, *res.shape),
        lambda: decode_residual_matrix(encode_residual_matrix(res[:10]), *res[:10].shape),
        lambda out: np.testing.assert_array_equal(out, res),
        _entropy_bits_per_value(res, _residual_contexts(res)),
        repeats,
    )

    # encode_ints with 30 contexts (value i in context i % 30), same distribution.
    v = res.ravel()
    ctx = (np.arange(v.size) % N_COEFFS).astype(np.int32)
    cases["ints_30_contexts"] = _case(
        f"encode/decode_ints ({v.size} values, {N_COEFFS} contexts, Laplacian {SCALE})",
        v.size,
        lambda: encode_ints(v, ctx, N_COEFFS),
        lambda d: decode_ints(d, ctx, N_COEFFS),
        lambda: decode_ints(encode_ints(v[:10], ctx[:10], N_COEFFS), ctx[:10], N_COEFFS),
        lambda out: np.testing.assert_array_equal(out, v),
        _entropy_bits_per_value(v, ctx),
        repeats,
    )

    # CLERS-like symbols, order-2 model (i.i.d., so the order-0 entropy is the bound).
    s = rng.choice(5, n_values, p=list(CLERS_P.values())).astype(np.uint8)
    cases["symbols_order2"] = _case(
        f"encode/decode_symbols ({s.size} CLERS-like C/R/E/S/L, order 2)",
        s.size,
        lambda: encode_symbols(s, 5, 2),
        lambda d: decode_symbols(d, s.size, 5, 2),
        lambda: decode_symbols(encode_symbols(s[:10], 5, 2), 10, 5, 2),
        lambda out: np.testing.assert_array_equal(out, s),
        _entropy_bits_per_value(s, np.zeros(s.size, np.int64)),
        repeats,
    )

    import numba

    machine = {
        "processor": _cpu_name(),
        "cpus": os.cpu_count(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "numba": numba.__version__,
        "threads": 1,
        "repeats": repeats,
    }
    return {"machine": machine, "cases": cases}


def _cpu_name() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def main() -> None:
    result = run()
    mach = result["machine"]
    print(f"machine: {mach['processor']} ({mach['cpus']} CPUs), Python {mach['python']}, "
          f"numpy {mach['numpy']}, numba {mach['numba']}; single thread, median of "
          f"{mach['repeats']}")
    for c in result["cases"].values():
        print(f"\n{c['name']}")
        print(f"  encode {c['encode_msym_s']:7.1f} M/s    decode {c['decode_msym_s']:7.1f} M/s")
        print(f"  {c['bits_per_value']:.4f} bits/value vs empirical entropy "
              f"{c['entropy_bits_per_value']:.4f} ({c['overhead_pct']:+.2f} %), {c['bytes']} bytes")


if __name__ == "__main__":
    main()
