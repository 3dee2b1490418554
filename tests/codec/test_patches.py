"""Version-3 patch blobs: coded on their own, decoded back exactly; malformed blobs rejected."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from coddyac_batch.errors import FormatError
from coddyac_batch.partition import partition
from coddyac_batch.patches import decode_patch, patch_geometry
from coddyac_batch.testing import strategies as s
from coddyac_batch.testing.compare import same_oriented_faces


def _patched(faces, n, chunk, seed):
    """Every patch's (faces, owned) and a random quantized coefficient matrix of the mesh."""
    rng = np.random.default_rng(seed)
    parts = partition(n, faces, chunk)
    quantized = rng.integers(-50, 50, size=(n, 3))
    return parts, [(faces[parts.patch_faces(faces, p)], parts.owned(p)) for p in range(parts.n_patches)], quantized


def _blob(faces, owned, quantized, predictor="multi-parallelogram"):
    geometry = patch_geometry(faces, owned, predictor)
    return geometry, geometry.blob(quantized[geometry.owned])


@settings(max_examples=40, deadline=None)
@given(s.meshes(), st.integers(1, 40), st.integers(0, 2 ** 16), st.sampled_from(["parallelogram", "multi-parallelogram"]))
def test_patches_round_trip_and_cover_the_mesh(mesh, chunk, seed, predictor):
    faces, n = mesh
    faces = np.asarray(faces, np.int64)
    parts, patches, quantized = _patched(faces, n, chunk, seed)
    owners = np.full(n, -1)
    decoded_faces = []
    for p, (patch_faces, owned) in enumerate(patches):
        geometry, blob = _blob(patch_faces, owned, quantized, predictor)
        got = decode_patch(blob, n, quantized.shape[1], predictor, f"patch {p}")
        assert np.array_equal(np.sort(got.owned), owned)
        assert np.array_equal(got.owned, geometry.owned)
        assert np.array_equal(got.quantized, quantized[got.owned])
        assert same_oriented_faces(got.faces, patch_faces)
        assert np.all(owners[got.owned] == -1)
        owners[got.owned] = p
        decoded_faces.append(got.faces)
    assert np.all(owners >= 0)
    assert same_oriented_faces(np.concatenate(decoded_faces) if decoded_faces else np.zeros((0, 3), np.int64), faces)


def test_ghosts_are_flagged_only_on_borders_and_cost_little():
    faces, n = s.subdivide(*s.icosahedron(), times=4)  # 2562 vertices, closed
    parts, patches, quantized = _patched(faces, n, 400, 1)
    for p, (patch_faces, owned) in enumerate(patches):
        geometry, blob = _blob(patch_faces, owned, quantized)
        assert geometry.n_ghosts == len(np.setdiff1d(np.unique(patch_faces), owned))
        flags = geometry.fixed_streams[2]
        # An adaptive binary flag per vertex, almost all of them interior zeros.
        assert len(flags) * 8 < 0.5 * len(geometry.owned) + 4 * geometry.n_ghosts + 64


def _good_blob():
    faces, n = s.concat(s.grid_torus(5, 4), s.grid(4, 3))
    faces = np.asarray(faces, np.int64)
    parts, patches, quantized = _patched(faces, n, 12, 3)
    patch_faces, owned = patches[1]
    _, blob = _blob(patch_faces, owned, quantized)
    return blob, n, decode_patch(blob, n, 3, "multi-parallelogram", "patch")


def _same(a, b):
    return (np.array_equal(a.owned, b.owned) and np.array_equal(a.quantized, b.quantized)
            and np.array_equal(a.faces, b.faces))


def test_every_truncation_of_a_blob_is_rejected():
    blob, n, _ = _good_blob()
    for length in range(len(blob)):
        with pytest.raises(FormatError):
            decode_patch(blob[:length], n, 3, "multi-parallelogram", "patch")


def test_flipped_bits_in_a_blob_are_rejected_or_decode_to_a_valid_patch():
    """Blobs sit behind a CRC in the archive; still, the decoder must never crash on any bytes."""
    blob, n, good = _good_blob()
    rng = np.random.default_rng(5)
    for pos in range(len(blob)):
        flipped = bytearray(blob)
        flipped[pos] ^= 1 << int(rng.integers(8))
        try:
            got = decode_patch(bytes(flipped), n, 3, "multi-parallelogram", "patch")
        except FormatError:
            continue
        if not _same(got, good):
            assert got.owned.min(initial=0) >= 0 and got.owned.max(initial=0) < n
            assert got.faces.min(initial=0) >= 0 and got.faces.max(initial=0) < n
            assert got.quantized.shape == (len(got.owned), 3)


def test_ids_beyond_the_mesh_are_rejected():
    blob, n, good = _good_blob()
    with pytest.raises(FormatError, match="out of"):
        decode_patch(blob, int(good.owned.max()), 3, "multi-parallelogram", "patch")


def _sample_contents():
    from coddyac_batch import encoder
    from coddyac_batch.sample import sample_animation
    from coddyac_batch.settings import Settings
    vertices, faces = sample_animation(6)
    return encoder.encode(vertices, faces, Settings(target_kg=1.0, patch_vertices=500)).contents


def test_decoding_through_a_scratch_by_vertex_block_matches_decoding_in_memory(tmp_path):
    from coddyac_batch import decoder
    from coddyac_batch.scratch import CoefficientScratch
    contents = _sample_contents()
    whole, faces = decoder.coefficients(contents, scaled=True)
    scratch = CoefficientScratch(tmp_path)
    counts, itemsizes, scratch_faces = decoder.decode_to_scratch(contents, lambda f, items: [f(i) for i in items],
                                                                 scratch, 300)
    assert same_oriented_faces(scratch_faces, faces)
    blocks = [decoder.block_coefficients(contents, scratch, counts, itemsizes, c, 300)
              for c in range(-(-len(whole) // 300))]
    assert np.array_equal(np.concatenate(blocks), whole)


def test_a_vertex_owned_by_two_patches_is_reported_by_its_block(tmp_path):
    from coddyac_batch import decoder
    from coddyac_batch.scratch import CoefficientScratch
    contents = _sample_contents()
    assert contents.header["patches"] >= 2
    patches = list(contents.patches)
    first = decode_patch(patches[0], contents.header["vertices"], contents.header["basis_size"],
                         contents.header["predictor"], "patch 0")
    second = decode_patch(patches[1], contents.header["vertices"], contents.header["basis_size"],
                          contents.header["predictor"], "patch 1")
    patches[1] = patches[0]  # patch 0 twice, patch 1's vertices nowhere
    contents.patches = patches
    contents.header = dict(contents.header, triangles=contents.header["triangles"] - len(second.faces) + len(first.faces))
    scratch = CoefficientScratch(tmp_path)
    counts, itemsizes, _ = decoder.decode_to_scratch(contents, lambda f, items: [f(i) for i in items], scratch, 300)
    with pytest.raises(FormatError, match="owned by"):
        for c in range(-(-contents.header["vertices"] // 300)):
            decoder.block_coefficients(contents, scratch, counts, itemsizes, c, 300)
