"""The dask jobs: same bytes as the in-memory path, whatever the scheduler or worker count."""

import subprocess
import sys
from pathlib import Path

import distributed
import numpy as np
import pytest

from coddyac_batch.archive import read_archive
from coddyac_batch.codec import decoder
from coddyac_batch.codec.settings import Settings
from coddyac_batch.errors import OutputExistsError
from coddyac_batch.io import open_source
from coddyac_batch.testing.compare import archive_bytes, same_oriented_faces
from coddyac_batch.testing.sample import sample_animation
from pipelines.compress import compress
from pipelines.decompress import decompress
from pipelines.ingest import ingest
from tests.shared_data import load_dataset

SETTINGS = Settings(target_kg=1.0, read_vertices=300, patch_vertices=700)
COMMAND = Path(sys.executable).parent / "coddyac"


def run(*args):
    proc = subprocess.run([str(COMMAND), *map(str, args)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    return proc


@pytest.fixture(scope="module")
def sample_npz(tmp_path_factory):
    path = tmp_path_factory.mktemp("pipe") / "sample.npz"
    v, f = sample_animation(12)
    np.savez(path, vertices=v, faces=f)
    return path


@pytest.fixture(scope="module")
def archive(sample_npz):
    """The sample compressed with SETTINGS (4 patches)."""
    out = sample_npz.parent / "sample.zarr"
    compress(sample_npz, out, SETTINGS)
    return out


@pytest.fixture(scope="module")
def cluster():
    """A real dask.distributed cluster: two worker processes of one thread each."""
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as local:
        yield local


def cluster_seconds(cluster, task: str) -> float:
    """Time the cluster's workers have spent running tasks of the function ``task`` so far."""
    prefix = cluster.scheduler.task_prefixes.get(task)
    return sum(prefix.all_durations.values()) if prefix is not None else 0.0


def output_bytes(path: Path) -> dict:
    """A file's bytes, or every file of a directory output."""
    return archive_bytes(path) if path.is_dir() else {"": path.read_bytes()}


def test_out_of_core_equals_in_memory_and_threads_do_not_matter(sample_npz, tmp_path):
    compress(sample_npz, tmp_path / "memory.zarr", SETTINGS, workers=1)  # an in-memory source
    store = tmp_path / "sample-store.zarr"
    ingest(sample_npz, store, chunk_vertices=300)
    compress(store, tmp_path / "one.zarr", SETTINGS, workers=1)
    compress(store, tmp_path / "two.zarr", SETTINGS, workers=2)
    reference = archive_bytes(tmp_path / "memory.zarr")
    assert archive_bytes(tmp_path / "one.zarr") == reference
    assert archive_bytes(tmp_path / "two.zarr") == reference


def test_a_distributed_cluster_gives_the_same_bytes(cluster, sample_npz, archive, tmp_path):
    before = cluster_seconds(cluster, "blob_task")
    compress(sample_npz, tmp_path / "cluster.zarr", SETTINGS, address=cluster.scheduler_address)
    assert cluster_seconds(cluster, "blob_task") > before, "the patches are coded on the cluster"
    assert archive_bytes(tmp_path / "cluster.zarr") == archive_bytes(archive)


def test_a_store_compressed_on_a_cluster_gives_the_same_bytes(cluster, sample_npz, archive, tmp_path):
    store = tmp_path / "sample-store.zarr"
    run("ingest", sample_npz, store, "--chunk-vertices", 300)
    compress(store, tmp_path / "one.zarr", SETTINGS, workers=1)
    before = cluster_seconds(cluster, "gram_pass")
    compress(store, tmp_path / "cluster.zarr", SETTINGS, address=cluster.scheduler_address)
    assert cluster_seconds(cluster, "gram_pass") > before, "the workers read the store"
    assert archive_bytes(tmp_path / "one.zarr") == archive_bytes(archive)
    assert archive_bytes(tmp_path / "cluster.zarr") == archive_bytes(archive)


# A trajectory store and a point cache are written by vertex blocks from a scratch the patch
# tasks fill; an npz by blocks of frames from every vertex's coefficients.
@pytest.mark.parametrize("suffix, task", [(".zarr", "patch_to_scratch_task"), (".pc2", "patch_to_scratch_task"),
                                          (".mdd", "patch_to_scratch_task"), (".npz", "patch_task")])
def test_decompress_on_a_cluster_or_two_workers_gives_the_same_bytes(cluster, archive, tmp_path, suffix, task):
    decompress(archive, tmp_path / f"one{suffix}", workers=1)
    decompress(archive, tmp_path / f"two{suffix}", workers=2)
    before = cluster_seconds(cluster, task)
    run("decompress", archive, tmp_path / f"cluster{suffix}", "--scheduler", cluster.scheduler_address, "--quiet")
    assert cluster_seconds(cluster, task) > before, "the patches are decoded on the cluster"
    reference = output_bytes(tmp_path / f"one{suffix}")
    assert output_bytes(tmp_path / f"two{suffix}") == reference
    assert output_bytes(tmp_path / f"cluster{suffix}") == reference


def read_output(path: Path, tmp_path, vertices, faces):
    """(vertices, faces) read back from a decompressed output (a point cache with a faces mesh
    made from ``vertices[0]`` and ``faces``)."""
    mesh = None
    if path.suffix in (".pc2", ".mdd"):
        import trimesh
        mesh = tmp_path / "faces.ply"
        trimesh.Trimesh(vertices[0], faces, process=False).export(mesh)
    with open_source(path, faces=mesh) as source:
        return source.read(0, source.n_vertices), source.faces


OUTPUT_KINDS = [".npz", ".pc2", ".mdd", ".zarr", "_frames"]


@pytest.mark.parametrize("suffix", OUTPUT_KINDS)
def test_decompress_writes_every_output_kind(archive, tmp_path, suffix):
    expected, faces = decoder.decode(read_archive(archive))
    out = tmp_path / f"out{suffix}"
    decompress(archive, out)
    got, back = read_output(out, tmp_path, expected, faces)
    assert same_oriented_faces(back, faces)
    assert np.allclose(got, expected, rtol=0, atol=1e-6 * float(np.abs(expected).max()))


@pytest.mark.parametrize("suffix", OUTPUT_KINDS)
def test_decompress_a_frame_range_into_every_output_kind(archive, tmp_path, suffix):
    every, faces = decoder.decode(read_archive(archive))
    out = tmp_path / f"part{suffix}"
    decompress(archive, out, frames=(2, 7))
    got, back = read_output(out, tmp_path, every[2:7], faces)
    assert got.shape == (5,) + every.shape[1:]
    assert same_oriented_faces(back, faces)
    assert np.allclose(got, every[2:7], rtol=0, atol=1e-6 * float(np.abs(every).max()))


def test_decompress_refuses_an_existing_output(archive, tmp_path):
    decompress(archive, tmp_path / "part.npz", frames=(2, 7))
    with pytest.raises(OutputExistsError):
        decompress(archive, tmp_path / "part.npz")


def test_real_data_through_a_store_in_small_chunks(tmp_path):
    vertices, faces = load_dataset("horse_gallop", frames=20)
    npz = tmp_path / "horse.npz"
    np.savez(npz, vertices=vertices, faces=faces)
    settings = Settings(target_kg=0.5, read_vertices=512, patch_vertices=2048)
    compress(npz, tmp_path / "memory.zarr", settings, workers=1)  # an in-memory source
    ingest(npz, tmp_path / "horse-store.zarr", chunk_vertices=512)
    info = compress(tmp_path / "horse-store.zarr", tmp_path / "store.zarr", settings, workers=2)
    assert archive_bytes(tmp_path / "store.zarr") == archive_bytes(tmp_path / "memory.zarr")
    # at least the patches of 2048 vertices asked for (more where regions get bases of their own)
    assert info["kg"] <= 0.5 and info["patches"] >= 5 and info["chunk_vertices"] <= 2048
