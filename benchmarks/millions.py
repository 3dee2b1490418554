"""``make bench-millions`` (part of ``make bench-scale``): memory that does not grow with the
vertex count, from a few hundred thousand to 16M vertices, on local threads and on a loopback
dask cluster.

Inputs, generated in the scratch folder: elephant_gallop Loop-subdivided LEVELS times and
copied COPIES times side by side (``tools.point_cache_mesh``), its first 20 frames, as a PC2
point cache and a plain OBJ faces mesh. For each: ``coddyac compress`` and ``coddyac decompress``
to .pc2 on local threads (peak resident memory of the process by psutil sampling, wall time),
then ``coddyac compress --scheduler`` on a loopback cluster (``dask scheduler`` and ``dask worker
--nworkers 2 --nthreads 1 --memory-limit 3GB``): the peak of the driver and of every worker,
whether a worker paused, the time, and whether the archive equals the local one byte for byte.
Rewrites the generated part of BENCHMARKS.md's section "Millions of vertices".

    python -m benchmarks.millions [--cases LEVELS:COPIES ...] [--frames F] [--repeats R]
                                  [--scratch DIR] [--no-cluster] [--before CHECKOUT]

``--before CHECKOUT`` also runs compress and decompress (local threads) with another checkout's
code (a ``git worktree`` of an older commit, its numba caches warmed), for a before/after table.
"""

from __future__ import annotations

import argparse
import contextlib
import filecmp
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import psutil

from .common import DATA, machine, today, write_generated_section

DEFAULT_CASES = ("1:1", "1:6", "2:6", "3:6")
SET = "elephant_gallop"
HEADING = "## Millions of vertices: local and on a loopback cluster"
BEGIN, END = "<!-- millions: generated -->", "<!-- millions: end -->"
COMMAND = [sys.executable, "-m", "pipelines.cli"]
WORKER_LIMIT = "3GB"
#: Seconds between two looks at the processes' memory.
SAMPLE_SECONDS = 0.02


class PeakSampler:
    """The peak resident set of a process and, separately, of each of ``others``, sampled on a
    thread until stopped."""

    def __init__(self, pid: int, others: list[psutil.Process] = ()):
        self.process, self.others = psutil.Process(pid), list(others)
        self.peak, self.other_peaks = 0, [0] * len(self.others)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            with contextlib.suppress(psutil.Error):
                self.peak = max(self.peak, self.process.memory_info().rss)
            for i, other in enumerate(self.others):
                with contextlib.suppress(psutil.Error):
                    self.other_peaks[i] = max(self.other_peaks[i], other.memory_info().rss)
            time.sleep(SAMPLE_SECONDS)

    def stop(self) -> None:
        self._stop.set()
        self._thread.join()


def measured(cmd: list[str], others: list[psutil.Process] = (), env: dict | None = None,
             cwd: str | None = None) -> dict:
    """Run ``cmd``: wall seconds, its peak RSS (MB) and each of ``others``'."""
    start = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=cwd)
    sampler = PeakSampler(proc.pid, others)
    out, err = proc.communicate()
    sampler.stop()
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{err[-2000:]}")
    return {"seconds": time.perf_counter() - start, "peak_mb": sampler.peak / 2 ** 20,
            "other_mb": [p / 2 ** 20 for p in sampler.other_peaks], "stdout": out}


def median_of(runs: list[dict]) -> dict:
    return {"seconds": statistics.median(r["seconds"] for r in runs),
            "peak_mb": statistics.median(r["peak_mb"] for r in runs),
            "other_mb": [statistics.median(col) for col in zip(*(r["other_mb"] for r in runs))]}


