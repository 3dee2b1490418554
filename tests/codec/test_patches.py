"""Patch blobs. Version 5: coded on their own from the partition of the mesh, decoded back
exactly; malformed blobs rejected. Versions 3 and 4 (read only): malformed blobs of the golden
fixtures rejected."""

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from coddyac_batch.archive import read_archive
from coddyac_batch.codec import decoder
from coddyac_batch.codec.readers import v3
from coddyac_batch.codec.tasks import serial_map
from coddyac_batch.errors import FormatError
from coddyac_batch.patches import decode_patch, mesh_patches, patch_coding
from coddyac_batch.patches.partition import partition
from coddyac_batch.storage.scratch import CoefficientScratch
from coddyac_batch.testing import strategies as s

V4_PATCHED = Path(__file__).resolve().parents[1] / "fixtures" / "v4" / "messy-patches.zarr"


def _patched(faces, n, chunk, seed):
    """Every patch's (faces, owned) and a random quantized coefficient matrix of the mesh."""
    rng = np.random.default_rng(seed)
    return mesh_patches(partition(n, faces, chunk), faces), rng.integers(-50, 50, size=(n, 3))


@settings(max_examples=40, deadline=None)
@given(s.meshes(), st.integers(1, 40), st.integers(0, 2 ** 16),
       st.sampled_from(["parallelogram", "multi-parallelogram"]))
def test_patches_round_trip_and_cover_the_mesh(mesh, chunk, seed, predictor):
    faces, n = mesh
    faces = np.asarray(faces, np.int64)
    patches, quantized = _patched(faces, n, chunk, seed)
    owners = np.full(n, -1)
    for p, (patch_faces, owned) in enumerate(patches):
        coding = patch_coding(patch_faces, owned, predictor)
        blob = coding.blob(quantized[coding.owned])
        got = decode_patch(blob, patch_faces, owned, quantized.shape[1], predictor, f"patch {p}")
        assert np.array_equal(np.sort(got.owned), owned)
        assert np.array_equal(got.owned, coding.owned)
        assert np.array_equal(got.quantized, quantized[got.owned])
        assert coding.n_ghosts == len(np.setdiff1d(np.unique(patch_faces), owned))
        assert np.all(owners[got.owned] == -1)
        owners[got.owned] = p
    assert np.all(owners >= 0)


def test_the_coding_order_follows_the_patch_traversal_so_predictions_stay_inside():
    """Every owned vertex but the first is predicted from vertices coded before it in the patch."""
    faces, n = s.subdivide(*s.icosahedron(), times=4)  # 2562 vertices, closed
    patches, _ = _patched(np.asarray(faces, np.int64), n, 400, 1)
    for patch_faces, owned in patches:
        plan = patch_coding(patch_faces, owned, "multi-parallelogram").plan
        terms = np.diff(plan.ptr)
        assert terms[0] == 0 and np.all(terms[1:] > 0)
        # Most vertices have a whole parallelogram (3 terms or more), not a fallback.
        assert np.mean(terms[1:] >= 3) > 0.75  # the rest: next to the patch border


def _good_v5():
    faces, n = s.concat(s.grid_torus(5, 4), s.grid(4, 3))
    faces = np.asarray(faces, np.int64)
    patches, quantized = _patched(faces, n, 12, 3)
    patch_faces, owned = patches[1]
    coding = patch_coding(patch_faces, owned, "multi-parallelogram")
    blob = coding.blob(quantized[coding.owned])
    return blob, patches, decode_patch(blob, patch_faces, owned, 3, "multi-parallelogram", "patch")


def test_every_truncation_of_a_v5_blob_is_rejected():
    blob, patches, _ = _good_v5()
    for length in range(len(blob)):
        with pytest.raises(FormatError):
            decode_patch(blob[:length], *patches[1], 3, "multi-parallelogram", "patch")


def test_flipped_bits_in_a_v5_blob_are_rejected_or_decode_to_a_valid_patch():
    """Blobs sit behind a CRC in the archive; still, the decoder must never crash on any bytes."""
    blob, patches, good = _good_v5()
    rng = np.random.default_rng(5)
    for pos in range(len(blob)):
        flipped = bytearray(blob)
        flipped[pos] ^= 1 << int(rng.integers(8))
        try:
            got = decode_patch(bytes(flipped), *patches[1], 3, "multi-parallelogram", "patch")
        except FormatError:
            continue
        assert np.array_equal(got.owned, good.owned)
        assert got.quantized.shape == good.quantized.shape


def test_a_v5_blob_decoded_as_another_patch_is_rejected():
    blob, patches, _ = _good_v5()
    with pytest.raises(FormatError, match="partition of the mesh"):
        decode_patch(blob, *patches[0], 3, "multi-parallelogram", "patch 0")


def _v4_blob(p=1):
    contents = read_archive(V4_PATCHED)
    h = contents.header
    blob = contents.patches[p]
    args = (h["vertices"], h["basis_size"], h["predictor"], f"patch {p}", 4)
    return blob, args, v3.decode_patch(blob, *args)


