"""A killed job resumes what it finished; a changed input or setting recomputes."""

import numpy as np
import pytest

from coddyac_batch import encoder
from coddyac_batch.sample import sample_animation
from coddyac_batch.settings import Settings
from coddyac_batch import metrics
from coddyac_batch.patches import PatchCoding
from pipelines.compress import compress
from pipelines.resume import work_directory

SETTINGS = Settings(target_kg=1.0, chunk_vertices=300, patch_vertices=700)


def archive_bytes(path):
    return {str(p.relative_to(path)): p.read_bytes() for p in sorted(path.rglob("*")) if p.is_file()}


def _counting(monkeypatch, owner, name, fail_at=None):
    """Count (and optionally fail) calls of something a task calls, leaving the task itself, whose
    identity is part of its key, untouched."""
    calls = []
    real = getattr(owner, name)

    def wrapped(*args, **kwargs):
        calls.append(1)
        if fail_at is not None and len(calls) == fail_at:
            raise RuntimeError("killed (injected)")
        return real(*args, **kwargs)

    monkeypatch.setattr(owner, name, wrapped)
    return calls


def _blob_calls(monkeypatch, fail_at=None):
    return _counting(monkeypatch, PatchCoding, "blob", fail_at)


def test_a_rerun_resumes_the_finished_tasks(tmp_path, monkeypatch):
    v, f = sample_animation(8)
    npz = tmp_path / "s.npz"
    np.savez(npz, vertices=v, faces=f)
    compress(npz, tmp_path / "clean.zarr", SETTINGS, workers=1)
    assert not work_directory(tmp_path / "clean.zarr").exists(), "a finished job leaves no work files"

    out = tmp_path / "out.zarr"
    blobs = _blob_calls(monkeypatch, fail_at=3)
    with pytest.raises(RuntimeError, match="killed"):
        compress(npz, out, SETTINGS, workers=1)
    assert not out.exists() and work_directory(out).is_dir()
    done_before = len(blobs) - 1

    monkeypatch.undo()
    grams = _counting(monkeypatch, encoder, "gram_chunk")
    finals = _counting(monkeypatch, metrics, "error_chunk")
    blobs = _blob_calls(monkeypatch)
    compress(npz, out, SETTINGS, workers=1)
    assert grams == [] and finals == [], "finished passes are loaded, not recomputed"
    n_patches = -(-v.shape[1] // SETTINGS.patch_vertices)
    assert len(blobs) == n_patches - done_before
    assert archive_bytes(out) == archive_bytes(tmp_path / "clean.zarr")
    assert not work_directory(out).exists()


def test_a_changed_setting_does_not_reuse_results(tmp_path, monkeypatch):
    v, f = sample_animation(6)
    npz = tmp_path / "s.npz"
    np.savez(npz, vertices=v, faces=f)
    _blob_calls(monkeypatch, fail_at=2)
    with pytest.raises(RuntimeError):
        compress(npz, tmp_path / "o.zarr", SETTINGS, workers=1)
    monkeypatch.undo()
    finals = _counting(monkeypatch, metrics, "error_chunk")
    compress(npz, tmp_path / "o.zarr", Settings(target_kg=2.0, chunk_vertices=300, patch_vertices=700), workers=1)
    assert finals, "another target gives other tasks"
