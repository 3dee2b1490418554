"""A cluster job that cannot fit its workers fails in one line instead of hanging, and what a
task is sent does not grow with the mesh (issue 25)."""

import json
import pickle
import subprocess
import sys
import time
from pathlib import Path

import dask
import distributed
import numpy as np
import pytest

from coddyac_batch.codec.encoder import job_footprint
from coddyac_batch.codec.footprint import WORKER_AT_REST, largest_task
from coddyac_batch.codec.settings import Settings
from coddyac_batch.errors import WorkerMemoryError
from coddyac_batch.io import mesh as mesh_io
from coddyac_batch.io import open_source
from coddyac_batch.io.pc2 import PC2Writer
from coddyac_batch.testing.compare import archive_bytes
from coddyac_batch.testing.sample import sample_animation
from pipelines import scheduler
from pipelines.compress import compress

COMMAND = Path(sys.executable).parent / "coddyac"


@pytest.fixture(scope="module")
def point_cache(tmp_path_factory):
    """The sample as a PC2 file and a plain OBJ of its faces."""
    root = tmp_path_factory.mktemp("cache")
    vertices, faces = sample_animation(12)
    with PC2Writer(root / "sample.pc2", len(vertices), vertices.shape[1], overwrite=True) as sink:
        sink.write(0, len(vertices), vertices)
    with open(root / "faces.obj", "w") as fh:
        np.savetxt(fh, vertices[0], fmt="v %.6f %.6f %.6f")
        np.savetxt(fh, faces + 1, fmt="f %d %d %d")
    return root / "sample.pc2", root / "faces.obj"


def test_a_worker_too_small_for_one_patch_is_refused_in_one_line(point_cache, tmp_path):
    cache, faces = point_cache
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False, protocol="tcp", host="127.0.0.1",
                                  memory_limit="300MB", dashboard_address=None) as cluster:
        proc = subprocess.run([str(COMMAND), "compress", str(cache), str(tmp_path / "out.zarr"), "--faces", str(faces),
                               "--scheduler", cluster.scheduler_address], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    # It names the task's size, the memory it needs, and the worker's limit (300 MB = 286 MiB).
    assert "a patch of" in lines[0] and "vertices" in lines[0] and "needs about" in lines[0], lines[0]
    assert "memory limit is 286 MB" in lines[0], lines[0]
    assert not (tmp_path / "out.zarr").exists()


def test_every_worker_paused_stops_the_job_instead_of_hanging(monkeypatch):
    monkeypatch.setattr(scheduler, "STALL_SECONDS", 1.0)
    monkeypatch.setattr(scheduler, "WATCH_SECONDS", 0.2)
    # A worker pausing at 1 % of its limit is paused from its first look at its memory.
    with dask.config.set({"distributed.worker.memory.pause": 0.01}), \
            distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False, protocol="tcp",
                                     host="127.0.0.1", memory_limit="3GB", dashboard_address=None) as cluster, \
            scheduler.dask_map(cluster.scheduler_address) as map_fn:
        for _ in range(200):
            if all(w.status.name == "paused" for w in cluster.scheduler.workers.values()):
                break
            time.sleep(0.05)
        else:
            pytest.fail("the worker did not pause")
        with pytest.raises(WorkerMemoryError, match="every worker \\(1\\) stayed paused at its memory limit"):
            map_fn(abs, [-1, -2], stage="a test stage")


def test_the_footprint_is_the_largest_task():
    settings = Settings()
    small = largest_task(settings, 10_000, 20, cut_on_worker=False)
    assert small.what.startswith("a patch of 10,000 vertices") and small.bytes > WORKER_AT_REST
    # More frames make a chunk task the largest; a cut on a worker of a huge mesh, the cut.
    assert largest_task(settings, 10_000_000, 2000, False).what == \
        f"a chunk of 8,192 vertices x {settings.segment_frames} frames"
    assert largest_task(settings, 50_000_000, 20, True).what.startswith("the cut of the mesh's 50,000,000")
    assert largest_task(settings, 50_000_000, 20, False).what.startswith("a patch of 65,536")
    bigger = largest_task(Settings(patch_vertices=1 << 20), 10_000_000, 20, False)
    assert bigger.task_bytes > largest_task(settings, 10_000_000, 20, False).task_bytes


def test_a_pickled_source_leaves_its_faces_behind_but_a_faces_file_travels(point_cache, monkeypatch):
    cache, faces = point_cache
    with open_source(cache, faces=faces) as source:
        shipped = pickle.loads(pickle.dumps(source))
        assert shipped.n_faces == source.n_faces and len(shipped.faces) == source.n_faces
        assert np.array_equal(shipped.read(0, 5), source.read(0, 5))
        with pytest.raises(RuntimeError, match="sample.pc2: the faces stay with the driver"):
            np.asarray(shipped.faces)
        assert job_footprint(source, Settings()).what.startswith("a patch of")
    monkeypatch.setattr(mesh_io, "SPOOL_FACES_BYTES", 0)
    with open_source(cache, faces=faces) as source:
        assert hasattr(source.faces, "blocks"), "spooled to disk"
        shipped = pickle.loads(pickle.dumps(source))
        assert np.array_equal(np.asarray(shipped.faces), np.asarray(source.faces))
        # Coded as standalone patches, the cut would run on a worker.
        assert job_footprint(source, Settings(patch_meshes_from=1)).what.startswith("the cut of the mesh's")


def test_standalone_patches_cut_on_a_cluster_give_the_local_bytes(point_cache, tmp_path, monkeypatch):
    cache, faces = point_cache
    monkeypatch.setattr(mesh_io, "SPOOL_FACES_BYTES", 0)  # the faces on disk: the cut is a task
    settings = Settings(target_kg=1.0, read_vertices=300, patch_vertices=700, patch_meshes_from=1)
    compress(cache, tmp_path / "local.zarr", settings, faces=faces, workers=1)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        compress(cache, tmp_path / "cluster.zarr", settings, faces=faces, address=cluster.scheduler_address)
        prefix = cluster.scheduler.task_prefixes.get("split_task")
        assert prefix is not None and sum(prefix.all_durations.values()) > 0, "the cut ran on a worker"
    reference = archive_bytes(tmp_path / "local.zarr")
    assert json.loads(reference["zarr.json"])["attributes"]["coddyac"]["format_version"] == 11
    assert archive_bytes(tmp_path / "cluster.zarr") == reference
