"""Nothing lost on the way: a job killed mid-way leaves no complete-looking archive; stages log."""

import errno
import io

import numpy as np
import pytest

from coddyac_batch.codec import encoder
from coddyac_batch.codec.settings import Settings
from coddyac_batch.errors import StorageError
from coddyac_batch.testing.sample import sample_animation
from pipelines import scheduler
from pipelines.compress import compress

SETTINGS = Settings(target_kg=1.0, read_vertices=300, patch_vertices=700)


@pytest.fixture
def sample_npz(tmp_path):
    path = tmp_path / "sample.npz"
    v, f = sample_animation(8)
    np.savez(path, vertices=v, faces=f)
    return path


def test_a_failure_while_coding_patches_leaves_no_archive(sample_npz, tmp_path, monkeypatch):
    calls = []
    real = encoder.blob_task

    def failing(item):
        calls.append(1)
        if len(calls) == 3:
            raise RuntimeError("injected failure")
        return real(item)

    monkeypatch.setattr(encoder, "blob_task", failing)
    with pytest.raises(RuntimeError, match="injected"):
        compress(sample_npz, tmp_path / "out.zarr", SETTINGS, workers=2)
    # No archive; only the hidden work directory a rerun resumes from.
    assert sorted(p.name for p in tmp_path.iterdir()) == [".out.zarr.work", "sample.npz"]
    monkeypatch.setattr(encoder, "blob_task", real)
    info = compress(sample_npz, tmp_path / "out.zarr", SETTINGS, workers=2)
    assert info["kg"] <= 1.0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.zarr", "sample.npz"]


def test_a_failure_while_writing_leaves_no_archive(sample_npz, tmp_path, monkeypatch):
    from coddyac_batch.archive import writer

    def broken(*args, **kwargs):
        raise OSError(errno.ENOSPC, "disk full (injected)")

    monkeypatch.setattr(writer, "_array", broken)
    with pytest.raises(StorageError, match="disk full"):
        compress(sample_npz, tmp_path / "out.zarr", SETTINGS)
    # No archive and no temporary; the hidden work directory keeps the finished tasks.
    assert sorted(p.name for p in tmp_path.iterdir()) == [".out.zarr.work", "sample.npz"]


def test_each_stage_logs_its_time_and_throughput():
    stream = io.StringIO()
    reporter = scheduler.Reporter(quiet=False, stream=stream)
    map_fn = scheduler._mapper("sync", reporter, local=True)
    assert map_fn(abs, []) == []  # an empty stage still reports
    out = map_fn(lambda span: span[1] - span[0], [(0, 10), (10, 25)], stage="Gram matrix (pass 1)", vertices=25)
    assert out == [10, 15]
    lines = stream.getvalue().splitlines()
    assert len(lines) == 2 and lines[1].startswith("coddyac: Gram matrix (pass 1): 2 tasks in ")
    assert lines[1].endswith(" M vertices/s")
    quiet = io.StringIO()
    scheduler._mapper("sync", scheduler.Reporter(quiet=True, stream=quiet), local=True)(abs, [1])
    assert quiet.getvalue() == ""
