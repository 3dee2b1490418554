"""fsspec URLs against an S3-compatible server this test starts on loopback (moto)."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import fsspec
import numpy as np
import pytest

# Test dependencies (the 'test' extra make installs): a broken install fails, it does not skip.
import s3fs  # noqa: F401  (fsspec's "s3" protocol)
from moto.server import ThreadedMotoServer

from coddyac_batch import metrics
from coddyac_batch.archive import read_archive
from coddyac_batch.codec import decoder
from coddyac_batch.codec.settings import Settings
from coddyac_batch.testing.compare import archive_bytes
from coddyac_batch.testing.sample import sample_animation
from pipelines.compress import compress
from pipelines.decompress import decompress
from pipelines.ingest import ingest

SETTINGS = Settings(target_kg=1.0, read_vertices=300, patch_vertices=700)


@pytest.fixture(scope="module")
def s3():
    server = ThreadedMotoServer(ip_address="127.0.0.1", port=0)
    server.start()
    host, port = server.get_host_and_port()
    options = {"key": "testing", "secret": "testing", "endpoint_url": f"http://{host}:{port}"}
    fs = fsspec.filesystem("s3", **options)
    fs.call_s3("create_bucket", Bucket="coddyac")
    yield options
    server.stop()


def assert_decoded(npz, local_archive, original, info, target=SETTINGS.target_kg):
    """The decompressed ``npz`` holds what a local decode of the same archive gives, and its error
    against the input is the one the archive records (KG within the target)."""
    expected, _ = decoder.decode(read_archive(local_archive))
    with np.load(npz) as d:
        got = d["vertices"]
    assert got.shape == original.shape
    assert np.allclose(got, expected, rtol=0, atol=1e-6 * float(np.abs(expected).max()))
    measured = metrics.error_report(original, got)
    for key in ("kg", "mse", "max_error"):
        assert measured[key] == pytest.approx(info[key], rel=1e-4), key
    assert measured["kg"] <= target


def test_store_and_archive_on_s3_match_the_local_run(s3, tmp_path):
    v, f = sample_animation(8)
    npz = tmp_path / "sample.npz"
    np.savez(npz, vertices=v, faces=f)
    ingest(npz, "s3://coddyac/sample-store.zarr", chunk_vertices=300, storage_options=s3)
    info = compress("s3://coddyac/sample-store.zarr", "s3://coddyac/sample.zarr", SETTINGS, storage_options=s3)
    assert info["kg"] <= 1.0 and info["path"] == "s3://coddyac/sample.zarr"
    compress(npz, tmp_path / "local.zarr", SETTINGS)
    fs = fsspec.filesystem("s3", **s3)
    fs.get("coddyac/sample.zarr", str(tmp_path / "fetched.zarr"), recursive=True)
    assert archive_bytes(tmp_path / "fetched.zarr") == archive_bytes(tmp_path / "local.zarr")
    decompress("s3://coddyac/sample.zarr", tmp_path / "back.npz", storage_options=s3)
    assert_decoded(tmp_path / "back.npz", tmp_path / "local.zarr", v, info)
    # An existing remote archive is refused, or replaced whole (nothing of the old one left).
    from coddyac_batch.errors import OutputExistsError
    with pytest.raises(OutputExistsError):
        compress(npz, "s3://coddyac/sample.zarr", SETTINGS, storage_options=s3)
    fs.pipe("coddyac/sample.zarr/stale-object", b"left by an older archive")
    compress(npz, "s3://coddyac/sample.zarr", SETTINGS, overwrite=True, storage_options=s3)
    shutil.rmtree(tmp_path / "fetched.zarr")
    fs.get("coddyac/sample.zarr", str(tmp_path / "fetched.zarr"), recursive=True)
    assert archive_bytes(tmp_path / "fetched.zarr") == archive_bytes(tmp_path / "local.zarr")


def test_cli_with_storage_options(s3, tmp_path):
    v, f = sample_animation(6)
    npz = tmp_path / "s.npz"
    np.savez(npz, vertices=v, faces=f)
    command = Path(sys.executable).parent / "coddyac"
    options = [arg for key, value in s3.items() for arg in ("--storage-option", f"{key}={value}")]
    run = lambda *a: subprocess.run([str(command), *map(str, a)], capture_output=True, text=True, timeout=600)  # noqa: E731
    out = run("compress", npz, "s3://coddyac/cli.zarr", "--quiet", *options)
    assert out.returncode == 0, out.stderr
    info = json.loads(run("inspect", "s3://coddyac/cli.zarr", "--json", *options).stdout)
    assert info["vertices"] == v.shape[1]
    back = run("decompress", "s3://coddyac/cli.zarr", tmp_path / "back.npz", "--quiet", *options)
    assert back.returncode == 0, back.stderr
    fsspec.filesystem("s3", **s3).get("coddyac/cli.zarr", str(tmp_path / "fetched.zarr"), recursive=True)
    assert_decoded(tmp_path / "back.npz", tmp_path / "fetched.zarr", v, info, target=0.5)  # the CLI's default
    again = run("compress", npz, "s3://coddyac/cli.zarr", "--quiet", *options)
    assert again.returncode == 2 and "exists" in again.stderr
    missing = run("inspect", "s3://coddyac/none.zarr", *options)
    assert missing.returncode == 2 and "none.zarr" in missing.stderr


def test_file_urls_work_like_paths(tmp_path):
    v, f = sample_animation(6)
    npz = tmp_path / "s.npz"
    np.savez(npz, vertices=v, faces=f)
    url = (tmp_path / "nested" / "a.zarr").as_uri()
    info = compress(npz, url, SETTINGS)
    compress(npz, tmp_path / "b.zarr", SETTINGS)
    assert archive_bytes(tmp_path / "nested" / "a.zarr") == archive_bytes(tmp_path / "b.zarr")
    decompress(url, tmp_path / "back.npz")
    assert_decoded(tmp_path / "back.npz", tmp_path / "b.zarr", v, info)
