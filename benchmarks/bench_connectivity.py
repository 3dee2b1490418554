"""Connectivity coder benchmark: throughput (triangles/s) and rate (bits per triangle).

Plain script: ``python benchmarks/bench_connectivity.py [repeats]`` prints a JSON dict;
``run(repeats=5)`` returns it (one row per mesh, keyed by its name, and ``"machine"``).
Times are medians over ``repeats`` runs after one warm-up call (numba compilation excluded),
single thread, on whatever machine runs it (recorded).

Meshes: a 1M-triangle grid torus and a 1.3M-triangle icosphere (synthetic, perfectly regular:
their rate is the stream's lower bound, padding included), a 1.35M-triangle twice-subdivided
elephant (real irregular vertices at its base), and every real data set found in
``../shared/data``.  For each: the whole public encoder and decoder
(``encode_connectivity`` / ``decode_connectivity``), the EdgeBreaker kernels alone
(``_eb_encode`` on a prepared corner table, ``_eb_decode`` on decoded symbols), stream bits per
triangle, and vertex-order bits per vertex (coherent, and under a random relabelling).
"""

from __future__ import annotations

import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from coddyac_batch.connectivity import (  # noqa: E402
    decode_connectivity,
    encode_connectivity,
    encode_vertex_order,
)
from coddyac_batch.connectivity._constants import N_INT_CTX  # noqa: E402
from coddyac_batch.connectivity._edgebreaker_decode_kernels import _eb_decode  # noqa: E402
from coddyac_batch.connectivity._edgebreaker_encode_kernels import _eb_encode  # noqa: E402
from coddyac_batch.connectivity._edgebreaker_offset_kernels import _derive_offsets  # noqa: E402
from coddyac_batch.connectivity._manifold import build_closed_manifold  # noqa: E402
from coddyac_batch.connectivity.codec import _parse_header  # noqa: E402
from coddyac_batch.connectivity.traversal import _side_int_layout  # noqa: E402
from coddyac_batch.entropy import decode_ints  # noqa: E402
from coddyac_batch.testing import strategies as ms  # noqa: E402

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


def _median_time(fn, repeats):
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return float(np.median(times)), out


def _kernel_times(faces, enc, repeats):
    mf = build_closed_manifold(np.ascontiguousarray(faces, dtype=np.int64))
    nf = mf.cv.size // 3
    nv = mf.vdummy.size
    bufs = (np.empty(nf, np.uint8), np.empty(nf, np.int64), np.empty(nf, np.int64),
            np.empty(nf, np.int64), np.empty((nf, 3), np.int64), np.empty(nv, np.int64),
            np.empty((nv, 3), np.int64))
    t_enc, _ = _median_time(lambda: _eb_encode(mf.cv, mf.co, mf.n_real, mf.vdummy, *bufs),
                            repeats)
    ops = enc.symbols
    v, pos = _parse_header(enc.stream)
    _, _, _, ctx = _side_int_layout(ops)
    at = pos + v["clers_bytes"]
    side = decode_ints(enc.stream[at : at + v["ints_bytes"]], ctx, N_INT_CTX)
    derived = np.empty(ops.size, np.int64)
    _derive_offsets(ops, side, derived)
    n_comp = enc.decoded.n_components
    faces_out = np.empty((ops.size + n_comp, 3), np.int64)
    tri = np.empty((nv, 3), np.int64)
    dd = np.empty(nv, np.uint8)

    def dec():
        _derive_offsets(ops, side, derived)
        return _eb_decode(ops, derived, side, n_comp, faces_out, tri, dd)

    t_dec, _ = _median_time(dec, repeats)
    return t_enc, t_dec, nf


def bench_mesh(name, faces, n_vertices, repeats=5):
    """Timings and rates of one mesh (dict)."""
    faces = np.ascontiguousarray(faces, dtype=np.int64)
    t = faces.shape[0]
    t_enc, enc = _median_time(lambda: encode_connectivity(faces, n_vertices), repeats)
    t_dec, _ = _median_time(lambda: decode_connectivity(enc.stream), repeats)
    k_enc, k_dec, n_closed = _kernel_times(faces, enc, repeats)
    order = encode_vertex_order(enc.decoded_to_original, n_vertices)
    perm = np.random.default_rng(0).permutation(n_vertices)
    d2o = enc.decoded_to_original
    shuffled = encode_vertex_order(np.where(d2o >= 0, perm[np.maximum(d2o, 0)], -1), n_vertices)
    s = enc.stats
    return {
        "mesh": name,
        "triangles": t,
        "vertices": int(n_vertices),
        "encode_mtri_s": t / t_enc / 1e6,
        "decode_mtri_s": t / t_dec / 1e6,
        "kernel_encode_mtri_s": n_closed / k_enc / 1e6,
        "kernel_decode_mtri_s": n_closed / k_dec / 1e6,
        "bits_per_triangle": 8 * len(enc.stream) / t,
        "bits_per_triangle_unpadded": 8 * (len(enc.stream) - s["pad_bytes"]) / t,
        "clers_bits_per_triangle": 8 * s["clers_bytes"] / t,
        "order_bits_per_vertex": 8 * len(order) / n_vertices,
        "order_bits_per_vertex_shuffled": 8 * len(shuffled) / n_vertices,
        "log2_V": float(np.log2(n_vertices)),
        "symbols": {k: s[f"n_{k}"] for k in "CLERSDXM"},
        "components": enc.decoded.n_components,
        "stream_bytes": len(enc.stream),
    }


def run(repeats=5) -> dict:
    """Benchmark every mesh; returns ``{mesh name: row dict, ..., "machine": {...}}``."""
    encode_connectivity(ms.octahedron()[0], 6)  # compile (or load the numba cache)
    meshes = [
        ("grid_torus_500x1000", *ms.grid_torus(500, 1000)),
        ("icosphere_8", *ms.subdivide(*ms.icosahedron(), times=8)),
    ]
    if (DATA / "elephant_gallop" / "elephant_gallop.npz").is_file():
        with np.load(DATA / "elephant_gallop" / "elephant_gallop.npz") as d:
            f, n = d["faces"].astype(np.int64), d["vertices"].shape[1]
        meshes.append(("elephant_subdivided_2", *ms.subdivide(f, n, times=2)))
    if DATA.is_dir():
        for p in sorted(DATA.iterdir()):
            path = p / f"{p.name}.npz"
            if path.is_file():
                with np.load(path) as d:
                    meshes.append((p.name, d["faces"], d["vertices"].shape[1]))
    out = {name: bench_mesh(name, f, n, repeats) for name, f, n in meshes}
    out["machine"] = {
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpus": os.cpu_count(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "repeats": repeats,
    }
    return out


if __name__ == "__main__":
    reps = int(sys.argv[1]) if len(sys.argv) > 1 else 5
    print(json.dumps(run(reps), indent=1))
