import numpy as np

from coddyac_batch.api import inspect_archive
from coddyac_batch.archive import write_archive
from coddyac_batch.codec import encoder
from coddyac_batch.codec.settings import Settings
from coddyac_batch.testing.compare import archive_bytes
from coddyac_batch.testing.sample import sample_animation
from pipelines.batch import compress_many, main
from pipelines.ingest import ingest


def test_batch_compresses_every_input_like_the_library(tmp_path):
    v, f = sample_animation(6)
    settings = Settings(target_kg=1.0)
    inputs = []
    for i in range(3):
        path = tmp_path / f"anim{i}.npz"
        np.savez(path, vertices=v * (1 + i), faces=f)
        inputs.append(str(path))
    results = compress_many(inputs, tmp_path / "out", settings, workers=2)
    assert [r["path"] for r in results] == [str(tmp_path / "out" / f"anim{i}.zarr") for i in range(3)]
    for i, r in enumerate(results):
        # The library's own compress of the same input, with the same settings.
        reference = tmp_path / f"library{i}.zarr"
        write_archive(reference, encoder.encode(v * (1 + i), f, settings).contents)
        assert archive_bytes(r["path"]) == archive_bytes(reference), f"input {i}"
        assert r == dict(inspect_archive(reference), path=r["path"])
        assert r["kg"] <= 1.0


def test_batch_reads_what_compress_reads_and_resumes_like_it(tmp_path):
    v, f = sample_animation(6)
    np.savez(tmp_path / "anim.npz", vertices=v, faces=f)
    ingest(tmp_path / "anim.npz", tmp_path / "anim-store.zarr", chunk_vertices=100)
    settings = Settings(target_kg=1.0)
    [from_store] = compress_many([tmp_path / "anim-store.zarr"], tmp_path / "out", settings)
    [from_npz] = compress_many([tmp_path / "anim.npz"], tmp_path / "npz", settings)
    assert archive_bytes(from_store["path"]) == archive_bytes(from_npz["path"])


def test_batch_cli_reports_bad_input_in_one_line(tmp_path, capsys):
    assert main([str(tmp_path / "out"), str(tmp_path / "missing.npz")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "missing.npz" in err[0]
