"""Archive bytes that cannot depend on BLAS thread counts, workers or the scheduler.

BLAS sums in an order that depends on its thread count (seen here: the Gram matrix of a 150 x 4096
chunk differs in its last digits with one thread or two), and dask workers run with one. Every
computation whose floats reach the archive runs with BLAS on one thread (coddyac_batch.common.determinism),
and the step comes from a fixed grid.
"""

import json
import os
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
from threadpoolctl import threadpool_info, threadpool_limits

from coddyac_batch.common.determinism import single_threaded_blas
from coddyac_batch.pca import Projection, eigenbasis, gram_chunk, gram_finalize, reconstruct
from coddyac_batch.testing.strategies import grid


def _blas_threads() -> set:
    return {pool["num_threads"] for pool in threadpool_info() if pool["user_api"] == "blas"}


def _under(threads, function, *args):
    with threadpool_limits(threads, user_api="blas"):
        return function(*args)


def test_pca_steps_give_the_same_bits_with_one_or_two_blas_threads():
    rng = np.random.default_rng(0)
    chunk = rng.normal(size=(50, 4096, 3))  # 150 rows: where two threads sum differently
    gram = {t: _under(t, lambda: gram_chunk(chunk).gram) for t in (1, 2)}
    assert np.array_equal(gram[1], gram[2])
    g, mean = gram_finalize(gram_chunk(chunk), center=True)
    vectors = {t: _under(t, lambda: eigenbasis(g).vectors) for t in (1, 2)}
    assert np.array_equal(vectors[1], vectors[2])
    basis = vectors[1][:, :40]
    coefficients = {t: _under(t, lambda: Projection(basis, mean)(chunk)) for t in (1, 2)}
    assert np.array_equal(coefficients[1], coefficients[2])
    decoded = {t: _under(t, reconstruct, coefficients[1], basis, mean) for t in (1, 2)}
    assert np.array_equal(decoded[1], decoded[2])


def test_single_threaded_blas_holds_while_any_thread_is_inside_and_restores_after():
    before = _blas_threads()
    inside, release = threading.Event(), threading.Event()

    def worker():
        with single_threaded_blas():
            inside.set()
            release.wait(10)

    thread = threading.Thread(target=worker)
    thread.start()
    inside.wait(10)
    with single_threaded_blas():
        assert _blas_threads() == {1}
    assert _blas_threads() == {1}  # the other thread is still inside
    release.set()
    thread.join()
    assert _blas_threads() == before


def _wavy_grid(side: int, frames: int):
    """A side x side grid under a few travelling waves: many modes, every vertex moving."""
    faces, n = grid(side - 1, side - 1)
    u = np.linspace(0.0, 1.0, side)
    x, y = (a.ravel() for a in np.meshgrid(u, u, indexing="ij"))
    out = np.empty((frames, n, 3), np.float32)
    for f in range(frames):
        t = f / frames
        z = sum(np.sin(k * (x + 0.3 * y) * 6 + 7 * k * t) / k for k in range(1, 7))
        out[f] = np.c_[x + 0.01 * np.sin(9 * y + t), y, 0.1 * z]
    return out, faces


@pytest.fixture(scope="module")
def large_npz(tmp_path_factory):
    vertices, faces = _wavy_grid(side=320, frames=60)  # 102 400 vertices
    path = tmp_path_factory.mktemp("determinism") / "waves.npz"
    np.savez(path, vertices=vertices, faces=faces)
    return path


def _compress(source: Path, out: Path, blas_threads: int, *options) -> dict:
    env = {**os.environ, "OPENBLAS_NUM_THREADS": str(blas_threads), "OMP_NUM_THREADS": str(blas_threads),
           "MKL_NUM_THREADS": str(blas_threads)}
    command = [sys.executable, "-m", "pipelines.cli", "compress", str(source), str(out), "--quiet",
               "--patch-vertices", "32768", "--read-vertices", "8192", *options]
    done = subprocess.run(command, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    return {str(p.relative_to(out)): p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file()}


def test_a_100k_vertex_archive_is_the_same_whatever_blas_threads_workers_or_scheduler(large_npz, tmp_path):
    distributed = pytest.importorskip("distributed")
    reference = _compress(large_npz, tmp_path / "two-blas-threads.zarr", 2, "--workers", "1")
    assert json.loads(reference["zarr.json"])["attributes"]["coddyac"]["patches"] >= 3
    assert _compress(large_npz, tmp_path / "one-blas-thread.zarr", 1, "--workers", "2") == reference
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        got = _compress(large_npz, tmp_path / "cluster.zarr", 2, "--scheduler", cluster.scheduler_address)
    assert got == reference


def _two_halves(frames: int):
    """A 60 x 30 grid whose two bisection halves move in modes of their own: a basis each pays."""
    from coddyac_batch.patches import bisection_cells
    faces, n = grid(60, 30)
    u, v = np.meshgrid(np.linspace(0, 1, 61), np.linspace(0, 0.5, 31), indexing="ij")
    rest = np.c_[u.ravel(), v.ravel(), np.zeros(n)]
    halves = bisection_cells(n, faces, -(-n // 2))
    rng = np.random.default_rng(7)
    t = np.linspace(0, 1, frames)
    out = np.repeat(rest[None], frames, axis=0)
    for half in (0, 1):
        for mode in range(3):
            temporal = np.sin((mode + 1) * 2.3 * t + rng.uniform(0, 6))
            spatial = rng.normal(size=n) * (halves == half)
            out += 0.05 * temporal[:, None, None] * spatial[None, :, None] * rng.normal(size=3)
    return out.astype(np.float32), faces


def test_an_archive_of_cells_is_the_same_whatever_blas_threads_or_workers(tmp_path):
    vertices, faces = _two_halves(frames=60)  # 180 rows: where two BLAS threads sum differently
    source = tmp_path / "halves.npz"
    np.savez(source, vertices=vertices, faces=faces)
    reference = _compress(source, tmp_path / "two-blas-threads.zarr", 2, "--workers", "1", "--target-kg", "0.3")
    assert len(json.loads(reference["zarr.json"])["attributes"]["coddyac"]["cells"]) > 1
    assert _compress(source, tmp_path / "one-blas-thread.zarr", 1, "--workers", "2", "--target-kg", "0.3") == reference


def test_an_archive_of_segments_is_the_same_whatever_blas_threads_workers_or_scheduler(tmp_path):
    """Temporal segments (format version 8) with cells: the same bytes with 2 BLAS threads and
    1 worker, 1 BLAS thread and 2 workers, and a dask cluster; nothing but the archive is left."""
    distributed = pytest.importorskip("distributed")
    vertices, faces = _two_halves(frames=70)
    source = tmp_path / "long.npz"
    np.savez(source, vertices=vertices, faces=faces)
    options = ("--target-kg", "0.3", "--segment-frames", "40")
    reference = _compress(source, tmp_path / "two-blas-threads.zarr", 2, "--workers", "1", *options)
    header = json.loads(reference["zarr.json"])["attributes"]["coddyac"]
    assert header["format_version"] == 8 and len(header["segments"]) == 2
    assert not any(name.startswith("scratch") for name in reference), sorted(reference)
    assert _compress(source, tmp_path / "one-blas-thread.zarr", 1, "--workers", "2", *options) == reference
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        got = _compress(source, tmp_path / "cluster.zarr", 2, "--scheduler", cluster.scheduler_address, *options)
    assert got == reference
