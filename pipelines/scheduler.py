"""Where dask runs the library's per-chunk steps: a local pool, or a dask.distributed cluster.

``map_fn(function, items, stage=..., vertices=...)`` is the one hook the library's encoder and
decoder take (they name each stage and the vertices its items cover); here it becomes one dask
task per item (on a local pool, a stage of one item runs in the calling thread), gathered in item
order (so results, and the archive's bytes, do not depend on the scheduler or on the order tasks
finish in). Each call is one stage of a job: it
logs a line with its time and throughput, and shows a progress bar on a terminal.
"""

from __future__ import annotations

import contextlib
import os
import sys
import time

from threadpoolctl import threadpool_limits

from coddyac_batch.common.memory import pin_mmap_threshold
from coddyac_batch.errors import WorkerMemoryError

MB = 1 << 20

ADDRESS_VARIABLE = "DASK_SCHEDULER_ADDRESS"

class Reporter:
    """Log lines (stderr) and, on a terminal, progress bars, one per stage; silent when quiet."""

    def __init__(self, quiet: bool = False, stream=None):
        self.quiet = quiet
        self.stream = stream or sys.stderr

    def bar(self, local: bool):
        if self.quiet or not local or not getattr(self.stream, "isatty", lambda: False)():
            return contextlib.nullcontext()
        from dask.diagnostics import ProgressBar
        return ProgressBar(out=self.stream, minimum=1.0)

    def done(self, stage: str, tasks: int, vertices: int | None, seconds: float) -> None:
        if self.quiet:
            return
        rate = f", {vertices / max(seconds, 1e-9) / 1e6:.2f} M vertices/s" if vertices else ""
        print(f"coddyac: {stage or 'stage'}: {tasks} tasks in {seconds:.2f} s{rate}", file=self.stream)


def _mapper(scheduler, reporter: Reporter, local: bool, **options):
    def map_fn(function, items, stage: str = "", vertices: int | None = None):
        items = list(items)
        start = time.perf_counter()
        if local and len(items) <= 1:
            # One task has nothing to run beside it: in this thread, without importing dask
            # (0.085 s, most of the start-up of a seek of a few frames).
            results = [function(item) for item in items]
        else:
            import dask

            tasks = [dask.delayed(function, pure=False)(item) for item in items]
            with reporter.bar(local):
                if local:
                    results = list(dask.compute(*tasks, scheduler=scheduler or _threaded_get(), **options))
                else:
                    results = _watched(scheduler, tasks, stage)
        reporter.done(stage, len(items), vertices, time.perf_counter() - start)
        return results
    if not local:
        map_fn.client = scheduler
    return map_fn


#: How often a cluster stage looks at its workers while it waits, and how long every worker
#: may stay paused (at its memory limit, taking no task) before the job gives up.
WATCH_SECONDS = 5.0
STALL_SECONDS = 120.0
#: How often it looks whether its tasks are done.
POLL_SECONDS = 0.05


def _watched(client, tasks: list, stage: str) -> list:
    """The results of ``tasks`` on ``client``'s cluster, in order; a WorkerMemoryError when every
    worker stays paused for STALL_SECONDS (a paused worker waits for memory its own task holds:
    without this, a job that cannot fit would wait for ever)."""
    futures = client.compute(tasks)
    paused_since, look = None, time.monotonic() + WATCH_SECONDS
    try:
        while not all(f.done() for f in futures):
            if any(f.status == "error" for f in futures):
                break  # gather raises the task's error
            time.sleep(POLL_SECONDS)
            if time.monotonic() < look:
                continue
            look = time.monotonic() + WATCH_SECONDS
            workers = client.scheduler_info(n_workers=-1)["workers"].values()
            if not (workers and all(w.get("status") == "paused" for w in workers)):
                paused_since = None
                continue
            paused_since = paused_since or time.monotonic()
            if time.monotonic() - paused_since >= STALL_SECONDS:
                limit = min(int(w.get("memory_limit") or 0) for w in workers)
                raise WorkerMemoryError(
                    f"{stage or 'a stage'}: every worker ({len(workers)}) stayed paused at its memory "
                    f"limit for {STALL_SECONDS:.0f} s (the smallest limit is {limit / MB:.0f} MB): use "
                    f"workers with more memory, or smaller --patch-vertices / --read-vertices")
        return client.gather(futures)
    finally:
        client.cancel([f for f in futures if not f.done()])


def require_fit(map_fn, footprint) -> None:
    """Refuse, before a job starts, a cluster whose smallest worker cannot hold ``footprint``
    (a :class:`~coddyac_batch.codec.footprint.Footprint`) below the memory fraction at which
    dask pauses it; nothing to check on a local pool."""
    client = getattr(map_fn, "client", None)
    if client is None:
        return
    workers = client.scheduler_info(n_workers=-1)["workers"].values()
    limits = [int(w["memory_limit"]) for w in workers if w.get("memory_limit")]
    if not limits:
        return  # no worker has a limit (or none has joined yet: the job waits for them)
    import dask

    pause = dask.config.get("distributed.worker.memory.pause", 0.8) or \
        dask.config.get("distributed.worker.memory.terminate", 0.95) or 1.0
    usable = int(min(limits) * pause)
    if footprint.bytes > usable:
        raise WorkerMemoryError(
            f"{footprint.what} needs about {footprint.bytes / MB:.0f} MB on a worker "
            f"({footprint.task_bytes / MB:.0f} MB for the task, the rest a worker's own), but the smallest "
            f"worker's memory limit is {min(limits) / MB:.0f} MB ({usable / MB:.0f} MB before dask pauses it): "
            f"use workers with more memory, or smaller --patch-vertices / --read-vertices")


def cluster_address(address: str | None = None) -> str | None:
    """The dask.distributed scheduler a job runs on: ``address``, else DASK_SCHEDULER_ADDRESS,
    else None (a local pool)."""
    return address or os.environ.get(ADDRESS_VARIABLE) or None


@contextlib.contextmanager
def dask_map(address: str | None = None, workers: int | None = None, quiet: bool = True):
    """Yield a ``map_fn`` running on the cluster at ``address`` (or DASK_SCHEDULER_ADDRESS),
    else on a local thread pool of ``workers`` threads (default: every core)."""
    reporter = Reporter(quiet=quiet)
    # Freed chunk-sized arrays must leave the resident set (see coddyac_batch.common.memory); cluster
    # workers get the same with MALLOC_MMAP_THRESHOLD_=1048576 in their environment.
    pin_mmap_threshold()
    address = cluster_address(address)
    if address:
        from distributed import Client
        with Client(address, set_as_default=False) as client:
            yield _mapper(client, reporter, local=False)
        return
    cores = os.cpu_count() or 1
    workers = workers or cores
    # Each worker thread calls BLAS: left alone, every call would start a thread per core, and
    # the workers' threads would fight over the cores (measured: pass 3 25 % slower).
    with threadpool_limits(max(1, cores // workers), user_api="blas"):
        # The threaded scheduler itself, not its name: given the name, dask imports distributed
        # (0.35 s) to look for a client first.
        # None: dask.threaded.get, imported at the first stage of several tasks.
        yield _mapper(None, reporter, local=True, num_workers=workers)


def _threaded_get():
    """dask's threaded scheduler (a local job's, where ``_mapper`` is given None)."""
    import dask.threaded

    return dask.threaded.get
