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
import textwrap
import types
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg
from threadpoolctl import threadpool_info, threadpool_limits

import coddyac_batch.pca.gram as gram_module
import coddyac_batch.pca.projection as projection_module
from coddyac_batch.common import determinism
from coddyac_batch.pca import Projection, eigenbasis, gram_chunk, gram_finalize, reconstruct
from coddyac_batch.testing.strategies import grid

ROOT = Path(__file__).resolve().parents[2]


def _blas_threads() -> set:
    return {pool["num_threads"] for pool in threadpool_info() if pool["user_api"] == "blas"}


def _threads_of(package: str) -> int:
    """The thread count BLAS has now in the library ``package`` (numpy, scipy) calls, read afresh;
    the largest of every BLAS's where no library is that package's own."""
    pools = [p for p in threadpool_info() if p["user_api"] == "blas"]
    own = [p["num_threads"] for p in pools if f"{os.sep}{package}" in p["filepath"]]
    return max(own or [p["num_threads"] for p in pools] or [1])


def _under(threads, function, *args):
    with threadpool_limits(threads, user_api="blas"):
        return function(*args)


_real_matmul = np.matmul


def _fake_matmul(a, b, out=None, **kwargs):
    """np.matmul as BLAS does it, with a summation order that follows numpy's BLAS thread
    count now: the inner dimension in one run with one thread, in two halves added after with two
    (the last bits differ)."""
    a, b = np.asarray(a), np.asarray(b)
    threads, k = _threads_of("numpy"), a.shape[-1]
    if threads == 1 or k < 2 or a.ndim != 2 or b.ndim != 2:
        result = _real_matmul(a, b, **kwargs)
    else:
        h = k // 2
        result = _real_matmul(a[:, :h], b[:h], **kwargs) + _real_matmul(a[:, h:], b[h:], **kwargs)
    if out is None:
        return result
    out[...] = result
    return out


class _Trajectories(np.ndarray):
    """A trajectory matrix whose ``@`` is :func:`_fake_matmul` (and every other operation numpy's)."""

    def __array_ufunc__(self, ufunc, method, *inputs, **kwargs):
        plain = [x.view(np.ndarray) if isinstance(x, _Trajectories) else x for x in inputs]
        if "out" in kwargs:
            kwargs["out"] = tuple(x.view(np.ndarray) if isinstance(x, _Trajectories) else x for x in kwargs["out"])
        if ufunc is _real_matmul and method == "__call__":
            out = kwargs.pop("out", (None,))[0]
            return _fake_matmul(*plain, out=out, **kwargs)
        return getattr(ufunc, method)(*plain, **kwargs)


_real_eigh = scipy.linalg.eigh
_real_trajectories = gram_module.trajectories


def _fake_eigh(a, *args, **kwargs):
    """scipy.linalg.eigh whose LAPACK path follows scipy's BLAS thread count now: the default
    driver with one thread, divide and conquer with two (the last bits differ)."""
    if _threads_of("scipy") == 1:
        return _real_eigh(a, *args, **kwargs)
    return _real_eigh(a, *args, **{**kwargs, "driver": "evd"})


def _steps_under_one_and_two_threads(products: list) -> dict:
    """Each PCA step of one chunk run under 1 and under 2 BLAS threads, from the same inputs;
    for the reconstruction, its float64 products (``products``, filled by a spy), which float32
    output would round alike."""
    rng = np.random.default_rng(0)
    chunk = rng.normal(size=(50, 4096, 3))
    g, mean = gram_finalize(gram_chunk(chunk), center=True)
    basis = eigenbasis(g).vectors[:, :40]
    coefficients = Projection(basis, mean)(chunk)
    steps = {"gram": lambda: gram_chunk(chunk).gram, "eigenvectors": lambda: eigenbasis(g).vectors,
             "coefficients": lambda: Projection(basis, mean)(chunk),
             "decoded": lambda: products.clear() or _products(reconstruct(coefficients, basis, mean), products)}
    return {name: (_under(1, step), _under(2, step)) for name, step in steps.items()}


def _products(decoded: np.ndarray, products: list) -> np.ndarray:
    assert products, "the reconstruction's products were not seen"
    return np.concatenate([decoded.ravel().astype(np.float64)] + [p.ravel() for p in products])


def pca_bits() -> dict:
    """Whether each PCA step gives the same bits under 1 and 2 BLAS threads, with the guard and
    with the guard made a no-op, BLAS's sums replaced by ones whose order follows the thread count
    BLAS has when they run (this machine's BLAS may sum the same way with one thread or two). Run
    in a fresh process (the test below): OpenBLAS's thread settings are process-wide, and after
    some other tests' threaded decodes this process's no longer follow threadpoolctl's limits."""
    if _under(2, _threads_of, "numpy") != 2 or _under(2, _threads_of, "scipy") != 2:
        return {"skip": f"BLAS does not run two threads here: {threadpool_info()}"}

    def trajectories(vertices):
        return _real_trajectories(vertices).view(_Trajectories)

    seen = {}
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(gram_module, "trajectories", trajectories)
        patch.setattr(projection_module, "trajectories", trajectories)
        patch.setattr(np, "matmul", _fake_matmul)
        patch.setattr(scipy.linalg, "eigh", _fake_eigh)
        products, put = [], projection_module._kernels.put_trajectories
        patch.setattr(projection_module, "_kernels", types.SimpleNamespace(
            put_trajectories=lambda product, *rest: products.append(product.copy()) or put(product, *rest)))
        for guard in ("guarded", "no-op"):
            if guard == "no-op":  # BLAS keeps the caller's count
                patch.setattr(determinism._SingleThreadedBlas, "__enter__", lambda self: self)
                patch.setattr(determinism._SingleThreadedBlas, "__exit__", lambda self, *exc: False)
            for name, (one, two) in _steps_under_one_and_two_threads(products).items():
                seen[f"{name} {guard}"] = "same" if np.array_equal(one, two) else "differ"
    return seen


