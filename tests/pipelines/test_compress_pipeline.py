"""The dask jobs: same bytes as the in-memory path, whatever the scheduler or worker count."""

from pathlib import Path

import numpy as np
import pytest

from coddyac_batch import decoder
from coddyac_batch.api import compress_file
from coddyac_batch.archive import read_archive
from coddyac_batch.errors import OutputExistsError
from coddyac_batch.sample import sample_animation
from coddyac_batch.settings import Settings
from coddyac_batch.testing.compare import same_oriented_faces
from coddyac_batch.testing.data import load_dataset
from pipelines.compress import compress
from pipelines.decompress import decompress
from pipelines.ingest import ingest

SETTINGS = Settings(target_kg=1.0, chunk_vertices=300, patch_vertices=700)


def archive_bytes(path: Path) -> dict:
    return {str(p.relative_to(path)): p.read_bytes() for p in sorted(path.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def sample_npz(tmp_path_factory):
    path = tmp_path_factory.mktemp("pipe") / "sample.npz"
    v, f = sample_animation(12)
    np.savez(path, vertices=v, faces=f)
    return path


def test_out_of_core_equals_in_memory_and_threads_do_not_matter(sample_npz, tmp_path):
    compress_file(sample_npz, tmp_path / "memory.zarr", SETTINGS)
    store = tmp_path / "sample-store.zarr"
    ingest(sample_npz, store, chunk_vertices=300)
    compress(store, tmp_path / "one.zarr", SETTINGS, workers=1)
    compress(store, tmp_path / "two.zarr", SETTINGS, workers=2)
    reference = archive_bytes(tmp_path / "memory.zarr")
    assert archive_bytes(tmp_path / "one.zarr") == reference
    assert archive_bytes(tmp_path / "two.zarr") == reference


def test_a_distributed_cluster_gives_the_same_bytes(sample_npz, tmp_path):
    distributed = pytest.importorskip("distributed")
    compress_file(sample_npz, tmp_path / "memory.zarr", SETTINGS)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None) as cluster:
        compress(sample_npz, tmp_path / "cluster.zarr", SETTINGS, address=cluster.scheduler_address)
    assert archive_bytes(tmp_path / "cluster.zarr") == archive_bytes(tmp_path / "memory.zarr")


@pytest.mark.parametrize("suffix", [".npz", ".pc2", ".mdd", ".zarr", "_frames"])
def test_decompress_writes_every_output_kind(sample_npz, tmp_path, suffix):
    archive = tmp_path / "a.zarr"
    compress(sample_npz, archive, SETTINGS)
    expected, faces = decoder.decode(read_archive(archive))
    out = tmp_path / f"out{suffix}"
    decompress(archive, out)
    from coddyac_batch.io import open_source
    if suffix in (".pc2", ".mdd"):
        source = open_source(out, faces=_faces_mesh(tmp_path, expected, faces))
    else:
        source = open_source(out)
    with source:
        got = source.read(0, source.n_vertices)
        assert same_oriented_faces(source.faces, faces)
    assert np.allclose(got, expected, rtol=0, atol=1e-6 * float(np.abs(expected).max()))


def _faces_mesh(tmp_path, vertices, faces):
    import trimesh
    path = tmp_path / "faces.ply"
    trimesh.Trimesh(vertices[0], faces, process=False).export(path)
    return path


def test_decompress_a_frame_range_and_refuse_existing(sample_npz, tmp_path):
    archive = tmp_path / "a.zarr"
    compress(sample_npz, archive, SETTINGS)
    every, _ = decoder.decode(read_archive(archive))
    decompress(archive, tmp_path / "part.npz", frames=(2, 7))
    with np.load(tmp_path / "part.npz") as d:
        assert np.allclose(d["vertices"], every[2:7], rtol=0, atol=1e-6 * float(np.abs(every).max()))
    with pytest.raises(OutputExistsError):
        decompress(archive, tmp_path / "part.npz")


def test_real_data_through_a_store_in_small_chunks(tmp_path):
    vertices, faces = load_dataset("horse_gallop", frames=20)
    npz = tmp_path / "horse.npz"
    np.savez(npz, vertices=vertices, faces=faces)
    settings = Settings(target_kg=0.5, chunk_vertices=512, patch_vertices=2048)
    compress_file(npz, tmp_path / "memory.zarr", settings)
    ingest(npz, tmp_path / "horse-store.zarr", chunk_vertices=512)
    info = compress(tmp_path / "horse-store.zarr", tmp_path / "store.zarr", settings, workers=2)
    assert archive_bytes(tmp_path / "store.zarr") == archive_bytes(tmp_path / "memory.zarr")
    assert info["kg"] <= 0.5 and info["patches"] == 5
