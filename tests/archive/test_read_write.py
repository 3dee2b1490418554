import json
import os

import numpy as np
import pytest

from coddyac_batch.archive import BASE_VERSION, ArchiveContents, read_archive, stored_bits, write_archive
from coddyac_batch.errors import (
    CorruptArchiveError,
    FormatError,
    IncompleteArchiveError,
    OutputExistsError,
    UnsupportedVersionError,
)


def _contents():
    header = {"profile": "default", "frames": 2, "vertices": 3, "triangles": 1, "basis_size": 2,
              "cells": [[1, 2, 0.5]], "basis_codec": "float32", "predictor": "multi-parallelogram",
              "mean": True, "chunk_vertices": 32768, "patches": 1,
              "error": {"kg": 0.1, "mse": 0.01, "max_error": 0.2}}
    # One patch blob: header varints (3 owned, 0 ghosts, residual stream length 10), the residuals.
    blob = bytes([3, 0, 10]) + b"\xff" * 10
    streams = {"connectivity": b"\x01\x02\x03", "order": b"\x00", "patch_index": bytes([len(blob)])}
    basis = np.arange(12, dtype=np.float32).reshape(6, 2)
    return ArchiveContents(header=header, streams=streams, basis=basis, mean=np.ones(6, np.float32),
                           patches=[blob])


def test_round_trip_and_sizes(tmp_path):
    path = write_archive(tmp_path / "a.zarr", _contents())
    back = read_archive(path)
    assert back.streams == _contents().streams
    assert back.patches[0] == _contents().patches[0]
    assert np.array_equal(back.basis, _contents().basis)
    assert back.header["format_version"] == BASE_VERSION == 7
    bits = stored_bits(path)
    total = sum(p.stat().st_size for p in path.rglob("*") if p.is_file())
    assert bits["total"] == 8 * total
    assert bits["residuals"] == 80 and bits["connectivity"] == 24 and bits["order"] == 8
    assert bits["basis"] == 12 * 4 * 8
    assert sum(bits[k] for k in ("basis", "mean", "residuals", "connectivity", "order", "other")) == bits["total"]
    # plain zarr sees the arrays and the header
    import zarr
    g = zarr.open_group(str(path), mode="r")
    assert set(g.array_keys()) == {"streams", "basis", "mean", "patches"}
    assert g["patches"][0, :len(_contents().patches[0])].tobytes() == _contents().patches[0]
    assert g.attrs["coddyac"]["format_version"] == BASE_VERSION


def test_existing_output_is_refused_and_no_temp_is_left(tmp_path):
    path = write_archive(tmp_path / "a.zarr", _contents())
    with pytest.raises(OutputExistsError):
        write_archive(path, _contents())
    write_archive(path, _contents(), overwrite=True)
    assert sorted(os.listdir(tmp_path)) == ["a.zarr"]


def _flip(path, offset):
    data = bytearray(path.read_bytes())
    data[offset % len(data)] ^= 0x10
    path.write_bytes(bytes(data))


def test_corrupt_chunk_names_the_array(tmp_path):
    path = write_archive(tmp_path / "a.zarr", _contents())
    _flip(path / "streams" / "c" / "0", 2)
    with pytest.raises(CorruptArchiveError, match="streams"):
        read_archive(path)


def test_missing_chunk_or_array_is_incomplete(tmp_path):
    path = write_archive(tmp_path / "a.zarr", _contents())
    os.remove(path / "basis" / "c" / "0" / "0")
    with pytest.raises(IncompleteArchiveError, match="basis"):
        read_archive(path)
    path = write_archive(tmp_path / "b.zarr", _contents())
    import shutil
    shutil.rmtree(path / "mean")
    with pytest.raises(IncompleteArchiveError, match="mean"):
        read_archive(path)


def test_missing_or_corrupt_patch_is_named(tmp_path):
    path = write_archive(tmp_path / "a.zarr", _contents())
    _flip(path / "patches" / "c" / "0" / "0", 5)
    with pytest.raises(CorruptArchiveError, match="patch 0"):
        read_archive(path).patches.read(0)
    path = write_archive(tmp_path / "b.zarr", _contents())
    os.remove(path / "patches" / "c" / "0" / "0")
    with pytest.raises(IncompleteArchiveError, match="patch 0"):
        read_archive(path)
    import shutil
    shutil.rmtree(path / "patches")
    with pytest.raises(IncompleteArchiveError, match="patches"):
        read_archive(path)


def _big_blob_archive(tmp_path, name="big.zarr"):
    """An archive whose second patch spans three chunks of the 'patches' array."""
    from coddyac_batch.archive.format import PATCH_CHUNK_BYTES
    contents = _contents()
    big = np.random.default_rng(5).integers(0, 256, 2 * PATCH_CHUNK_BYTES + 777, dtype=np.uint8).tobytes()
    from coddyac_batch.common.varint import put_varint
    contents.patches = [contents.patches[0], big]
    index = bytearray()
    for blob in contents.patches:
        put_varint(index, len(blob))
    contents.streams["patch_index"] = bytes(index)
    contents.header.update(patches=2, cells=[[2, 2, 0.5]])
    return write_archive(tmp_path / name, contents), big


def test_patch_rows_read_as_files_match_zarrs_reading(tmp_path):
    """Local rows are read as chunk files (zarr's per-chunk scheduling costs more than a small
    patch's decoding): the bytes must be zarr's, of one chunk or several, whole or a prefix."""
    import zarr
    path, big = _big_blob_archive(tmp_path)
    patches = read_archive(path).patches
    patches.read(0)
    assert patches._direct is not None
    rows = zarr.open_array(str(path / "patches"), mode="r")
    for p, blob in enumerate((_contents().patches[0], big)):
        assert patches.read(p) == blob == rows[p, :len(blob)].tobytes()
        assert patches.read(p, 5) == blob[:5]


