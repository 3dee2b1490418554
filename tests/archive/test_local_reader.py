"""Local archives read as files (archive/local.py): the same contents as through zarr for every
golden archive, zarr not imported by inspect, and anything unusual left to zarr."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from coddyac_batch.api import inspect_archive
from coddyac_batch.archive import read_archive, reader
from coddyac_batch.archive.local import LocalArray, open_local_group
from coddyac_batch.codec import decoder

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures"
GOLDEN = sorted(FIXTURES.glob("v*/*.zarr"))


@pytest.fixture
def through_zarr(monkeypatch):
    """Every local archive opened by zarr, as before the local reader."""
    monkeypatch.setattr(reader, "open_local_group", lambda root: None)


def _contents(path):
    contents = read_archive(path)
    patches = None if contents.patches is None else [contents.patches[p] for p in range(len(contents.patches))]
    return contents, patches


@pytest.mark.parametrize("path", GOLDEN, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_every_golden_archive_reads_the_same_as_through_zarr(path, monkeypatch):
    assert open_local_group(path) is not None, "the writer's layout is read as files"
    local, local_patches = _contents(path)
    local_inspect = inspect_archive(path)
    monkeypatch.setattr(reader, "open_local_group", lambda root: None)
    zarr_read, zarr_patches = _contents(path)
    assert local.header == zarr_read.header and local.streams == zarr_read.streams
    assert local.description == zarr_read.description and local_patches == zarr_patches
    for name in ("basis", "mean"):
        a, b = getattr(local, name), getattr(zarr_read, name)
        assert (a is None and b is None) or (a.dtype == b.dtype and np.array_equal(a, b))
    assert local_inspect == inspect_archive(path)
    vertices, faces = decoder.decode(local)
    expected, expected_faces = decoder.decode(zarr_read)
    assert np.array_equal(vertices, expected) and np.array_equal(faces, expected_faces)


def test_inspect_does_not_import_zarr():
    path = next(p for p in GOLDEN if p.parent.name == "v11")
    code = ("import sys; from coddyac_batch.api import inspect_path; "
            f"info = inspect_path({str(path)!r}); print(info['format_version'], 'zarr' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["11", "False"]


def _array(tmp_path, **changes):
    meta = {"shape": [4], "data_type": "uint8", "zarr_format": 3, "node_type": "array",
            "chunk_grid": {"name": "regular", "configuration": {"chunk_shape": [4]}},
            "chunk_key_encoding": {"name": "default", "configuration": {"separator": "/"}},
            "fill_value": 0, "codecs": [{"name": "bytes"}, {"name": "crc32c"}], "attributes": {},
            "storage_transformers": []}
    meta.update(changes)
    base = tmp_path / "a"
    base.mkdir(exist_ok=True)
    (base / "zarr.json").write_text(json.dumps(meta))
    return base


@pytest.mark.parametrize("changes", [
    {"codecs": [{"name": "bytes", "configuration": {"endian": "big"}}, {"name": "crc32c"}]},
    {"codecs": [{"name": "sharding_indexed"}]},
    {"codecs": [{"name": "bytes"}, {"name": "gzip"}, {"name": "crc32c"}]},
    {"chunk_key_encoding": {"name": "v2"}},
    {"chunk_grid": {"name": "rectilinear"}},
    {"storage_transformers": [{"name": "x"}]},
    {"data_type": "bool"},
    {"zarr_format": 2},
    {"shape": "four"},
])
def test_an_unusual_array_is_left_to_zarr(tmp_path, changes):
    assert LocalArray.of(_array(tmp_path)) is not None
    assert LocalArray.of(_array(tmp_path, **changes)) is None


def test_a_chunk_is_checked_before_it_is_read(tmp_path):
    import crc32c

    base = _array(tmp_path)
    array = LocalArray.of(base)
    assert np.array_equal(array[...], np.zeros(4, np.uint8)), "a missing chunk is the fill value, as in zarr"
    assert array.nchunks_initialized == 0
    (base / "c").mkdir()
    payload = bytes([1, 2, 3, 4])
    (base / "c" / "0").write_bytes(payload + crc32c.crc32c(payload).to_bytes(4, "little"))
    assert array.nchunks_initialized == 1 and array[...].tolist() == [1, 2, 3, 4]
    (base / "c" / "0").write_bytes(payload + b"\0\0\0\0")
    with pytest.raises(ValueError, match="crc32c"):
        array[...]
    (base / "c" / "0").write_bytes(payload[:3] + crc32c.crc32c(payload[:3]).to_bytes(4, "little"))
    with pytest.raises(ValueError, match="3 bytes, not 4"):
        array[...]


def test_a_group_that_is_not_plain_json_is_left_to_zarr(tmp_path):
    (tmp_path / "zarr.json").write_text("{not json")
    assert open_local_group(tmp_path) is None
    (tmp_path / "zarr.json").write_text(json.dumps({"zarr_format": 3, "node_type": "array"}))
    assert open_local_group(tmp_path) is None


def test_patch_rows_read_from_many_threads_at_once_are_the_same_bytes(tmp_path):
    """The patches' chunks are decoded by threads side by side (the decoder's patch tasks): each
    read has its own zstd decompressor (one shared by 16 threads gave "Data corruption detected"
    within 2000 reads of this archive)."""
    from concurrent.futures import ThreadPoolExecutor

    from coddyac_batch.archive import write_archive
    from coddyac_batch.codec import encoder
    from coddyac_batch.codec.settings import Settings
    from coddyac_batch.testing.sample import sample_animation

    vertices, faces = sample_animation(24)[:2]
    write_archive(tmp_path / "a.zarr", encoder.encode(vertices, faces, Settings(patch_vertices=300)).contents)
    patches = read_archive(tmp_path / "a.zarr").patches
    expected = [patches.read(p) for p in range(len(patches))]
    rows = list(range(len(patches))) * 200
    with ThreadPoolExecutor(16) as pool:
        got = list(pool.map(patches.read, rows))
    assert len(patches) >= 8 and got == [expected[p] for p in rows]
