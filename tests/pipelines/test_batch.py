import numpy as np

from coddyac_batch.archive import read_archive
from coddyac_batch.sample import sample_animation
from coddyac_batch.settings import Settings
from pipelines.batch import compress_many, main


def test_batch_compresses_every_input_like_the_library(tmp_path):
    v, f = sample_animation(6)
    inputs = []
    for i in range(3):
        path = tmp_path / f"anim{i}.npz"
        np.savez(path, vertices=v * (1 + i), faces=f)
        inputs.append(str(path))
    results = compress_many(inputs, tmp_path / "out", Settings(target_kg=1.0), scheduler="threads")
    assert [r["path"] for r in results] == [str(tmp_path / "out" / f"anim{i}.zarr") for i in range(3)]
    for r in results:
        assert r["kg"] <= 1.0
        read_archive(r["path"])


def test_batch_cli_reports_bad_input_in_one_line(tmp_path, capsys):
    assert main([str(tmp_path / "out"), str(tmp_path / "missing.npz")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "missing.npz" in err[0]
