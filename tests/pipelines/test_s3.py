"""fsspec URLs against an S3-compatible server this test starts on loopback (moto)."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from coddyac_batch.sample import sample_animation
from coddyac_batch.settings import Settings
from pipelines.compress import compress
from pipelines.decompress import decompress
from pipelines.ingest import ingest

moto_server = pytest.importorskip("moto.server", reason="moto[server] is a test dependency (make install)")
pytest.importorskip("s3fs", reason="s3fs is a test dependency")

SETTINGS = Settings(target_kg=1.0, chunk_vertices=300, patch_vertices=700)


@pytest.fixture(scope="module")
def s3():
    server = moto_server.ThreadedMotoServer(ip_address="127.0.0.1", port=0)
    server.start()
    host, port = server.get_host_and_port()
    options = {"key": "testing", "secret": "testing", "endpoint_url": f"http://{host}:{port}"}
    import fsspec
    fs = fsspec.filesystem("s3", **options)
    fs.call_s3("create_bucket", Bucket="coddyac")
    yield options
    server.stop()


def archive_bytes(path: Path) -> dict:
    return {str(p.relative_to(path)): p.read_bytes() for p in sorted(path.rglob("*")) if p.is_file()}


def test_store_and_archive_on_s3_match_the_local_run(s3, tmp_path):
    v, f = sample_animation(8)
    npz = tmp_path / "sample.npz"
    np.savez(npz, vertices=v, faces=f)
    ingest(npz, "s3://coddyac/sample-store.zarr", chunk_vertices=300, storage_options=s3)
    info = compress("s3://coddyac/sample-store.zarr", "s3://coddyac/sample.zarr", SETTINGS, storage_options=s3)
    assert info["kg"] <= 1.0 and info["path"] == "s3://coddyac/sample.zarr"
    compress(npz, tmp_path / "local.zarr", SETTINGS)
    import fsspec
    fs = fsspec.filesystem("s3", **s3)
    fs.get("coddyac/sample.zarr", str(tmp_path / "fetched.zarr"), recursive=True)
    assert archive_bytes(tmp_path / "fetched.zarr") == archive_bytes(tmp_path / "local.zarr")
    decompress("s3://coddyac/sample.zarr", tmp_path / "back.npz", storage_options=s3)
    with np.load(tmp_path / "back.npz") as d:
        assert d["vertices"].shape == v.shape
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
    again = run("compress", npz, "s3://coddyac/cli.zarr", "--quiet", *options)
    assert again.returncode == 2 and "exists" in again.stderr
    missing = run("inspect", "s3://coddyac/none.zarr", *options)
    assert missing.returncode == 2 and "none.zarr" in missing.stderr


def test_file_urls_work_like_paths(tmp_path):
    v, f = sample_animation(6)
    npz = tmp_path / "s.npz"
    np.savez(npz, vertices=v, faces=f)
    url = (tmp_path / "nested" / "a.zarr").as_uri()
    compress(npz, url, SETTINGS)
    compress(npz, tmp_path / "b.zarr", SETTINGS)
    assert archive_bytes(tmp_path / "nested" / "a.zarr") == archive_bytes(tmp_path / "b.zarr")
    decompress(url, tmp_path / "back.npz")
    assert (tmp_path / "back.npz").is_file()
