"""A killed job resumes what it finished; a changed input or setting recomputes."""

import shutil
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from coddyac_batch import metrics
from coddyac_batch.codec import tasks
from coddyac_batch.codec.settings import Settings
from coddyac_batch.patches import PatchCoding
from coddyac_batch.testing.compare import archive_bytes
from coddyac_batch.testing.sample import sample_animation
from pipelines.compress import compress
from pipelines.resume import work_directory

SETTINGS = Settings(target_kg=1.0, read_vertices=300, patch_vertices=700)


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
    grams = _counting(monkeypatch, tasks, "gram_chunk")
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
    assert work_directory(tmp_path / "o.zarr").is_dir()
    monkeypatch.undo()
    changed = Settings(target_kg=2.0, read_vertices=300, patch_vertices=700)
    finals = _counting(monkeypatch, metrics, "error_chunk")
    compress(npz, tmp_path / "o.zarr", changed, workers=1)
    assert finals, "another target gives other tasks"
    compress(npz, tmp_path / "clean.zarr", changed, workers=1)
    assert archive_bytes(tmp_path / "o.zarr") == archive_bytes(tmp_path / "clean.zarr")


# A real kill: the `coddyac compress` command, two worker threads, SIGKILLed once its work
# directory holds finished task results. Small patches and reads make many short tasks, so the
# job is still running when the kill comes.
COMMAND = Path(sys.executable).parent / "coddyac"
KILL_SETTINGS = Settings(target_kg=1.0, read_vertices=100, patch_vertices=100)
KILL_ARGS = ["--target-kg", "1.0", "--patch-vertices", "100", "--read-vertices", "100", "--workers", "2", "--quiet"]


def _sample_npz(path, scale=1.0, frames=12):
    v, f = sample_animation(frames)
    np.savez(path, vertices=(v * scale).astype(np.float32), faces=f)
    return path


def _kill_mid_way(npz, out, extra=()):
    """Run `coddyac compress npz out` and SIGKILL it once patch coding has begun (every pass
    before it is saved): as soon as the archive being built holds a first patch."""
    work = work_directory(out)
    for _ in range(3):  # a job that beat the kill (a starved test process) is run again
        proc = subprocess.Popen([str(COMMAND), "compress", str(npz), str(out), *KILL_ARGS, *extra],
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        deadline = time.monotonic() + 120
        while proc.poll() is None and time.monotonic() < deadline:
            if any(work.glob("archive-*.zarr/patches/c/*")):
                proc.send_signal(signal.SIGKILL)
                break
            time.sleep(0.001)
        _, err = proc.communicate(timeout=120)
        if proc.returncode == -signal.SIGKILL:
            break
        assert proc.returncode == 0, err.decode()
        shutil.rmtree(out)
    assert proc.returncode == -signal.SIGKILL, "the job finished before it could be killed"
    assert not out.exists() and any(work.glob("*.pkl"))
    return work


def _rerun(npz, out, extra=()):
    proc = subprocess.run([str(COMMAND), "compress", str(npz), str(out), *KILL_ARGS, *extra], capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert not work_directory(out).exists()


def test_a_killed_command_resumes_to_the_same_bytes_and_recomputes_a_truncated_result(tmp_path):
    npz = _sample_npz(tmp_path / "s.npz")
    out = tmp_path / "out.zarr"
    work = _kill_mid_way(npz, out)
    # A task result cut short (a full disk, a copy interrupted): detected, and computed again.
    largest = max(work.glob("*.pkl"), key=lambda p: p.stat().st_size)
    largest.write_bytes(largest.read_bytes()[:largest.stat().st_size // 2])
    _rerun(npz, out)
    compress(npz, tmp_path / "clean.zarr", KILL_SETTINGS)
    assert archive_bytes(out) == archive_bytes(tmp_path / "clean.zarr")


def test_an_input_changed_after_a_kill_is_recomputed(tmp_path):
    npz = _sample_npz(tmp_path / "s.npz")
    out = tmp_path / "out.zarr"
    _kill_mid_way(npz, out)
    _sample_npz(npz, scale=1.5)  # the same file, rewritten: same size, other values
    _rerun(npz, out)
    compress(npz, tmp_path / "clean.zarr", KILL_SETTINGS)
    assert archive_bytes(out) == archive_bytes(tmp_path / "clean.zarr")


def test_a_killed_job_of_temporal_segments_resumes_to_the_same_bytes(tmp_path):
    """Killed while the first segment's patches are written: the rerun keeps the archive's rows
    (made with room for every segment) and the finished tasks, and ends with the same bytes."""
    npz = _sample_npz(tmp_path / "s.npz", frames=40)
    out = tmp_path / "out.zarr"
    _kill_mid_way(npz, out, ("--segment-frames", "24"))
    _rerun(npz, out, ("--segment-frames", "24"))
    compress(npz, tmp_path / "clean.zarr", replace(KILL_SETTINGS, segment_frames=24))
    assert archive_bytes(out) == archive_bytes(tmp_path / "clean.zarr")
