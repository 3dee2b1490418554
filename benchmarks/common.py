"""Helpers shared by the benchmark scripts: timing medians, data access, machine description."""

from __future__ import annotations

import datetime
import platform
import statistics
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
DATA = REPO.parent / "shared" / "data"


def median_seconds(fn, repeats: int = 5, warmup: int = 1) -> float:
    """Median wall time of ``fn()`` over ``repeats`` runs after ``warmup`` untimed runs."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def load(name: str, frames: int | None = None):
    """(vertices, faces) of a shared data set, or None when the data folder is absent."""
    path = DATA / name / f"{name}.npz"
    if not path.is_file():
        return None
    with np.load(path) as d:
        v, f = d["vertices"], d["faces"]
    return (np.ascontiguousarray(v[:frames]) if frames else v), f.astype(np.int64)


def machine() -> str:
    import numba
    import zarr

    from coddyac_batch.evaluate import processor
    return (f"{processor()}, Python {platform.python_version()}, numpy {np.__version__}, "
            f"numba {numba.__version__}, zarr {zarr.__version__}")


def today() -> str:
    return datetime.date.today().isoformat()
