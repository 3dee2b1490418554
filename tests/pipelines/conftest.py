"""Fixtures the pipeline tests share."""

from types import SimpleNamespace

import numpy as np
import pytest

from coddyac_batch.codec.settings import Settings
from coddyac_batch.testing.sample import sample_animation
from pipelines.compress import compress


@pytest.fixture(scope="module")
def sample_run(tmp_path_factory):
    """The 8-frame sample (``npz``) and its archive (``archive``) from a clean compress with
    ``settings`` (small patches: four of them, read 300 vertices at a time)."""
    root = tmp_path_factory.mktemp("sample")
    vertices, faces = sample_animation(8)
    np.savez(root / "s.npz", vertices=vertices, faces=faces)
    settings = Settings(target_kg=1.0, read_vertices=300, patch_vertices=700)
    compress(root / "s.npz", root / "clean.zarr", settings)
    return SimpleNamespace(npz=root / "s.npz", archive=root / "clean.zarr", settings=settings)
