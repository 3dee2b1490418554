"""Golden archives of every format version: they must keep decoding, forever.

``make golden`` (tests/fixtures/regenerate.py, never the tests) writes the fixtures of the CURRENT
version only, into fixtures/vN; older folders are never rewritten. A change that makes an old
archive decode differently is a format break, not a fixture to refresh.
"""

from pathlib import Path

import numpy as np
import pytest

from coddyac_batch.archive import BASE_VERSION, read_archive
from coddyac_batch.archive.format import layout_of
from coddyac_batch.codec import decoder
from coddyac_batch.io import open_source
from coddyac_batch.testing.compare import same_oriented_faces
from pipelines.decompress import decompress
from tests.fixtures.regenerate import VERSION_CASES

ROOT = Path(__file__).resolve().parents[1] / "fixtures"
FIXTURES = ROOT / f"v{BASE_VERSION}"


def _golden():
    return sorted(ROOT.glob("v*/*.zarr"))


def test_fixtures_exist():
    for version, cases in VERSION_CASES.items():
        assert {p.name.removesuffix(".zarr") for p in (ROOT / f"v{version}").glob("*.zarr")} >= set(cases)
    assert (ROOT / "v1").is_dir(), "format version 1 fixtures must never be deleted"


def _expected(path):
    with np.load(path.with_name(path.name.removesuffix(".zarr") + ".expected.npz")) as d:
        return d["vertices"], d["faces"], d["original_faces"]


def _expected_polygons(path):
    """(decoded sizes, corners), (the input's sizes, corners), or None for an archive of triangles."""
    with np.load(path.with_name(path.name.removesuffix(".zarr") + ".expected.npz")) as d:
        if "sizes" not in d:
            return None
        return (d["sizes"], d["corners"]), (d["original_sizes"], d["original_corners"])


def _polygon_set(sizes, corners) -> list:
    """Polygons as a sorted list of corner tuples: the same polygons, each from the same first
    corner in the same orientation, whatever their order."""
    offsets = np.concatenate([[0], np.cumsum(sizes)])
    return sorted(tuple(int(c) for c in corners[offsets[k]:offsets[k + 1]]) for k in range(len(sizes)))


@pytest.mark.parametrize("path", _golden(), ids=lambda p: f"{p.parent.name}/{p.name}")
def test_golden_archive_decodes_as_recorded(path):
    expected_vertices, expected_faces, original_faces = _expected(path)
    contents = read_archive(path)
    assert contents.header["format_version"] == int(path.parent.name[1:])
    vertices, faces = decoder.decode(contents)
    assert same_oriented_faces(faces, expected_faces)
    assert same_oriented_faces(faces, original_faces)
    polygons, recorded = decoder.polygons(contents), _expected_polygons(path)
    assert (polygons is None) == (recorded is None) == (not layout_of(contents.header).has("polygons"))
    if polygons is not None:
        (sizes, corners), (original_sizes, original_corners) = recorded
        assert np.array_equal(polygons[0], sizes) and np.array_equal(polygons[1], corners)
        assert _polygon_set(*polygons) == _polygon_set(original_sizes, original_corners)
    # Integers decode exactly; the final float64 products may differ in the last bits between BLAS builds.
    scale = float(np.abs(expected_vertices).max())
    assert np.allclose(vertices, expected_vertices, rtol=0, atol=1e-6 * scale)


# A store is written by vertex blocks (from format version 2 on), the others by blocks of frames.
@pytest.mark.parametrize("suffix", [".npz", ".zarr"])
@pytest.mark.parametrize("path", _golden(), ids=lambda p: f"{p.parent.name}/{p.name}")
def test_a_frame_range_of_a_golden_archive(path, suffix, tmp_path):
    expected, _, original_faces = _expected(path)
    every, _ = decoder.decode(read_archive(path))
    decompress(path, tmp_path / f"part{suffix}", frames=(1, 4))
    recorded = _expected_polygons(path)
    with open_source(tmp_path / f"part{suffix}") as part:
        got = part.read(0, part.n_vertices)
        if recorded is not None and suffix == ".npz":
            # An .npz holds the polygons (which a reader cuts by the decoded shapes).
            assert _polygon_set(*part.polygons) == _polygon_set(*recorded[1])
        else:
            assert part.polygons is None and same_oriented_faces(part.faces, original_faces)
    atol = 1e-6 * float(np.abs(expected).max())
    assert got.shape == (3,) + expected.shape[1:]
    assert np.allclose(got, every[1:4], rtol=0, atol=atol)
    assert np.allclose(got, expected[1:4], rtol=0, atol=atol)


def test_fixtures_use_the_vertex_order_modes_real_meshes_get():
    """The fixtures of versions 4 and on hold the vertex-order modes PREV, ABS and RECENT (RECENT
    is new in version 4), and the current ones PREV and RECENT in their whole-mesh streams
    (version 5); PREV2, which real meshes rarely get, is pinned by a golden stream in
    tests/connectivity/test_golden.py."""
    from coddyac_batch.archive.blob import unpack_blob
    from coddyac_batch.connectivity._constants import ORDER_MODE_ABS, ORDER_MODE_PREV, ORDER_MODE_RECENT

    def modes_of(path):
        contents = read_archive(path)
        if contents.header["format_version"] >= 5:
            return {contents.streams["order"][1]}
        return {unpack_blob(contents.patches[p], f"{path}: patch {p}", 4)[1]["order"][1]
                for p in range(contents.header["patches"])}

    current = set().union(*(modes_of(p) for p in FIXTURES.glob("*.zarr")))
    assert current >= {ORDER_MODE_PREV, ORDER_MODE_RECENT}
    assert set().union(current, *(modes_of(p) for p in (ROOT / "v4").glob("*.zarr"))) >= \
        {ORDER_MODE_PREV, ORDER_MODE_ABS, ORDER_MODE_RECENT}