@contextlib.contextmanager
def loopback_cluster(root: Path, limit: str = WORKER_LIMIT):
    """A dask scheduler and two one-thread worker processes of ``limit`` each; yields (address,
    the worker processes, the workers' log)."""
    env = dict(os.environ, MALLOC_MMAP_THRESHOLD_="1048576")
    bin_dir = Path(sys.executable).parent
    sched_file, log = root / "scheduler.json", root / "workers.log"
    scheduler = subprocess.Popen([str(bin_dir / "dask"), "scheduler", "--scheduler-file", str(sched_file),
                                  "--port", "0", "--dashboard-address", ":0"], env=env,
                                 stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    workers = None
    try:
        for _ in range(200):
            if sched_file.exists() and sched_file.stat().st_size:
                break
            time.sleep(0.1)
        address = json.loads(sched_file.read_text())["address"]
        with open(log, "w") as fh:
            workers = subprocess.Popen([str(bin_dir / "dask"), "worker", address, "--nworkers", "2",
                                        "--nthreads", "1", "--memory-limit", limit], env=env,
                                       stdout=fh, stderr=subprocess.STDOUT)
        from distributed import Client
        with Client(address, timeout=60) as client:
            client.wait_for_workers(2, timeout=60)
        leaves = [p for p in psutil.Process(workers.pid).children(recursive=True)
                  if "spawn" in " ".join(p.cmdline())]
        yield address, leaves, log
    finally:
        for proc in (workers, scheduler):
            if proc is not None:
                proc.terminate()
                with contextlib.suppress(subprocess.TimeoutExpired):
                    proc.wait(20)


def same_tree(a: Path, b: Path) -> bool:
    """Whether two archive directories hold the same files with the same bytes."""
    files_a = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    files_b = sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file())
    return files_a == files_b and all(filecmp.cmp(a / f, b / f, shallow=False) for f in files_a)


def local_runs(pc2: Path, obj: Path, scratch: Path, repeats: int, checkout: Path | None = None) -> dict:
    """Compress and decompress to .pc2 on local threads (with ``checkout``'s code when given):
    their medians, the archive's version and size."""
    local, decoded = scratch / "local.zarr", scratch / "decoded.pc2"
    env = None if checkout is None else dict(os.environ, PYTHONPATH=str(checkout))
    cwd = None if checkout is None else str(checkout)

    def run(cmd):
        return measured(cmd, env=env, cwd=cwd)
    out = {"compress": median_of([run([*COMMAND, "compress", str(pc2), str(local), "--faces", str(obj),
                                       "--overwrite"]) for _ in range(repeats)])}
    header = json.loads((local / "zarr.json").read_text())["attributes"]["coddyac"]
    out["version"] = header["format_version"]
    out["archive_mb"] = sum(p.stat().st_size for p in local.rglob("*") if p.is_file()) / 1e6
    out["decompress"] = median_of([run([*COMMAND, "decompress", str(local), str(decoded), "--overwrite"])
                                   for _ in range(repeats)])
    decoded.unlink()
    return out


def run_case(levels: int, copies: int, frames: int, repeats: int, scratch: Path, cluster: bool,
             before: Path | None = None, warm: bool = False) -> dict:
    from tools.point_cache_mesh import write_point_cache_mesh

    pc2, obj = scratch / f"L{levels}x{copies}.pc2", scratch / f"L{levels}x{copies}.obj"
    n_vertices, n_faces = write_point_cache_mesh(DATA / SET / f"{SET}.npz", levels, frames, pc2, obj, copies)
    row = {"levels": levels, "copies": copies, "vertices": n_vertices, "faces": n_faces, "frames": frames,
           "input_gb": (pc2.stat().st_size + obj.stat().st_size) / 1e9}
    if before is not None:
        if warm:  # the checkout's numba caches compile on its first run: not timed
            local_runs(pc2, obj, scratch, 1, before)
        row["before"] = local_runs(pc2, obj, scratch, repeats, before)
    row.update(local_runs(pc2, obj, scratch, repeats))
    local = scratch / "local.zarr"
    if cluster:
        with loopback_cluster(scratch) as (address, workers, log):
            remote = scratch / "cluster.zarr"
            runs = [measured([*COMMAND, "compress", str(pc2), str(remote), "--faces", str(obj), "--overwrite",
                              "--scheduler", address], workers) for _ in range(repeats)]
            row["cluster"] = median_of(runs)
            row["cluster"]["paused"] = "Pausing worker" in log.read_text()
            row["cluster"]["identical"] = same_tree(local, remote)
        shutil.rmtree(remote)
    shutil.rmtree(local)
    pc2.unlink()
    obj.unlink()
    return row


