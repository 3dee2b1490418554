"""STED (coddyac_batch.metrics.sted) against its vertex-by-vertex reference, accumulated over
frame blocks, and the properties its definition promises."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from coddyac_batch.metrics.sted import StedAccumulator, bounding_diagonal, sted
from coddyac_batch.testing.sample import sample_animation
from tests.naive.sted import sted_reference


def _pair(seed: int, n_frames: int = 5, noise: float = 0.01):
    vertices, faces = sample_animation(n_frames)
    rng = np.random.default_rng(seed)
    vertices = vertices[:, :60]
    faces = faces[(faces < 60).all(axis=1)]
    decoded = (vertices + rng.normal(scale=noise, size=vertices.shape)).astype(np.float32)
    return vertices, decoded, faces


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 6), st.floats(1e-5, 0.1))
def test_sted_is_its_reference(seed, n_frames, noise):
    original, decoded, faces = _pair(seed, n_frames, noise)
    ours, reference = sted(original, decoded, faces), sted_reference(original, decoded, faces)
    for key in reference:
        assert ours[key] == pytest.approx(reference[key], rel=1e-9, abs=1e-12)


def test_frame_blocks_add_up_to_the_whole():
    original, decoded, faces = _pair(3, n_frames=9)
    accumulator = StedAccumulator(faces, original.shape[1], bounding_diagonal(original[0]))
    for a, b in ((0, 2), (2, 3), (3, 9)):
        accumulator.add(original[a:b], decoded[a:b])
    whole = sted(original, decoded, faces)
    assert accumulator.result() == pytest.approx(whole, rel=1e-12)


def test_an_exact_copy_scores_zero_and_similarities_leave_the_spatial_part_zero():
    """A uniform scale of one frame, or a rotation that turns from frame to frame, keeps every
    neighbourhood's shape: only the temporal part (the rotation moves the vertices) sees it."""
    original, _, faces = _pair(0)
    assert sted(original, original, faces) == {"sted": 0.0, "sted_s": 0.0, "sted_t": 0.0}
    assert sted(original, original.astype(np.float64) * 1.5, faces)["sted_s"] == pytest.approx(0.0, abs=1e-12)
    turned = np.empty(original.shape)
    for f, frame in enumerate(original.astype(np.float64)):
        c, s = np.cos(0.1 * f), np.sin(0.1 * f)
        turned[f] = frame @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    rotated = sted(original, turned, faces)
    assert rotated["sted_s"] == pytest.approx(0.0, abs=1e-12) and rotated["sted_t"] > 1e-3


def test_more_noise_scores_more():
    low = sted(*_pair(5, noise=0.001))
    high = sted(*_pair(5, noise=0.01))
    assert high["sted_s"] > low["sted_s"] and high["sted_t"] > low["sted_t"]


def test_degenerate_and_unused_vertices_weigh_nothing():
    """A triangle with a repeated vertex has a zero-length edge, and a vertex no face uses has
    no neighbourhood: both are left out of the spatial mean, not divided by zero."""
    original = np.array([[[0, 0, 0], [1, 0, 0], [0, 1, 0], [5, 5, 5]]] * 2, dtype=np.float32)
    decoded = original.copy()
    decoded[:, 1, 0] = 1.1
    faces = np.array([[0, 1, 2], [0, 0, 1]])
    ours, reference = sted(original, decoded, faces), sted_reference(original, decoded, faces)
    assert ours == pytest.approx(reference) and np.isfinite(ours["sted"])


def test_mismatched_shapes_are_refused():
    with pytest.raises(ValueError, match="one shape"):
        sted(np.zeros((2, 3, 3)), np.zeros((2, 4, 3)), [[0, 1, 2]])
