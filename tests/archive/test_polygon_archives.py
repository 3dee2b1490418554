"""Archives of polygons (format versions 9 and 10) and of triangles: a triangle input writes the
bytes it wrote before polygons existed (the golden archives of versions 7 and 8, regenerated,
are the committed ones); a polygon archive's header and stream are checked (every failure a
FormatError naming the part); ``open_archive`` exposes the polygons."""

from pathlib import Path

import numpy as np
import pytest

from coddyac_batch.archive import read_archive, write_archive
from coddyac_batch.codec import decoder, encoder
from coddyac_batch.codec.random_access import open_archive
from coddyac_batch.codec.settings import Settings
from coddyac_batch.errors import CorruptArchiveError, FormatError
from coddyac_batch.io.triangulate import triangulate
from coddyac_batch.testing.compare import archive_bytes
from coddyac_batch.testing.polygons import quad_grid
from tests.archive.header_edit import with_header
from tests.fixtures.regenerate import CASES, POLYGON_CASES, SEGMENTED_CASES, SEGMENTED_POLYGON_CASES, regenerate

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures"
QUADS, MIXED, SEGMENTED = FIXTURES / "v9" / "quads.zarr", FIXTURES / "v9" / "mixed-patches.zarr", \
    FIXTURES / "v10" / "quads-segments.zarr"


def _float_chunks(root: Path) -> set:
    """The chunk files of a float basis or mean array (their last bits follow the BLAS)."""
    contents = read_archive(root)
    if contents.header["basis_codec"] == "quantized":
        return set()
    return {f"{name}/c/0/0" if name == "basis" else f"{name}/c/0" for name in ("basis", "mean")
            if getattr(contents, name) is not None}


@pytest.mark.parametrize("version, cases", [(7, CASES), (8, SEGMENTED_CASES)])
def test_triangle_inputs_write_the_bytes_they_wrote_before(tmp_path, version, cases):
    """Every byte of every file is the committed fixture's, but for what floats measured on this
    machine set: the header's measured error (and so its checksum) and a float basis's chunk."""
    for archive in regenerate(tmp_path / f"v{version}", None, cases):
        committed = FIXTURES / f"v{version}" / archive.name
        got, want = archive_bytes(archive), archive_bytes(committed)
        assert sorted(got) == sorted(want), archive.name
        floats = _float_chunks(committed)
        for name in want:
            if name != "zarr.json" and name not in floats:
                assert got[name] == want[name], f"{archive.name}/{name}"
        new, old = read_archive(archive), read_archive(committed)
        assert {k: v for k, v in new.header.items() if k != "error"} == \
            {k: v for k, v in old.header.items() if k != "error"}
        assert new.header["error"] == pytest.approx(old.header["error"], rel=1e-9)
        assert "polygons" not in new.streams and new.header["format_version"] == version
        for name in ("basis", "mean"):
            if getattr(old, name) is not None:
                np.testing.assert_allclose(getattr(new, name), getattr(old, name), rtol=0, atol=1e-12)


def polygon_set(sizes, corners) -> list:
    """Each polygon's corners from its first, in its orientation, the polygons in any order."""
    offsets = np.concatenate([[0], np.cumsum(sizes)])
    return sorted(tuple(int(c) for c in corners[offsets[k]:offsets[k + 1]]) for k in range(len(sizes)))


@pytest.mark.parametrize("path, cases", [(QUADS, POLYGON_CASES), (MIXED, POLYGON_CASES),
                                         (SEGMENTED, SEGMENTED_POLYGON_CASES)],
                         ids=["quads", "mixed-patches", "quads-segments"])
