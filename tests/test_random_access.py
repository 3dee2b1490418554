"""coddyac_batch.open_archive: frames on demand, the values `coddyac decompress` writes."""

from pathlib import Path

import numpy as np
import pytest

import coddyac_batch
from coddyac_batch.archive import read_archive
from coddyac_batch.codec import decoder
from coddyac_batch.errors import FormatError
from pipelines.decompress import decompress
from tests.fixtures.regenerate import CASES

FIXTURES = Path(__file__).resolve().parent / "fixtures"
#: One golden archive of each kind: several patches, several cells, an old version.
ARCHIVES = [FIXTURES / "v7" / "cells.zarr", FIXTURES / "v7" / "messy-patches.zarr",
            FIXTURES / "v1" / "messy-default.zarr"]


@pytest.fixture(params=[p for p in ARCHIVES if p.exists()], ids=lambda p: f"{p.parent.name}/{p.name}")
def golden(request, tmp_path):
    """(archive path, what the decompress job writes for it)."""
    decompress(request.param, tmp_path / "all.npz")
    with np.load(tmp_path / "all.npz") as d:
        return request.param, d["vertices"]


def _input(path: Path) -> np.ndarray:
    """The frames the golden archive ``path`` was compressed from (tests/fixtures/regenerate.py)."""
    return CASES[path.name.removesuffix(".zarr")][0]()[0]


def assert_within_max_error(frames, original, anim) -> None:
    """Each vertex of ``frames`` is within the archive's stored max error of the input's."""
    bound = anim.header["error"]["max_error"]
    distance = np.sqrt(((np.asarray(frames, np.float64) - original) ** 2).sum(axis=-1))
    assert distance.max() <= bound * (1 + 1e-6), (distance.max(), bound)


def test_the_fixtures_this_test_names_exist():
    assert all(p.exists() for p in ARCHIVES), [p for p in ARCHIVES if not p.exists()]


def test_every_frame_is_what_decompress_writes(golden):
    path, written = golden
    anim = coddyac_batch.open_archive(path)
    assert anim._segments[0].steps is None  # small: the coefficients held scaled, as float64
    assert anim.shape == written.shape == (len(anim), anim.n_vertices, 3) and anim.dtype == np.float32
    assert np.array_equal(anim[:], written)
    assert np.array_equal(decoder.decode(read_archive(path))[0], written)
    for i in range(len(anim)):
        assert np.array_equal(anim.frame(i), written[i])
    assert np.array_equal(anim.faces, decoder.decode(read_archive(path))[1])
    # ... and those values are the input's, within the archive's max error, frame by frame.
    original = _input(path)
    assert anim.shape == original.shape
    assert_within_max_error(anim[:], original, anim)
    for i in range(len(anim)):
        assert_within_max_error(anim.frame(i), original[i], anim)


def test_indexing_is_numpys(golden):
    path, written = golden
    anim = coddyac_batch.open_archive(path)
    f = len(anim)
    keys = [0, -1, f - 1, slice(1, 3), slice(None, None, 2), slice(f, None), slice(-2, None), slice(None, None, -1),
            [2, 0, 2], np.array([[0, 1], [1, 0]]), (slice(0, 2), 0), (1, slice(0, 3), 2), (slice(None), [0, 1]),
            (Ellipsis,), (Ellipsis, 1), Ellipsis, (), (0, Ellipsis), ((2, 0), 1)]
    original = _input(path)
    for key in keys:
        assert np.array_equal(anim[key], written[key]), key
        # the same items of the input, within the max error (an (x, y, z) item: one coordinate)
        got, want = np.asarray(anim[key], np.float64), original[key]
        assert np.abs(got - want).max(initial=0) <= anim.header["error"]["max_error"] * (1 + 1e-6), key


def test_frames_outside_the_animation_are_refused(golden):
    path, _ = golden
    anim = coddyac_batch.open_archive(path)
    with pytest.raises(IndexError):
        anim.frame(len(anim))
    with pytest.raises(IndexError):
        anim[[0, len(anim)]]
    with pytest.raises(FormatError, match="outside"):
        anim.frames(1, len(anim) + 1)


@pytest.mark.parametrize("per_chunk", [None, 1, 3])
def test_as_a_dask_array(golden, per_chunk):
    path, written = golden
    lazy = coddyac_batch.open_archive(path).to_dask(per_chunk)
    assert lazy.shape == written.shape and lazy.dtype == np.float32
    assert lazy.chunks[0][0] == (per_chunk or len(written))
    assert np.array_equal(lazy.compute(), written)
    assert np.array_equal(lazy[1:4, ::2].compute(), written[1:4, ::2])
    anim, original = coddyac_batch.open_archive(path), _input(path)
    assert_within_max_error(lazy[1:4, ::2].compute(), original[1:4, ::2], anim)
    # dask sums chunk by chunk: the same mean to rounding
    assert np.allclose(lazy.mean(axis=0).compute(), written.mean(axis=0), rtol=1e-6, atol=1e-6)


def test_a_chunk_of_no_frames_is_refused():
    anim = coddyac_batch.open_archive(ARCHIVES[0])
    with pytest.raises(ValueError, match="at least 1"):
        anim.to_dask(0)


def test_an_archive_that_is_not_one_is_named(tmp_path):
    with pytest.raises(FormatError, match="no such archive"):
        coddyac_batch.open_archive(tmp_path / "absent.zarr")


def test_frames_from_the_integers_when_a_float_copy_would_be_too_large(golden, monkeypatch):
    """Above SCALED_BYTES the coefficients stay integers, scaled block by block: the same values."""
    from coddyac_batch.codec import random_access
    path, written = golden
    monkeypatch.setattr(random_access, "SCALED_BYTES", 0)
    anim = coddyac_batch.open_archive(path)
    assert anim._segments[0].steps is not None
    assert np.array_equal(anim[:], written) and np.array_equal(anim.frame(1), written[1])
    assert_within_max_error(anim[:], _input(path), anim)


@pytest.mark.parametrize("fixture", ["v7/messy-default.zarr", "v8/segments.zarr"])
def test_a_header_claiming_more_frames_than_its_bytes_hold_is_refused_before_the_output(fixture, tmp_path):
    """frames(0, F) checks the header's frame count against the first segment's streams before it
    allocates F frames: a header saying 10^9 frames is an archive error, not a MemoryError."""
    from coddyac_batch.errors import CorruptArchiveError
    from tests.archive.header_edit import with_header

    archive = with_header(Path(__file__).parent / "fixtures" / fixture, tmp_path, frames=10 ** 9)
    try:
        opened = coddyac_batch.open_archive(archive)
    except (FormatError, CorruptArchiveError):
        return  # refused at the opening: as good
    with pytest.raises((FormatError, CorruptArchiveError)):
        opened.frames(0, len(opened))
