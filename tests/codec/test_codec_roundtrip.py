"""Whole-codec round trips: encoder then decoder, on the sample, generated and real meshes."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from coddyac_batch import metrics
from coddyac_batch.archive.format import header_cells
from coddyac_batch.codec import decoder, encoder
from coddyac_batch.codec.settings import Settings
from coddyac_batch.testing.compare import same_oriented_faces
from tests.shared_data import dataset_names, load_dataset


def roundtrip(vertices, faces, settings):
    result = encoder.encode(vertices, faces, settings)
    decoded, back_faces = decoder.decode(result.contents)
    assert decoded.shape == vertices.shape
    assert same_oriented_faces(back_faces, faces)
    measured = metrics.error_report(vertices, decoded)
    # the error stored in the archive is the one the decoder's output really has
    for key in ("kg", "mse", "max_error"):
        assert measured[key] == pytest.approx(result.error[key], rel=1e-9, abs=1e-12)
    return result, measured


@pytest.mark.parametrize("profile", ["default", "paper"])
@pytest.mark.parametrize("target", [0.2, 1.0, 5.0])
def test_sample_meets_the_target(sample, profile, target):
    vertices, faces = sample
    _, measured = roundtrip(vertices, faces.astype(np.int64), Settings(profile=profile, target_kg=target))
    assert measured["kg"] <= target


def test_fixed_basis_and_step_are_used(sample):
    vertices, faces = sample
    result, _ = roundtrip(vertices, faces, Settings(basis_size=7, step=0.01))
    assert result.contents.header["basis_size"] == 7
    # every cell (one, or the regions the encoder found it pays to give bases of their own)
    assert {(c.basis_size, c.step) for c in header_cells(result.contents.header)} == {(7, 0.01)}


def test_smaller_target_costs_more_and_errs_less(sample):
    vertices, faces = sample
    coarse, m_coarse = roundtrip(vertices, faces, Settings(target_kg=2.0))
    fine, m_fine = roundtrip(vertices, faces, Settings(target_kg=0.2))
    size = lambda r: sum(len(s) for s in r.contents.streams.values())  # noqa: E731  (quantized basis is a stream)
    assert m_fine["kg"] < m_coarse["kg"]
    assert size(fine) > size(coarse)


def test_vertex_order_is_kept_when_shuffled(sample):
    vertices, faces = sample
    rng = np.random.default_rng(5)
    perm = rng.permutation(vertices.shape[1])
    inverse = np.argsort(perm)
    shuffled = np.ascontiguousarray(vertices[:, perm])
    shuffled_faces = inverse[faces]
    result = encoder.encode(shuffled, shuffled_faces, Settings(target_kg=0.5))
    decoded, back_faces = decoder.decode(result.contents)
    assert same_oriented_faces(back_faces, shuffled_faces)
    assert metrics.error_report(shuffled, decoded)["kg"] <= 0.5


@st.composite
def animated_meshes(draw):
    from coddyac_batch.testing import strategies
    faces, n_vertices = draw(strategies.meshes())
    frames = draw(st.integers(1, 5))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    rest = rng.normal(size=(n_vertices, 3))
    motion = rng.normal(size=(frames, 1, 3)) + 0.1 * rng.normal(size=(frames, n_vertices, 3))
    return (rest[None] + motion).astype(np.float32), np.asarray(faces, dtype=np.int64)


@settings(max_examples=25)
@given(animated_meshes(), st.sampled_from(["default", "paper"]))
def test_generated_meshes_round_trip(mesh, profile):
    vertices, faces = mesh
    _, measured = roundtrip(vertices, faces, Settings(profile=profile, target_kg=1.0))
    # Their vertices spread around each frame's centroid (random rest positions), so KG is finite.
    assert measured["kg"] <= 1.0


@pytest.mark.parametrize("profile", ["default", "paper"])
@pytest.mark.parametrize("frames", [1, 4, 5])
def test_a_mesh_that_never_leaves_its_centroid_round_trips_almost_exactly(profile, frames):
    """Every vertex at its frame's centroid: the KG denominator ||A - E(A)|| is 0, so KG is 0 for
    an exact decode and infinite otherwise (metrics), and no target can be met but exactly. The
    encoder aims for a tiny error instead (1e-12 of the animation's energy)."""
    from coddyac_batch.testing.strategies import octahedron
    faces, n = octahedron()
    motion = np.random.default_rng(1).normal(size=(frames, 1, 3))
    vertices = np.repeat(motion, n, axis=1).astype(np.float32)
    _, measured = roundtrip(vertices, np.asarray(faces, np.int64), Settings(profile=profile, target_kg=1.0))
    assert measured["kg"] in (0.0, np.inf)
    squared_error = measured["mse"] * vertices.size
    assert squared_error <= 1e-12 * float(np.sum(vertices.astype(np.float64) ** 2)) * 1.01


REAL = dataset_names() or ["(no data)"]


@pytest.mark.parametrize("name", REAL)
@pytest.mark.parametrize("setting", ["default-0.5", "default-2", "paper-fixed"])
def test_real_data_round_trips(name, setting):
    vertices, faces = load_dataset(name, frames=60)
    if setting == "paper-fixed":
        settings_ = Settings(profile="paper", basis_size=12, step=1e-3 * float(np.ptp(vertices)))
    else:
        settings_ = Settings(target_kg=float(setting.split("-")[1]))
    _, measured = roundtrip(vertices, faces, settings_)
    if setting != "paper-fixed":
        assert measured["kg"] <= settings_.target_kg


@settings(max_examples=20)
@given(animated_meshes(), st.integers(1, 40), st.sampled_from(["default", "paper"]))
def test_small_patches_round_trip(mesh, patch_vertices, profile):
    vertices, faces = mesh
    result, _ = roundtrip(vertices, faces, Settings(profile=profile, target_kg=1.0, patch_vertices=patch_vertices))
    assert result.contents.header["patches"] == max(1, -(-vertices.shape[1] // patch_vertices))


def test_patches_decode_the_same_mesh_as_one_patch(sample):
    vertices, faces = sample
    fixed = dict(basis_size=8, step=0.02)
    one = encoder.encode(vertices, faces, Settings(**fixed))
    many = encoder.encode(vertices, faces, Settings(patch_vertices=300, **fixed))
    assert many.contents.header["patches"] > 5
    a, fa = decoder.decode(one.contents)
    b, fb = decoder.decode(many.contents)
    assert same_oriented_faces(fa, fb)
    # Same basis and step: the same quantized coefficients, so the same vertices.
    assert np.array_equal(a, b)


def test_a_frame_range_decodes_only_those_frames(sample):
    vertices, faces = sample
    result = encoder.encode(vertices, faces, Settings(patch_vertices=500))
    every, _ = decoder.decode(result.contents)
    some, back = decoder.decode(result.contents, frames=(3, 9))
    assert some.shape == (6,) + vertices.shape[1:]
    assert np.array_equal(some, every[3:9])
    assert same_oriented_faces(back, faces)
    from coddyac_batch.errors import FormatError
    for bad in ((5, 5), (-1, 3), (0, vertices.shape[0] + 1)):
        with pytest.raises(FormatError):
            decoder.decode(result.contents, frames=bad)