def test_open_archive_exposes_the_polygons(path, cases):
    """The polygons of the input the golden archive was compressed from (regenerated here)."""
    opened = open_archive(path)
    sizes, corners = opened.polygons
    _, _, (input_sizes, input_corners) = cases[path.name.removesuffix(".zarr")][0]()
    assert polygon_set(sizes, corners) == polygon_set(input_sizes, input_corners)
    assert len(sizes) == opened.header["polygons"] == len(input_sizes)
    assert int(sizes.sum()) == len(opened.faces) + 2 * len(sizes)
    assert open_archive(FIXTURES / "v7" / "messy-default.zarr").polygons is None


def test_open_archive_gives_back_a_quad_grids_quads(tmp_path):
    """A 3 x 2 grid's six quads, known by construction: (x, y) is vertex 3 x + y, and quad (a, b)
    is (3a + b, 3a + b + 3, 3a + b + 4, 3a + b + 1)."""
    points, sizes, corners = quad_grid(3, 2)
    known = [(0, 3, 4, 1), (1, 4, 5, 2), (3, 6, 7, 4), (4, 7, 8, 5), (6, 9, 10, 7), (7, 10, 11, 8)]
    assert polygon_set(sizes, corners) == known  # the helper's quads are the ones written above
    vertices = np.stack([points * (1 + 0.1 * k) + [0, 0, 0.05 * k] for k in range(5)]).astype(np.float32)
    faces = triangulate(sizes, corners, vertices[0])[0]
    path = write_archive(tmp_path / "grid.zarr",
                         encoder.encode(vertices, faces, Settings(target_kg=1.0), (sizes, corners)).contents)
    opened = open_archive(path)
    assert polygon_set(*opened.polygons) == known
    assert opened.header["polygons"] == 6


@pytest.mark.parametrize("value", [0, -1, 10 ** 9])
def test_a_polygon_count_out_of_range_is_refused(tmp_path, value):
    with pytest.raises(FormatError, match="'polygons'"):
        read_archive(with_header(QUADS, tmp_path, polygons=value))


def test_a_polygon_count_the_stream_does_not_hold_is_corrupt(tmp_path):
    contents = read_archive(with_header(QUADS, tmp_path, polygons=read_archive(QUADS).header["polygons"] - 1))
    with pytest.raises(CorruptArchiveError, match="stream 'polygons' holds"):
        decoder.polygons(contents)


@pytest.mark.parametrize("version", [7, 8, 10])
def test_a_header_of_another_version_is_refused(tmp_path, version):
    """A version-7 or -8 header lists no 'polygons' stream; a version-10 header has segments."""
    with pytest.raises(FormatError):
        read_archive(with_header(QUADS, tmp_path, format_version=version))


def test_a_version_9_header_without_its_field_or_stream_is_refused(tmp_path):
    header = read_archive(QUADS).header
    with pytest.raises(FormatError, match="'polygons' is missing"):
        read_archive(with_header(QUADS, tmp_path / "a", polygons=None))
    streams = {k: v for k, v in _stream_spans(QUADS).items() if k != "polygons"}
    with pytest.raises(FormatError, match="streams"):
        read_archive(with_header(QUADS, tmp_path / "b", streams=streams))
    assert header["format_version"] == 9


def _stream_spans(path):
    import json
    return json.loads((path / "zarr.json").read_text())["attributes"]["coddyac"]["streams"]


@pytest.mark.parametrize("path", [MIXED, SEGMENTED], ids=lambda p: p.name)
def test_a_bad_polygon_stream_is_corrupt_and_named(tmp_path, path):
    contents = read_archive(path)
    contents.patches = [contents.patches[p] for p in range(len(contents.patches))]
    stream = contents.streams["polygons"]
    for k, bad in enumerate([stream[:-1], stream[:10], stream + b"\x00", b"CBpg\x01" + stream[5:8]]):
        contents.streams["polygons"] = bad
        written = write_archive(tmp_path / f"{k}.zarr", contents)
        with pytest.raises(CorruptArchiveError, match="stream 'polygons'"):
            decoder.polygons(read_archive(written))
        # The triangles and their trajectories still decode: only the polygons are lost.
        decoder.decode(read_archive(written), (0, 1))