def test_every_truncation_of_a_v4_blob_is_rejected():
    blob, args, _ = _v4_blob()
    for length in range(len(blob)):
        with pytest.raises(FormatError):
            v3.decode_patch(blob[:length], *args)


def test_flipped_bits_in_a_v4_blob_are_rejected_or_decode_to_a_valid_patch():
    blob, (n, n_basis, predictor, what, version), _ = _v4_blob()
    rng = np.random.default_rng(5)
    for pos in range(0, len(blob), max(1, len(blob) // 400)):
        flipped = bytearray(blob)
        flipped[pos] ^= 1 << int(rng.integers(8))
        try:
            got = v3.decode_patch(bytes(flipped), n, n_basis, predictor, what, version)
        except FormatError:
            continue
        assert got.owned.min(initial=0) >= 0 and got.owned.max(initial=0) < n
        assert got.faces.min(initial=0) >= 0 and got.faces.max(initial=0) < n
        assert got.quantized.shape == (len(got.owned), n_basis)


def test_v4_ids_beyond_the_mesh_are_rejected():
    blob, (n, n_basis, predictor, what, version), good = _v4_blob()
    with pytest.raises(FormatError, match="out of"):
        v3.decode_patch(blob, int(good.owned.max()), n_basis, predictor, what, version)


def _sample_contents():
    from coddyac_batch.codec import encoder
    from coddyac_batch.codec.settings import Settings
    from coddyac_batch.testing.sample import sample_animation
    vertices, faces = sample_animation(6)
    return encoder.encode(vertices, faces, Settings(target_kg=1.0, patch_vertices=500, max_cells=1)).contents


@pytest.mark.parametrize("make", [_sample_contents, lambda: read_archive(V4_PATCHED)], ids=["v5", "v4"])
def test_decoding_through_a_scratch_by_vertex_block_matches_decoding_in_memory(tmp_path, make):
    contents = make()
    whole, faces, cells = decoder.coefficients(contents)
    scratch = CoefficientScratch(tmp_path)
    counts, itemsizes, scratch_faces = decoder.decode_to_scratch(contents, serial_map, scratch, 30)
    assert np.array_equal(scratch_faces, faces)
    blocks = [decoder.block_coefficients(contents, scratch, counts, itemsizes, c, 30)
              for c in range(-(-len(whole) // 30))]
    assert np.array_equal(np.concatenate([b for b, _ in blocks]), whole)
    assert np.array_equal(np.concatenate([c for _, c in blocks]), cells)


def test_a_vertex_owned_by_two_v4_patches_is_reported_by_its_block(tmp_path):
    contents = read_archive(V4_PATCHED)
    h = contents.header
    assert h["patches"] >= 2
    patches = list(contents.patches)
    first, second = (v3.decode_patch(patches[p], h["vertices"], h["basis_size"], h["predictor"], f"patch {p}", 4)
                     for p in (0, 1))
    patches[1] = patches[0]  # patch 0 twice, patch 1's vertices nowhere
    contents.patches = patches
    contents.header = dict(h, triangles=h["triangles"] - len(second.faces) + len(first.faces))
    scratch = CoefficientScratch(tmp_path)
    counts, itemsizes, _ = decoder.decode_to_scratch(contents, serial_map, scratch, 30)
    with pytest.raises(FormatError, match="owned by"):
        for c in range(-(-h["vertices"] // 30)):
            decoder.block_coefficients(contents, scratch, counts, itemsizes, c, 30)


def test_cutting_into_patches_costs_no_connectivity_or_vertex_order_bits():
    from coddyac_batch.codec import encoder
    from coddyac_batch.codec.settings import Settings
    from coddyac_batch.testing.sample import sample_animation
    vertices, faces = sample_animation(6)
    one = encoder.encode(vertices, faces, Settings(target_kg=1.0, max_cells=1)).contents
    cut = _sample_contents()
    assert one.header["patches"] == 1 and cut.header["patches"] >= 4
    for name in ("connectivity", "order"):
        assert cut.streams[name] == one.streams[name]
    # What is left: predictions that stop at patch borders.
    assert sum(map(len, cut.patches)) < 1.15 * sum(map(len, one.patches))


def test_a_v5_archive_whose_patch_count_does_not_match_its_mesh_is_rejected():
    contents = _sample_contents()
    contents.header = dict(contents.header, chunk_vertices=contents.header["chunk_vertices"] * 4)
    with pytest.raises(FormatError, match="cuts into"):
        decoder.coefficients(contents)


@settings(deadline=None, max_examples=80)
@given(st.lists(st.integers(0, 2 ** 20), max_size=300), st.integers(0, 2 ** 40))
def test_a_patchs_local_ids_are_numpys_unique(ids, offset):
    """The table that numbers a patch's ids gives np.unique's ids and inverse, for ids near 0 or
    far from it (a patch of a large mesh's last vertices)."""
    from coddyac_batch.patches.coding import local_ids
    values = np.asarray(ids, dtype=np.int64) + offset
    got_ids, got_inverse = local_ids(values)
    want_ids, want_inverse = np.unique(values, return_inverse=True)
    assert np.array_equal(got_ids, want_ids) and np.array_equal(got_inverse, want_inverse.ravel())
