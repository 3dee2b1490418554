"""Resuming an interrupted job: every task's result is kept in a work directory beside the output
until the job succeeds, so a rerun of the same job (same input, same settings) loads what was
finished instead of computing it again.

A task's key is a hash of the input's fingerprint, the function and every argument it gets: a
changed input, setting or upstream result gives new keys, never a stale result.

One job at a time writes an output: :func:`job_lock` holds an exclusive ``flock`` on the work
directory's lock file for the job's lifetime, and writes the holder's pid, host and start into it
for the message a refused job prints. The kernel releases the lock when the process ends, however
it ends (SIGKILL included), so a killed job never blocks its rerun and no stale lock has to be
guessed about: a lock file made with O_EXCL would stay behind, and the pid in it means nothing on
another host. On NFS, Linux emulates flock with a lock the server holds, so jobs on other hosts
see it (not with the ``nolock`` or ``local_lock=flock`` mount options; the lock of a client that
vanished lasts until its lease expires, about 90 s); CephFS locks across hosts too, Lustre only
when mounted with ``-o flock``. Where the file system has no locks, the job runs unlocked, with
a warning. Object stores have none: an output at a URL is not locked.
"""

from __future__ import annotations

import contextlib
import datetime
import fcntl
import functools
import hashlib
import json
import logging
import os
import pickle
import shutil
import socket
from pathlib import Path

import numpy as np

from coddyac_batch.errors import OutputBusyError

#: The file of the work directory that a running job holds locked (and names itself in).
LOCK_NAME = "lock"
#: Opens of the lock file before giving up, when each one finds it replaced (by jobs that finish
#: and remove their work directory just then).
LOCK_TRIES = 10


def input_fingerprint(path) -> str:
    """Path, total size and newest modification time of a local input (a file or a directory)."""
    text = os.fspath(path)
    if "://" in text or not os.path.exists(text):
        return text
    root = Path(text)
    files = [root] if root.is_file() else [p for p in root.rglob("*") if p.is_file()]
    stats = [p.stat() for p in files]
    return f"{root.resolve()}|{sum(s.st_size for s in stats)}|{max((s.st_mtime_ns for s in stats), default=0)}"


def _digest(value, h) -> None:
    """Feed a stable description of ``value`` to the hash ``h`` (arrays by their bytes)."""
    if isinstance(value, np.ndarray):
        h.update(f"nd{value.dtype.str}{value.shape}".encode())
        h.update(np.ascontiguousarray(value).tobytes())
    elif isinstance(value, (list, tuple)):
        h.update(f"seq{len(value)}".encode())
        for v in value:
            _digest(v, h)
    elif isinstance(value, dict):
        for k in sorted(value):
            h.update(str(k).encode())
            _digest(value[k], h)
    elif isinstance(value, functools.partial):
        _digest((value.func, value.args, value.keywords), h)
    elif callable(value) and hasattr(value, "__qualname__"):
        h.update(f"{value.__module__}.{value.__qualname__}".encode())
    elif isinstance(getattr(value, "source", None), str) and hasattr(value, "n_vertices"):
        # An input source: the job's fingerprint identifies its contents.
        h.update(f"{type(value).__qualname__}|{value.source}|{value.n_vertices}".encode())
    elif hasattr(value, "__dict__") and not isinstance(value, type):
        h.update(type(value).__qualname__.encode())
        _digest({k: v for k, v in vars(value).items() if not k.startswith("_")}, h)
    else:
        h.update(repr(value).encode())


def task_key(fingerprint: str, function, item) -> str:
    h = hashlib.sha256(fingerprint.encode())
    _digest(function, h)
    _digest(item, h)
    return h.hexdigest()


def work_directory(output) -> Path:
    """Where a job writing ``output`` (a local path) keeps its finished tasks."""
    out = Path(os.fspath(output))
    return out.parent / f".{out.name}.work"


def staging_directory(workdir: Path, fingerprint: str, settings) -> Path:
    """Where the job's archive is built inside ``workdir``: named by the input and the settings,
    so a rerun of the same job continues it, and a different job never mixes its patches in
    (the others' leftovers are removed)."""
    h = hashlib.sha256(fingerprint.encode())
    _digest(settings, h)
    staging = workdir / f"archive-{h.hexdigest()[:16]}.zarr"
    if workdir.is_dir():
        for other in workdir.glob("archive-*.zarr"):
            if other != staging:
                shutil.rmtree(other, ignore_errors=True)
    staging.mkdir(parents=True, exist_ok=True)
    return staging


def run_and_save(function, path: str, item):
    """Run one task and keep its result at ``path`` (written whole, then renamed)."""
    value = function(item)
    tmp = f"{path}.{os.getpid()}.tmp"
    with open(tmp, "wb") as f:
        pickle.dump(value, f, protocol=pickle.HIGHEST_PROTOCOL)
    os.replace(tmp, path)
    return value


