"""Coordinates the codec cannot take, through the real command: one line, exit 2, nothing written."""

import subprocess
import sys

import numpy as np
import pytest

from coddyac_batch.testing.sample import sample_animation


@pytest.mark.parametrize("scale, dtype, words", [
    (1e31, np.float64, "beyond 2^100"),
    (1e-33, np.float32, "below 2^-100"),
])
def test_an_animation_at_a_scale_the_codec_cannot_take_is_refused(tmp_path, scale, dtype, words):
    vertices, faces = sample_animation(6)
    path = tmp_path / "scaled.npz"
    np.savez(path, vertices=vertices.astype(dtype) * dtype(scale), faces=faces)
    before = path.read_bytes()
    out = tmp_path / "out.zarr"
    done = subprocess.run([sys.executable, "-m", "pipelines.cli", "compress", str(path), str(out), "--quiet"],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in done.stderr
    assert lines[0].startswith(f"coddyac: error: {path}: frame ") and ", vertex " in lines[0]
    assert "(axis " in lines[0] and words in lines[0]
    assert not out.exists()
    assert path.read_bytes() == before
