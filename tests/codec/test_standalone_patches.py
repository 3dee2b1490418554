"""Format version 11: standalone patches (coddyac_batch.patches.standalone, .spatial), the
out-of-core cut checked against slow references, round trips, and corrupt blobs refused."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from coddyac_batch.archive import read_archive, write_archive
from coddyac_batch.archive.blob import unpack_blob
from coddyac_batch.codec import decoder, encoder
from coddyac_batch.codec.settings import Settings
from coddyac_batch.errors import CorruptArchiveError, FormatError
from coddyac_batch.patches import _spatial_kernels as kernels
from coddyac_batch.patches import spatial
from coddyac_batch.patches.spatial import OwnerFile, spatial_cells, split_mesh
from coddyac_batch.patches.standalone import decode_patch
from coddyac_batch.storage.scratch import CoefficientScratch
from coddyac_batch.testing.compare import same_oriented_faces
from coddyac_batch.testing.strategies import meshes
from tests.fixtures.regenerate import _messy_mesh, _subdivided_mesh

STANDALONE = dict(patch_meshes_from=1)


# ----------------------------------------------------------------------------- slow references
def cells_reference(positions: np.ndarray, n_cells: int) -> np.ndarray:
    """The median split of FORMAT.md section 5 (version 11), by sorting each run."""
    cell = np.zeros(len(positions), dtype=np.int32)

    def cut(ids: np.ndarray, k: int, first: int) -> None:
        if k == 1 or len(ids) <= 1:
            cell[ids] = first
            return
        box = positions[ids]
        sides = box.max(axis=0) - box.min(axis=0)
        axis = int(np.argmax(sides))  # the first of equal sides, as the kernel
        ordered = ids[np.lexsort((ids, positions[ids, axis]))]
        left = k // 2
        split = (2 * len(ids) * left + k) // (2 * k)
        cut(ordered[:split], left, first)
        cut(ordered[split:], k - left, first + left)

    cut(np.arange(len(positions)), n_cells, 0)
    return cell


def owners_reference(cell: np.ndarray, faces: np.ndarray, n_patches: int) -> tuple[np.ndarray, np.ndarray]:
    """Faces to the lowest cell of their corners; vertices to their cell's patch where it codes one
    of their faces (or they have none), else to the lowest patch of their faces."""
    face_patch = cell[faces].min(axis=1) if len(faces) else np.zeros(0, np.int32)
    owner = cell.copy()
    for v in range(len(cell)):
        at = face_patch[(faces == v).any(axis=1)]
        if len(at) and not (at == cell[v]).any():
            owner[v] = at.min()
    return face_patch, owner


@st.composite
def point_sets(draw):
    n = draw(st.integers(1, 300))
    rng = np.random.default_rng(draw(st.integers(0, 2 ** 32 - 1)))
    # Few distinct coordinates: ties everywhere, which the split breaks by id.
    positions = rng.integers(0, draw(st.sampled_from([2, 5, 1000])), size=(n, 3)).astype(np.float32)
    return positions, draw(st.integers(1, 40))


@given(point_sets())
def test_cells_match_the_reference(case):
    positions, n_cells = case
    assert np.array_equal(spatial_cells(positions, n_cells), cells_reference(positions, n_cells))


@given(point_sets())
def test_cells_are_balanced(case):
    positions, n_cells = case
    counts = np.bincount(spatial_cells(positions, n_cells), minlength=n_cells)
    if len(positions) >= n_cells:
        assert counts.min() >= len(positions) // n_cells - 1 and counts.max() <= -(-len(positions) // n_cells) + 1
    assert counts.sum() == len(positions)


@settings(deadline=None)
@given(mesh=meshes(), n_patches=st.integers(1, 8), seed=st.integers(0, 2 ** 32 - 1))
def test_split_mesh_matches_the_reference(tmp_path_factory, mesh, n_patches, seed):
    faces, n = mesh
    faces = np.asarray(faces, dtype=np.int64)
    positions = np.random.default_rng(seed).normal(size=(n, 3)).astype(np.float32)
    meshes_ = split_mesh(positions, faces, n_patches, str(tmp_path_factory.mktemp("split")))
    cell = cells_reference(positions, n_patches)
    face_patch, owner = owners_reference(cell, faces, n_patches)
    assert np.array_equal(meshes_.owner, owner)
    assert meshes_.n_triangles == len(faces)
    for p, patch in enumerate(meshes_.patches()):
        # Each patch reads back its faces in their order, and its owned ids increasing.
        assert np.array_equal(patch.faces.load(), faces[face_patch == p])
        assert np.array_equal(patch.owned_ids(), np.flatnonzero(owner == p))


@settings(max_examples=30, deadline=None)
@given(n=st.integers(0, 60), block=st.integers(1, 9), start=st.integers(0, 70), length=st.integers(0, 70))
def test_owners_read_back_by_any_range_across_blocks(tmp_path_factory, n, block, start, length):
    owner = np.random.default_rng(n * 100 + block).integers(0, 5, n).astype(np.int32)
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(spatial, "VERTEX_BLOCK", block)
        owners = OwnerFile(CoefficientScratch(str(tmp_path_factory.mktemp("owner"))), n)
        owners.write(owner)
        assert np.array_equal(np.asarray(owners), owner) and len(owners) == n
        part = owners[start:start + length]  # lazy: read when made an array, as by a pass-3 task
        assert len(part) == len(owner[start:start + length])
        assert np.array_equal(np.asarray(part), owner[start:start + length])
        with pytest.raises(IndexError):
            owners[::2]


def test_kernel_assignment_counts_each_corner(tmp_path):
    # A face repeating a vertex: that vertex's own patch still codes it.
    cell = np.array([1, 0, 1], dtype=np.int32)
    faces = np.array([[0, 0, 2], [0, 1, 2]], dtype=np.int32)
    face_patch, has_own, lowest = np.empty(2, np.int32), np.zeros(3, np.uint8), np.full(3, 2, np.int32)
    kernels.assign_faces(faces, cell, face_patch, has_own, lowest)
    kernels.owners(cell, has_own, lowest, 2)
    assert face_patch.tolist() == [1, 0] and lowest.tolist() == [1, 0, 1]


# ----------------------------------------------------------------------------- round trips
@pytest.mark.parametrize("make, patch_vertices", [(_messy_mesh, 40), (_messy_mesh, 10 ** 6), (_subdivided_mesh, 100),
                                                  (_subdivided_mesh, 7)])
def test_round_trip(make, patch_vertices):
    vertices, faces = make()
    result = encoder.encode(vertices, faces, Settings(target_kg=1.0, patch_vertices=patch_vertices, **STANDALONE))
    header = result.contents.header
    assert header["format_version"] == 11 and header["triangles"] == len(faces)
    assert "connectivity" not in result.contents.streams and "order" not in result.contents.streams
    assert header["patches"] == -(-vertices.shape[1] // patch_vertices)
    decoded, back = decoder.decode(result.contents)
    assert same_oriented_faces(back, faces)
    error = np.sqrt(((decoded.astype(np.float64) - vertices) ** 2).sum(axis=-1)).max()
    assert error == pytest.approx(result.error["max_error"], rel=1e-5)
    assert result.error["kg"] <= 1.0


def test_below_the_threshold_the_bytes_are_the_whole_mesh_versions():
    vertices, faces = _messy_mesh()
    settings_ = Settings(target_kg=1.0, patch_vertices=40)
    below = encoder.encode(vertices, faces, Settings(target_kg=1.0, patch_vertices=40,
                                                     patch_meshes_from=vertices.shape[1] + 1))
    assert below.contents.header["format_version"] == 7
    assert below.contents.header == encoder.encode(vertices, faces, settings_).contents.header


def test_segments_and_polygons_keep_the_whole_mesh_versions():
    from tests.fixtures.regenerate import _quad_mesh
    vertices, faces = _messy_mesh(40)
    segmented = encoder.encode(vertices, faces, Settings(target_kg=1.0, segment_frames=24, **STANDALONE))
    assert segmented.contents.header["format_version"] == 8
    vertices, faces, polygons = _quad_mesh()
    assert encoder.encode(vertices, faces, Settings(target_kg=1.0, **STANDALONE),
                          polygons).contents.header["format_version"] == 9


def test_a_patch_decodes_on_its_own():
    vertices, faces = _subdivided_mesh()
    contents = encoder.encode(vertices, faces, Settings(target_kg=1.0, patch_vertices=100, **STANDALONE)).contents
    h = contents.header
    owned = np.concatenate([decode_patch(blob, h["vertices"], h["basis_size"], h["predictor"], f"patch {p}", 11).owned
                            for p, blob in enumerate(contents.patches)])
    assert np.array_equal(np.sort(owned), np.arange(h["vertices"]))


# ----------------------------------------------------------------------------- corrupt blobs
def test_corrupt_blobs_are_refused_cleanly():
    vertices, faces = _messy_mesh()
    contents = encoder.encode(vertices, faces, Settings(target_kg=1.0, patch_vertices=40, **STANDALONE)).contents
    h = contents.header
    blob = contents.patches[1]
    _, streams = unpack_blob(blob, "patch 1", 11)
    rng = np.random.default_rng(7)
    for trial in range(60):
        data = bytearray(blob)
        if trial % 3 == 0:
            data = data[:rng.integers(0, len(data))]
        else:
            for _ in range(1 + trial % 4):
                data[rng.integers(0, len(data))] ^= 1 << int(rng.integers(0, 8))
        try:
            patch = decode_patch(bytes(data), h["vertices"], h["basis_size"], h["predictor"], "patch 1", 11)
        except (CorruptArchiveError, FormatError) as exc:
            assert "patch 1" in str(exc) or "stream" in str(exc)
            continue
        # A flip the streams cannot see decodes to some patch of the mesh's vertices.
        assert patch.owned.min(initial=0) >= 0 and patch.owned.max(initial=0) < h["vertices"]


def test_an_archive_whose_patches_own_a_vertex_twice_is_refused(tmp_path):
    vertices, faces = _messy_mesh()
    contents = encoder.encode(vertices, faces, Settings(target_kg=1.0, patch_vertices=40, **STANDALONE)).contents
    contents.patches[1] = contents.patches[0]
    path = write_archive(tmp_path / "twice.zarr", contents)
    with pytest.raises(CorruptArchiveError):
        decoder.decode(read_archive(path))
