"""``coddyac ingest --chunk-frames``, through the installed ``coddyac`` console script: a store
version 2 (docs/format/store.md) that reads back exactly and compresses like any input."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import zarr

from coddyac_batch.testing.sample import sample_animation

COMMAND = Path(sys.executable).parent / "coddyac"


def run(*args):
    return subprocess.run([str(COMMAND), *map(str, args)], capture_output=True, text=True,
                          timeout=600)


def test_ingest_chunk_frames_writes_a_store_version_2(tmp_path):
    v, f = sample_animation(20)
    np.savez(tmp_path / "anim.npz", vertices=v, faces=f)
    store = tmp_path / "anim.zarr"
    proc = run("ingest", tmp_path / "anim.npz", store, "--chunk-vertices", "1000",
               "--chunk-frames", "8")
    assert proc.returncode == 0, proc.stderr
    assert "in chunks of 1000 vertices x 8 frames" in proc.stdout
    header = zarr.open_group(str(store), mode="r").attrs["coddyac_store"]
    assert (header["version"], header["chunk_frames"], header["chunk_vertices"]) == (2, 8, 1000)
    files = sorted(str(p.relative_to(store / "vertices" / "c"))
                   for p in (store / "vertices" / "c").rglob("*") if p.is_file())
    assert files == sorted(f"{j}/{k}/0" for j in range(3) for k in range(3))  # 20/8 x 2770/1000
    back = zarr.open_array(str(store), path="vertices", mode="r")[...]
    np.testing.assert_array_equal(back.view(np.uint32), v.view(np.uint32))
    info = json.loads(run("inspect", store, "--json").stdout)
    assert info["kind"] == "trajectory store" and info["frames"] == 20
    assert run("compress", store, tmp_path / "a.zarr", "--quiet").returncode == 0

    # Without the option a short sequence is a store version 1, every frame in one chunk.
    proc = run("ingest", tmp_path / "anim.npz", tmp_path / "one.zarr")
    assert proc.returncode == 0, proc.stderr
    assert "x 20 frames" in proc.stdout
    assert zarr.open_group(str(tmp_path / "one.zarr"), mode="r").attrs["coddyac_store"]["version"] == 1

    bad = run("ingest", tmp_path / "anim.npz", tmp_path / "bad.zarr", "--chunk-frames", "0")
    assert bad.returncode == 2 and "--chunk-frames" in bad.stderr
    assert not (tmp_path / "bad.zarr").exists()
    assert "--chunk-frames N" in run("ingest", "--help").stdout