def test_a_bad_chunk_of_a_long_patch_is_named(tmp_path):
    path, _ = _big_blob_archive(tmp_path)
    _flip(path / "patches" / "c" / "1" / "2", 7)
    with pytest.raises(CorruptArchiveError, match="patch 1 .*chunk 1/2"):
        read_archive(path).patches.read(1)
    path, _ = _big_blob_archive(tmp_path, "b.zarr")
    patches = read_archive(path).patches
    os.remove(path / "patches" / "c" / "1" / "1")  # after the archive was opened and checked
    with pytest.raises(IncompleteArchiveError, match="patch 1 is missing"):
        patches.read(1)


def test_patch_rows_of_other_codecs_are_read_through_zarr(tmp_path):
    """An archive rewritten with other codecs (a tool repacking it) still reads, through zarr."""
    import zarr
    path, big = _big_blob_archive(tmp_path)
    rows = zarr.open_array(str(path / "patches"), mode="r")
    data = rows[:, :len(big)]
    lengths = [len(_contents().patches[0]), len(big)]
    zarr.create_array(str(path / "patches"), shape=rows.shape, dtype=np.uint8, chunks=rows.chunks,
                      fill_value=0, compressors=None, overwrite=True)[:, :len(big)] = data
    patches = read_archive(path).patches
    assert patches.read(1) == big and patches.read(0) == data[0, :lengths[0]].tobytes()
    assert patches._direct is None


def test_header_tampering_and_versions(tmp_path):
    path = write_archive(tmp_path / "a.zarr", _contents())
    meta = path / "zarr.json"
    doc = json.loads(meta.read_text())
    doc["attributes"]["coddyac"]["frames"] = 3
    meta.write_text(json.dumps(doc))
    with pytest.raises(CorruptArchiveError, match="checksum"):
        read_archive(path)
    doc["attributes"]["coddyac"]["format_version"] = 99
    meta.write_text(json.dumps(doc))
    with pytest.raises(UnsupportedVersionError, match="99"):
        read_archive(path)
    with pytest.raises(FormatError, match="no such archive"):
        read_archive(tmp_path / "missing.zarr")
    (tmp_path / "empty").mkdir()
    with pytest.raises(FormatError, match="not a coddyac archive"):
        read_archive(tmp_path / "empty")


def test_a_killed_writers_temporary_is_removed_by_the_next_write(tmp_path):
    import subprocess
    import sys
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True).stdout.strip()
    stale = tmp_path / f".a.zarr.{dead}-0123456789ab.tmp"
    (stale / "streams").mkdir(parents=True)
    live = tmp_path / f".a.zarr.{os.getpid()}-ba9876543210.tmp"
    live.mkdir()
    write_archive(tmp_path / "a.zarr", _contents())
    assert not stale.exists(), "a dead writer's temporary must be cleaned up"
    assert live.exists(), "a live writer's temporary must be left alone"
    read_archive(tmp_path / "a.zarr")


def test_a_patch_blob_of_zero_bytes_is_stored(tmp_path):
    # zarr skips chunks equal to the fill value; the reader would call such a patch missing.
    from coddyac_batch.archive import ArchiveBuilder, ArchivePatches
    from coddyac_batch.archive.chunks import chunk_keys
    builder = ArchiveBuilder(tmp_path / "a.zarr")
    writer = builder.start(2)
    assert writer(0, bytes(7)) == 7 and writer(1, b"\x01\x00") == 2
    assert {"0/0", "1/0"} <= chunk_keys(str(tmp_path / "a.zarr"), None)
    assert ArchivePatches(str(tmp_path / "a.zarr"), None, [7, 2])[0] == bytes(7)


def test_a_resumed_build_drops_the_partial_chunk_writes_a_killed_job_left(tmp_path):
    # zarr writes a local chunk to NAME.<hex>.partial, then renames it; a SIGKILL in between
    # leaves the temporary, which a resumed job's archive must not carry.
    from coddyac_batch.archive import ArchiveBuilder
    root = tmp_path / "a.zarr"
    ArchiveBuilder(root).start(3)(0, b"\x01\x02")
    stray = root / "patches" / "c" / "1" / "0.0123abcd.partial"
    stray.parent.mkdir(parents=True)
    stray.write_bytes(b"half a chunk")
    ArchiveBuilder(root).start(3)
    assert not stray.exists()
    assert (root / "patches" / "c" / "0" / "0").is_file()


@pytest.mark.parametrize("size", [1000, 2 * 1048576])
def test_a_patch_chunk_declaring_another_size_is_refused_before_decoding(tmp_path, size):
    """A chunk with a valid CRC whose zstd frame declares more (or fewer) bytes than a chunk
    holds: refused from the frame's header, before anything that size is allocated."""
    import crc32c
    from numcodecs import Zstd
    path, _ = _big_blob_archive(tmp_path)
    frame = bytes(Zstd(level=1).encode(np.zeros(size, np.uint8)))
    (path / "patches" / "c" / "1" / "0").write_bytes(frame + crc32c.crc32c(frame).to_bytes(4, "little"))
    with pytest.raises(CorruptArchiveError, match=f"patch 1 is corrupt .*declares {size} bytes"):
        read_archive(path).patches.read(1)
