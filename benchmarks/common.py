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


def write_generated_section(text: str, heading: str, begin: str, end: str, path: Path | None = None) -> str | None:
    """Put ``text`` (the generated part) into the section ``heading`` of BENCHMARKS.md, between
    the marker lines ``begin`` and ``end``.

    Where the section already has the markers, only what lies between them is replaced and the
    hand-written notes around them are kept. Otherwise the whole section is replaced (a section
    without markers is all hand-written), and its old text is returned so that the caller can
    show it; None when nothing hand-written was replaced. A missing section goes before
    "## Fuzzing" (the hand-written record at the end), else at the end.
    """
    path = REPO / "BENCHMARKS.md" if path is None else path
    body = path.read_text() if path.exists() else "# Benchmarks\n"
    generated = f"{begin}\n\n{text.strip()}\n\n{end}\n"
    replaced = None
    if heading in body:
        start = body.index(heading)
        nxt = body.find("\n## ", start + len(heading))
        stop = len(body) if nxt < 0 else nxt + 1
        section = body[start:stop]
        if begin in section and end in section and section.index(begin) < section.index(end):
            head = section[:section.index(begin)]
            tail = section[section.index(end) + len(end):].strip("\n")
        else:
            head, tail, replaced = heading + "\n\n", "", section
        new = head + generated + ("\n" + tail + "\n" if tail else "")
        body = body[:start] + new + ("\n" if nxt >= 0 else "") + body[stop:]
    else:
        new = f"{heading}\n\n{generated}"
        fuzz = body.find("\n## Fuzzing")
        # a new section goes before the hand-written 'Fuzzing' one, else at the end
        body = body[:fuzz + 1] + new + "\n" + body[fuzz + 1:] if fuzz >= 0 else body.rstrip() + "\n\n" + new
    path.write_text(body)
    return replaced
