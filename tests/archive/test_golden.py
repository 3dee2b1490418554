"""Golden archives of every format version: they must keep decoding, forever.

``make golden`` (CODDYAC_UPDATE_GOLDEN=1) writes the fixtures of the CURRENT version only, into
fixtures/vN; older folders are never rewritten. A change that makes an old archive decode
differently is a format break, not a fixture to refresh.
"""

import os
from pathlib import Path

import numpy as np
import pytest

from coddyac_batch import decoder, encoder
from coddyac_batch.archive import read_archive, write_archive
from coddyac_batch.settings import Settings
from coddyac_batch.testing.compare import same_oriented_faces

from coddyac_batch.archive import FORMAT_VERSION

ROOT = Path(__file__).resolve().parents[1] / "fixtures"
FIXTURES = ROOT / f"v{FORMAT_VERSION}"
UPDATE = os.environ.get("CODDYAC_UPDATE_GOLDEN") == "1"


def _messy_mesh():
    """A small deterministic mesh with everything real files have: a torus (genus 1), an open grid
    with a hole, a non-manifold fin, a flipped face, a duplicate, a degenerate face, an isolated
    vertex, shuffled vertex numbers."""
    from coddyac_batch.testing import strategies as s
    rng = np.random.default_rng(2026)
    torus = s.grid_torus(8, 5)
    grid = s.grid(5, 4)
    faces, n = s.concat(torus, grid)
    faces = np.asarray(faces)
    faces, n = s.add_fins(faces, n, rng, 2)
    faces = s.flip_faces(faces, rng, 0.05)
    faces = s.add_duplicates(faces, rng, 1)
    faces = s.add_degenerate(faces, n, rng, 1)
    faces, n = s.add_isolated(faces, n, rng, 1)
    faces, n = s.shuffle_vertices(faces, n, rng)
    t = np.linspace(0, 1, 6)[:, None, None]
    rest = rng.normal(size=(1, n, 3))
    vertices = rest + np.sin(3 * t + rest) * 0.2
    return vertices.astype(np.float32), np.asarray(faces, dtype=np.int64)


def _subdivided_mesh():
    """A torus subdivided twice, numbered as subdivision numbers it (old vertices, then each
    level's edge points): its vertex-order streams use mode RECENT (format version 4)."""
    from coddyac_batch.testing import strategies as s
    faces, n = s.subdivide(*s.grid_torus(6, 4), times=2)
    rng = np.random.default_rng(2027)
    t = np.linspace(0, 1, 5)[:, None, None]
    rest = rng.normal(size=(1, n, 3))
    vertices = rest + np.cos(2 * t + rest) * 0.3
    return vertices.astype(np.float32), np.asarray(faces, dtype=np.int64)


CASES = {
    "messy-default": (_messy_mesh, Settings(target_kg=1.0)),
    "messy-paper": (_messy_mesh, Settings(profile="paper", basis_size=6, step=0.01)),
    # Patches of 40 vertices: several patches, ghosts on every border.
    "messy-patches": (_messy_mesh, Settings(target_kg=1.0, patch_vertices=40)),
    "subdivided": (_subdivided_mesh, Settings(target_kg=1.0)),
    # Version 5: several patches cut from the decoded mesh, with ghosts on every border.
    "subdivided-patches": (_subdivided_mesh, Settings(target_kg=1.0, patch_vertices=100)),
}


@pytest.mark.skipif(not UPDATE, reason="golden fixtures are regenerated only with make golden")
@pytest.mark.parametrize("name", sorted(CASES))
def test_regenerate(name):
    make, settings = CASES[name]
    vertices, faces = make()
    FIXTURES.mkdir(parents=True, exist_ok=True)
    result = encoder.encode(vertices, faces, settings)
    write_archive(FIXTURES / f"{name}.zarr", result.contents, overwrite=True)
    decoded, back = decoder.decode(read_archive(FIXTURES / f"{name}.zarr"))
    np.savez(FIXTURES / f"{name}.expected.npz", vertices=decoded, faces=back, original_faces=faces)


def _golden():
    return sorted(ROOT.glob("v*/*.zarr"))


def test_fixtures_exist():
    assert {p.name.removesuffix(".zarr") for p in FIXTURES.glob("*.zarr")} >= set(CASES)
    assert (ROOT / "v1").is_dir(), "format version 1 fixtures must never be deleted"


@pytest.mark.parametrize("path", _golden(), ids=lambda p: f"{p.parent.name}/{p.name}")
def test_golden_archive_decodes_as_recorded(path):
    with np.load(path.with_name(path.name.removesuffix(".zarr") + ".expected.npz")) as d:
        expected_vertices, expected_faces, original_faces = d["vertices"], d["faces"], d["original_faces"]
    contents = read_archive(path)
    assert contents.header["format_version"] == int(path.parent.name[1:])
    vertices, faces = decoder.decode(contents)
    assert same_oriented_faces(faces, expected_faces)
    assert same_oriented_faces(faces, original_faces)
    # Integers decode exactly; the final float64 products may differ in the last bits between BLAS builds.
    scale = float(np.abs(expected_vertices).max())
    assert np.allclose(vertices, expected_vertices, rtol=0, atol=1e-6 * scale)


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
