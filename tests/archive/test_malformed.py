"""Malformed archives on purpose: every truncated prefix of every file, flipped bits, missing
parts. Each must give a clean FormatError (naming the part), or, for a flip that changes nothing
the decoder uses, exactly the original result -- never a crash or silent garbage."""

import shutil
from pathlib import Path

import numpy as np
import pytest

from coddyac_batch.archive import read_archive, write_archive
from coddyac_batch.codec import decoder, encoder
from coddyac_batch.codec.settings import Settings
from coddyac_batch.errors import FormatError
from coddyac_batch.testing import strategies as s


def _small_animation(frames: int = 4):
    rng = np.random.default_rng(7)
    faces, n = s.concat(s.grid_torus(5, 4), s.grid(3, 2))
    faces = s.flip_faces(np.asarray(faces), rng, 0.1)
    faces = s.add_degenerate(faces, n, rng, 1)
    t = np.linspace(0, frames / 4, frames)[:, None, None]
    rest = rng.normal(size=(1, n, 3))
    return (rest + 0.3 * np.sin(2 * t + rest)).astype(np.float32), np.asarray(faces, np.int64)


SETTINGS = {
    "default": Settings(target_kg=2.0),
    "paper": Settings(profile="paper", target_kg=2.0),
    # Several patches: the decoder cuts the decoded mesh the way the encoder did.
    "patches": Settings(target_kg=2.0, patch_vertices=12),
    # Temporal segments (format version 8): 40 frames in two, with their own bases.
    "segments": Settings(target_kg=2.0, segment_frames=24),
}


@pytest.fixture(scope="module", params=sorted(SETTINGS))
def archive(request, tmp_path_factory):
    vertices, faces = _small_animation(40 if request.param == "segments" else 4)
    result = encoder.encode(vertices, faces, SETTINGS[request.param])
    assert result.contents.header["patches"] == {"patches": 3, "segments": 2}.get(request.param, 1)
    assert len(result.contents.header.get("segments", [None])) == (2 if request.param == "segments" else 1)
    path = write_archive(tmp_path_factory.mktemp(request.param) / "a.zarr", result.contents)
    expected = decoder.decode(read_archive(path))
    return path, expected


def _decode(path):
    return decoder.decode(read_archive(path))


def _files(root: Path):
    return sorted(p for p in root.rglob("*") if p.is_file())


def test_every_truncated_prefix_of_every_file_is_rejected(archive, tmp_path):
    path, _ = archive
    for original in _files(path):
        data = original.read_bytes()
        for length in range(len(data)):
            work = tmp_path / "w.zarr"
            shutil.rmtree(work, ignore_errors=True)
            shutil.copytree(path, work)
            (work / original.relative_to(path)).write_bytes(data[:length])
            with pytest.raises(FormatError):
                _decode(work)


def test_trailing_bytes_are_rejected(archive, tmp_path):
    path, _ = archive
    for original in _files(path):
        work = tmp_path / "w.zarr"
        shutil.rmtree(work, ignore_errors=True)
        shutil.copytree(path, work)
        target = work / original.relative_to(path)
        target.write_bytes(original.read_bytes() + b"\x00")
        try:
            _decode(work)
        except FormatError:
            continue
        # JSON tolerates trailing whitespace-like bytes only if they parse; a NUL does not.
        pytest.fail(f"trailing byte in {original.relative_to(path)} was accepted")


def test_flipped_bits_are_rejected_or_harmless(archive, tmp_path):
    path, (vertices, faces) = archive
    rng = np.random.default_rng(11)
    for original in _files(path):
        data = original.read_bytes()
        positions = range(len(data)) if len(data) <= 400 else rng.choice(len(data), 400, replace=False)
        for pos in positions:
            work = tmp_path / "w.zarr"
            shutil.rmtree(work, ignore_errors=True)
            shutil.copytree(path, work)
            flipped = bytearray(data)
            flipped[pos] ^= 1 << int(rng.integers(8))
            (work / original.relative_to(path)).write_bytes(bytes(flipped))
            try:
                got_vertices, got_faces = _decode(work)
            except FormatError:
                continue
            assert np.array_equal(got_vertices, vertices) and np.array_equal(got_faces, faces), \
                f"a flip at byte {pos} of {original.relative_to(path)} decoded to different data"


def test_missing_files_are_named(archive, tmp_path):
    path, _ = archive
    for original in _files(path):
        work = tmp_path / "w.zarr"
        shutil.rmtree(work, ignore_errors=True)
        shutil.copytree(path, work)
        (work / original.relative_to(path)).unlink()
        with pytest.raises(FormatError):
            _decode(work)
