"""The shared evaluation data, for tests (it lives outside the repository, in ../shared/data)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


def dataset_names() -> list[str]:
    if not DATA.is_dir():
        return []
    return sorted(p.name for p in DATA.iterdir() if (p / f"{p.name}.npz").is_file())


def load_dataset(name: str, frames: int | None = None):
    """(vertices float32 (F, V, 3), faces int64 (T, 3)) of a shared data set; skips the calling
    test, saying why, when the data is absent."""
    import pytest

    path = DATA / name / f"{name}.npz"
    if not path.is_file():
        pytest.skip(f"evaluation data {path} is absent (it is kept outside the repository)")
    with np.load(path) as d:
        vertices, faces = d["vertices"], d["faces"]
    if frames is not None:
        vertices = vertices[:frames]
    return np.ascontiguousarray(vertices), faces.astype(np.int64)