def test_pca_steps_give_the_same_bits_with_one_or_two_blas_threads():
    """With the guard every step's bits are the same under 1 and 2 BLAS threads; with the guard
    made a no-op, each differs (so the fake BLAS does follow the thread count, and the guard is
    what holds it)."""
    script = "import json, tests.pipelines.test_determinism as t; print(json.dumps(t.pca_bits()))"
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "2", "OMP_NUM_THREADS": "2", "MKL_NUM_THREADS": "2"}
    done = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=300,
                          cwd=ROOT)
    assert done.returncode == 0, done.stderr
    seen = json.loads(done.stdout.splitlines()[-1])
    if "skip" in seen:
        pytest.skip(seen["skip"])
    steps = ("gram", "eigenvectors", "coefficients", "decoded")
    assert seen == {**{f"{s} guarded": "same" for s in steps}, **{f"{s} no-op": "differ" for s in steps}}


_OVERLAPPING_GUARDS = textwrap.dedent("""
    import json, threading
    import numpy, scipy.linalg  # every BLAS the codec calls, loaded
    from threadpoolctl import threadpool_info
    from coddyac_batch.common.determinism import single_threaded_blas
    def threads():
        return sorted({p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"})
    seen = {"before": threads()}
    inside, release = threading.Event(), threading.Event()
    def worker():
        with single_threaded_blas():
            inside.set()
            release.wait(10)
    thread = threading.Thread(target=worker)
    thread.start()
    inside.wait(10)
    with single_threaded_blas():
        seen["both inside"] = threads()
    seen["the other still inside"] = threads()
    release.set()
    thread.join()
    seen["after"] = threads()
    print(json.dumps(seen))
""")


def test_single_threaded_blas_holds_while_any_thread_is_inside_and_restores_after():
    """In a fresh process of two BLAS threads: what ran before in this one (other tests' decodes,
    which leave OpenBLAS in a state where a worker thread's limit does not hold) cannot decide,
    nor can an xdist worker."""
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "2", "OMP_NUM_THREADS": "2", "MKL_NUM_THREADS": "2"}
    done = subprocess.run([sys.executable, "-c", _OVERLAPPING_GUARDS], env=env, capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    seen = json.loads(done.stdout)
    if seen["before"] != [2]:
        pytest.skip(f"BLAS does not run two threads here: {seen}")
    assert seen == {"before": [2], "both inside": [1], "the other still inside": [1], "after": [2]}


_LATE_BLAS = textwrap.dedent("""
    import json, numpy as np
    from threadpoolctl import threadpool_info
    from coddyac_batch.common.determinism import single_threaded_blas
    def threads():
        return {p["filepath"]: p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"}
    with single_threaded_blas():
        np.ones((4, 4)) @ np.ones((4, 4))
    early = set(threads())
    import scipy.linalg  # scipy's own BLAS, loaded after the guard's first use
    late = {k: v for k, v in threads().items() if k not in early}
    with single_threaded_blas():
        inside = {k: v for k, v in threads().items() if k in late}
    print(json.dumps({"late": late, "inside": inside}))
""")


def test_a_blas_loaded_after_the_first_guard_is_held_at_one_thread_too():
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "2", "OMP_NUM_THREADS": "2"}
    done = subprocess.run([sys.executable, "-c", _LATE_BLAS], env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    seen = json.loads(done.stdout)
    if not seen["late"] or 2 not in seen["late"].values():
        pytest.skip(f"no BLAS of two threads loads after numpy's here: {seen}")
    assert set(seen["inside"].values()) == {1}, seen


_GUARD_AFTER_A_MAIN_THREAD_LIMIT = textwrap.dedent("""
    import json, threading, numpy as np
    from threadpoolctl import ThreadpoolController, threadpool_info
    from coddyac_batch.common.determinism import single_threaded_blas
    def threads():
        return sorted(p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas")
    # A limit set and restored by the main thread (as a guard entered there does, by open_archive
    # reading a frame), which makes it threadpoolctl's 'controlling thread' of OpenBLAS.
    limit = ThreadpoolController().limit(limits=1, user_api="blas")
    np.ones((64, 64)) @ np.ones((64, 64))
    limit.restore_original_limits()
    seen = {"before": threads()}
    def worker():
        with single_threaded_blas():
            seen["worker inside"] = threads()
    thread = threading.Thread(target=worker)
    thread.start()
    thread.join()
    seen["after"] = threads()
    print(json.dumps(seen))
""")


def test_a_worker_threads_guard_holds_after_the_main_thread_set_a_limit():
    """threadpoolctl ignores OpenBLAS limits set by any thread but the first that set one; the
    guard is process-wide and must hold in a dask worker thread all the same."""
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "2", "OMP_NUM_THREADS": "2", "MKL_NUM_THREADS": "2"}
    done = subprocess.run([sys.executable, "-c", _GUARD_AFTER_A_MAIN_THREAD_LIMIT], env=env, capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    seen = json.loads(done.stdout)
    if 2 not in seen["before"]:
        pytest.skip(f"BLAS does not run two threads here: {seen}")
    assert set(seen["worker inside"]) == {1}, seen
    assert seen["after"] == seen["before"], seen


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
