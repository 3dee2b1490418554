"""Shared test configuration: Hypothesis profiles and access to the evaluation data."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, settings

settings.register_profile("ci", derandomize=True, deadline=None, max_examples=40,
                          suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("dev", deadline=None, max_examples=40,
                          suppress_health_check=[HealthCheck.too_slow])
settings.load_profile("ci" if os.environ.get("CI") else "dev")

REPO = Path(__file__).resolve().parents[1]
DATA = REPO.parent / "shared" / "data"
DATASETS = sorted(p.name for p in DATA.iterdir() if (p / f"{p.name}.npz").is_file()) if DATA.is_dir() else []


def load_dataset(name: str, frames: int | None = None):
    """(vertices, faces) of a shared evaluation data set, skipping the test when it is absent."""
    path = DATA / name / f"{name}.npz"
    if not path.is_file():
        pytest.skip(f"evaluation data {path} is absent (it lives outside the repository)")
    with np.load(path) as d:
        vertices, faces = d["vertices"], d["faces"]
    if frames is not None:
        vertices = vertices[:frames]
    return np.ascontiguousarray(vertices), faces


@pytest.fixture
def sample():
    from coddyac_batch.sample import sample_animation
    return sample_animation(24)