def render(rows: list[dict], repeats: int) -> str:
    runs = "one run each" if repeats == 1 else f"medians of {repeats} runs"
    lines = [f"Measured on {today()} on {machine()} (24 GB), {runs}, default settings, by "
             "`make bench-millions` (`python -m benchmarks.millions`). Inputs: elephant_gallop "
             "Loop-subdivided L times and copied C times side by side, its first 20 frames, as a PC2 "
             "point cache and a plain OBJ faces mesh (generated in a temporary folder). Peak resident "
             "memory of each process, sampled every 20 ms (psutil). Cluster: `dask scheduler` and `dask "
             f"worker --nworkers 2 --nthreads 1 --memory-limit {WORKER_LIMIT}` on this machine.", "",
             "| vertices x frames | L x C | version | archive MB | compress s | peak MB | decompress .pc2 s "
             "| peak MB | cluster s | driver peak MB | worker peaks MB | paused | same bytes |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    if any("before" in r for r in rows):
        lines += ["", "Before (the other checkout's code, same inputs, local threads):", "",
                  "| vertices x frames | version | archive MB | compress s | peak MB | decompress .pc2 s | peak MB |",
                  "|---|---|---|---|---|---|---|"]
        for r in rows:
            if "before" in r:
                b = r["before"]
                lines.append(f"| {r['vertices']:,} x {r['frames']} | {b['version']} | {b['archive_mb']:.2f} | "
                             f"{b['compress']['seconds']:.1f} | {b['compress']['peak_mb']:.0f} | "
                             f"{b['decompress']['seconds']:.1f} | {b['decompress']['peak_mb']:.0f} |")
        lines += ["", "After:", "", *lines[2:4]]
        del lines[2:4]
    for r in rows:
        c, d = r["compress"], r["decompress"]
        k = r.get("cluster")
        cluster = (f"{k['seconds']:.1f} | {k['peak_mb']:.0f} | {' / '.join(f'{m:.0f}' for m in k['other_mb'])} | "
                   f"{'yes' if k['paused'] else 'no'} | {'yes' if k['identical'] else 'NO'}") if k else "- | - | - | - | -"
        lines.append(f"| {r['vertices']:,} x {r['frames']} | {r['levels']} x {r['copies']} | {r['version']} | "
                     f"{r['archive_mb']:.2f} | {c['seconds']:.1f} | {c['peak_mb']:.0f} | {d['seconds']:.1f} | "
                     f"{d['peak_mb']:.0f} | {cluster} |")
    lines += ["", *_verdicts(rows)]
    return "\n".join(lines)


def _verdicts(rows: list[dict]) -> list[str]:
    """Issue 25's targets, against the case nearest 1M vertices and the largest."""
    if len(rows) < 2:
        return []
    base = min(rows, key=lambda r: abs(r["vertices"] - 1_000_000))
    top = max(rows, key=lambda r: r["vertices"])

    def throughput(r):
        return r["vertices"] * r["frames"] / r["compress"]["seconds"] / 1e6

    out = [f"- Compress peak at {top['vertices']:,} vertices / at {base['vertices']:,}: "
           f"{top['compress']['peak_mb'] / base['compress']['peak_mb']:.2f}x (target at most 1.5x); decompress "
           f"{top['decompress']['peak_mb'] / base['decompress']['peak_mb']:.2f}x.",
           f"- Compress throughput {throughput(top):.2f} M vertex-frames/s at {top['vertices']:,} vertices, "
           f"{throughput(base):.2f} M at {base['vertices']:,}: {throughput(top) / throughput(base):.0%} "
           "(target at least 90%)."]
    if top.get("cluster"):
        k = top["cluster"]
        out.append(f"- Cluster at {top['vertices']:,} vertices: driver peak {k['peak_mb']:.0f} MB (target at most "
                   f"512), workers {' / '.join(f'{m:.0f}' for m in k['other_mb'])} MB of {WORKER_LIMIT}, "
                   f"{'a worker paused' if k['paused'] else 'none paused'}, archive "
                   f"{'byte-identical to' if k['identical'] else 'DIFFERENT from'} the local one.")
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", nargs="+", default=list(DEFAULT_CASES), metavar="LEVELS:COPIES")
    parser.add_argument("--frames", type=int, default=20)
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--scratch", type=Path, default=None, help="where the inputs go (default: a temporary folder)")
    parser.add_argument("--no-cluster", action="store_true", help="local threads only")
    parser.add_argument("--before", type=Path, default=None, metavar="CHECKOUT",
                        help="also run compress and decompress with this checkout's code")
    args = parser.parse_args(argv)
    if not (DATA / SET / f"{SET}.npz").is_file():
        print(f"benchmarks.millions: {DATA / SET} is absent: nothing to measure", file=sys.stderr)
        return 0
    rows = []
    with tempfile.TemporaryDirectory(dir=args.scratch, prefix="coddyac-millions-") as scratch:
        for i, case in enumerate(args.cases):
            levels, copies = map(int, case.split(":"))
            row = run_case(levels, copies, args.frames, args.repeats, Path(scratch), not args.no_cluster,
                           args.before, warm=i == 0)
            print(json.dumps({k: v for k, v in row.items()}, default=str), flush=True)
            rows.append(row)
    text = render(rows, args.repeats)
    write_generated_section(text, HEADING, BEGIN, END)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
