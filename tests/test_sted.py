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


def test_two_triangles_score_the_value_computed_by_hand():
    """Two 3-4-5 triangles, two frames, the original still, the decoded moving one corner.

    Vertices A (0,0,0), B (4,0,0), C (0,3,0), D (4,3,0); triangles ABC and BDC. Edges, each once,
    with their original lengths l: AB 4, AC 3, BC 5, BD 3, CD 4. The decoded frame 0 is the
    original; in its frame 1, D is at (4,6,0): BD' = 6, CD' = |(4,3)| = 5, the rest unchanged.

    Spatial part. Frame 0: every ed = 0, so each of the 4 vertices' deviations is 0.
    Frame 1: ed(BD) = (6-3)/3 = 1, ed(CD) = (5-4)/4 = 1/4, ed = 0 for AB, AC, BC.
    - A (in ABC only: AB, AC, BC): every ed 0, deviation 0.
    - B and C (in both triangles: all 5 edges): sum l = 4+3+5+3+4 = 19,
      sum l ed = 3*1 + 4*(1/4) = 4, m = 4/19; sum l ed^2 = 3*1 + 4*(1/16) = 13/4;
      sum l (ed - m)^2 = 13/4 - 4^2/19 = (247 - 64)/76 = 183/76; variance = 183/(76*19) = 183/1444,
      deviation = sqrt(183)/38.
    - D (in BDC only: BD, CD, BC): sum l = 3+4+5 = 12, sum l ed = 3 + 1 = 4, m = 1/3;
      sum l ed^2 = 13/4; sum l (ed - m)^2 = 13/4 - 16/12 = 23/12; variance = 23/144,
      deviation = sqrt(23)/12.
    Every vertex has a neighbourhood of positive length: STED_s is the mean of 2 x 4 values,
    (0 + 0 + 0 + 0) + (0 + 2 sqrt(183)/38 + sqrt(23)/12), over 8 = (sqrt(183)/19 + sqrt(23)/12)/8.

    Temporal part. The first original frame's bounding box is 4 x 3 x 0: diagonal 5. The original
    is still: every temporal edge is sqrt(0 + 0.04^2) = 0.04. Decoded, A, B, C are still (0.04,
    difference 0); D moves (0,3,0), (0,3,0)/5 = (0,0.6,0): t' = sqrt(0.36 + 0.0016) =
    sqrt(0.3616), relative difference (sqrt(0.3616) - 0.04)/0.04 = 25 sqrt(0.3616) - 1. STED_t is
    the mean over 4 vertices x 1 frame pair: (25 sqrt(0.3616) - 1)/4.

    STED = sqrt(STED_s^2 + (1 * STED_t)^2)."""
    from coddyac_batch.metrics import sted as module
    assert (module.TIME_STEP, module.TEMPORAL_WEIGHT) == (0.04, 1.0)  # the values the hand used
    original = np.array([[[0, 0, 0], [4, 0, 0], [0, 3, 0], [4, 3, 0]]] * 2, dtype=np.float64)
    decoded = original.copy()
    decoded[1, 3] = [4, 6, 0]
    faces = np.array([[0, 1, 2], [1, 3, 2]])
    spatial = (np.sqrt(183) / 19 + np.sqrt(23) / 12) / 8
    temporal = (25 * np.sqrt(0.3616) - 1) / 4
    hand = {"sted": float(np.hypot(spatial, temporal)), "sted_s": float(spatial), "sted_t": float(temporal)}
    assert hand["sted_s"] == pytest.approx(0.13895492875, abs=1e-11)  # the closed forms, evaluated
    assert hand["sted_t"] == pytest.approx(3.50832409459, abs=1e-11)
    for name, got in (("module", sted(original, decoded, faces)),
                      ("reference", sted_reference(original, decoded, faces))):
        assert set(got) == set(hand), name
        for key in hand:
            assert abs(got[key] - hand[key]) <= 1e-12, (name, key, got[key], hand[key])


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
