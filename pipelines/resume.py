"""Resuming an interrupted job: every task's result is kept in a work directory beside the output
until the job succeeds, so a rerun of the same job (same input, same settings) loads what was
finished instead of computing it again.

A task's key is a hash of the input's fingerprint, the function and every argument it gets: a
changed input, setting or upstream result gives new keys, never a stale result.
"""

from __future__ import annotations

import functools
import hashlib
import os
import pickle
import shutil
from pathlib import Path

import numpy as np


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

    def cached_map(function, items):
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
            done = map_fn(_Saving(function), [(paths[i], items[i]) for i in todo])
            for i, value in zip(todo, done):
                results[i] = value
        return results

    return cached_map


class _Saving:
    """A picklable task that saves its result (keeps the wrapped function's name for the log)."""

    def __init__(self, function):
        self.function = function
        base = function.func if isinstance(function, functools.partial) else function
        self.__name__ = getattr(base, "__name__", "task")

    def __call__(self, job):
        path, item = job
        return run_and_save(self.function, path, item)


def finish(workdir: Path) -> None:
    """The job succeeded: its saved results are no longer needed."""
    shutil.rmtree(workdir, ignore_errors=True)