def resumable(map_fn, fingerprint: str, workdir: Path):
    """Wrap ``map_fn`` so every finished task's result is saved in ``workdir`` (by the task
    itself, as soon as it is done) and loaded instead of recomputed on a rerun."""
    workdir.mkdir(parents=True, exist_ok=True)

    def cached_map(function, items, stage: str = "", vertices: int | None = None):
        items = list(items)
        paths = [str(workdir / f"{task_key(fingerprint, function, item)}.pkl") for item in items]
        results: list = [None] * len(items)
        todo = []
        for i, path in enumerate(paths):
            try:
                with open(path, "rb") as f:
                    results[i] = pickle.load(f)
            except (OSError, EOFError, pickle.UnpicklingError):
                todo.append(i)
        if todo:
            done = map_fn(_Saving(function), [(paths[i], items[i]) for i in todo], stage=stage,
                          vertices=vertices if len(todo) == len(items) else None)
            for i, value in zip(todo, done):
                results[i] = value
        return results

    return cached_map


class _Saving:
    """A picklable task that saves its result (under the wrapped function's name, which dask
    names its tasks by: the dashboard and the scheduler's task prefixes show what runs)."""

    def __init__(self, function):
        self.function = function
        base = function.func if isinstance(function, functools.partial) else function
        self.__name__ = getattr(base, "__name__", "task")

    def __call__(self, job):
        path, item = job
        return run_and_save(self.function, path, item)


@contextlib.contextmanager
def job_lock(workdir: Path, output):
    """Hold the exclusive lock of the job writing ``output`` (its work directory ``workdir``)
    for the block.

    Raises
    ------
    OutputBusyError
        Another job holds it (the message names its process, host and start).
    """
    lock = workdir / LOCK_NAME
    fd = _acquire(lock, output)
    try:
        if fd is not None:
            _name_holder(fd)
        yield
    finally:
        if fd is not None:
            if _holds_only(workdir, lock):  # a job that kept nothing leaves nothing
                lock.unlink()
            os.close(fd)
        # Empty once its files are gone; on NFS only now that the lock file is closed (an open
        # file that is removed lingers as a .nfs* file until then).
        with contextlib.suppress(OSError):
            workdir.rmdir()


def _acquire(path: Path, output) -> int | None:
    """An open descriptor of the lock file at ``path``, locked; None when the file system has no
    locks."""
    for _ in range(LOCK_TRIES):
        path.parent.mkdir(parents=True, exist_ok=True)
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
        except FileNotFoundError:  # a finishing job removed the directory just then
            continue
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _holder(fd)
            os.close(fd)
            raise OutputBusyError(
                f"{output}: another compress is writing this output ({holder}); wait for it to "
                "end, or stop it, then rerun this command (it resumes what was finished)") from None
        except OSError as exc:  # ENOLCK, ENOSYS, EOPNOTSUPP: no locks on this file system
            os.close(fd)
            logging.getLogger(__name__).warning(
                "coddyac: warning: %s: cannot lock %s (%s); nothing stops another job writing "
                "the same output", output, path, exc.strerror or exc)
            return None
        if _is_current(fd, path):
            return fd
        os.close(fd)  # locked a file a finishing job had just removed: lock the new one
    raise OutputBusyError(f"{output}: the lock {path} keeps being replaced; rerun later")


def _holds_only(directory: Path, path: Path) -> bool:
    try:
        return [entry.name for entry in directory.iterdir()] == [path.name]
    except OSError:
        return False


def _is_current(fd: int, path: Path) -> bool:
    try:
        named = os.stat(path)
    except FileNotFoundError:
        return False
    held = os.fstat(fd)
    return (named.st_dev, named.st_ino) == (held.st_dev, held.st_ino)


def _name_holder(fd: int) -> None:
    """Write who holds the lock into the lock file (what a refused job reports)."""
    started = datetime.datetime.now().astimezone().isoformat(timespec="seconds")
    record = json.dumps({"pid": os.getpid(), "host": socket.gethostname(), "started": started})
    os.ftruncate(fd, 0)
    os.pwrite(fd, record.encode(), 0)


def _holder(fd: int) -> str:
    """Who holds the lock, from the lock file (written just after it was taken, so it may be
    empty for an instant)."""
    try:
        record = json.loads(os.pread(fd, 4096, 0))
        return f"pid {record['pid']} on {record['host']}, started {record['started']}"
    except (OSError, ValueError, TypeError, KeyError):
        return "process unknown"


def finish(workdir: Path) -> None:
    """The job succeeded: its saved results are no longer needed."""
    shutil.rmtree(workdir, ignore_errors=True)
