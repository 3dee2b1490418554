import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from coddyac_batch.connectivity import traverse
from coddyac_batch.predict import (
    PredictionPlan,
    coding_slots,
    coefficients_from_residuals,
    multi_parallelogram_plan,
    residuals_from_coefficients,
    single_parallelogram_plan,
)
from coddyac_batch.testing.strategies import meshes
from tests.naive import predict as _reference


@st.composite
def plans(draw):
    m = draw(st.integers(0, 25))
    ptr, refs, weights = [0], [], []
    for s in range(m):
        k = draw(st.integers(0, min(s, 6)))
        refs += draw(st.lists(st.integers(0, s - 1), min_size=k, max_size=k)) if s else []
        weights += draw(st.lists(st.integers(-3, 3), min_size=k, max_size=k))
        ptr.append(len(refs))
    den = draw(st.lists(st.integers(1, 7), min_size=m, max_size=m))
    return PredictionPlan(np.array(ptr, np.int64), np.array(refs, np.int64),
                          np.array(weights, np.int64), np.array(den, np.int64))


@given(plans(), st.integers(1, 5), st.data())
def test_kernels_match_reference_and_invert(plan, n, data):
    m = plan.n_coded
    q = np.array(data.draw(st.lists(st.lists(st.integers(-2**30, 2**30), min_size=n, max_size=n),
                                    min_size=m, max_size=m)), dtype=np.int64).reshape(m, n)
    r = residuals_from_coefficients(q, plan)
    assert r.tolist() == _reference.residuals(q.tolist(), plan)
    back = coefficients_from_residuals(r, plan)
    assert np.array_equal(back, q)
    assert back.tolist() == _reference.reconstruct(r.tolist(), plan)


def test_rounding_of_negative_averages_is_floor_of_half_up():
    plan = PredictionPlan(np.array([0, 0, 1], np.int64), np.array([0], np.int64),
                          np.array([1], np.int64), np.array([1, 2], np.int64))
    q = np.array([[-3], [0]], dtype=np.int64)
    # prediction of row 1 = floor((-3 + 1) / 2) = -1
    assert residuals_from_coefficients(q, plan)[1, 0] == 1


def test_plan_referring_forward_is_rejected():
    plan = PredictionPlan(np.array([0, 1], np.int64), np.array([0], np.int64),
                          np.array([1], np.int64), np.array([1], np.int64))
    with pytest.raises(ValueError, match="not yet decoded"):
        residuals_from_coefficients(np.zeros((1, 2), np.int64), plan)


def test_coding_slots_code_each_original_once_and_skip_dummies():
    d2o = np.array([2, 0, -1, 2, 1], dtype=np.int64)
    slot_of_decoded, original_of_slot = coding_slots(d2o, 3)
    assert original_of_slot.tolist() == [2, 0, 1]
    assert slot_of_decoded.tolist() == [0, 1, -1, 0, 2]
    with pytest.raises(ValueError):
        coding_slots(np.array([0, 0]), 2)


def _strip(n):
    """A triangle strip 0-1-2-3-... decoded in order: vertex k's C gate is (k-2, k-1)."""
    faces = np.array([[k, k + 1, k + 2] if k % 2 == 0 else [k + 1, k, k + 2] for k in range(n - 2)])
    triples = np.full((n, 3), -1)
    triples[1] = [0, -1, -1]
    triples[2] = [0, 1, -1]
    for k in range(3, n):
        triples[k] = [k - 2, k - 1, k - 3]
    return faces, triples


def test_single_parallelogram_is_a_plus_b_minus_o():
    faces, triples = _strip(6)
    slots, _ = coding_slots(np.arange(6), 6)
    plan = single_parallelogram_plan(triples, slots, 6)
    q = np.arange(6, dtype=np.int64)[:, None] * 10
    r = residuals_from_coefficients(q, plan)
    # a + b - o on a linear ramp is exact from vertex 3 on.
    assert r[3:, 0].tolist() == [0, 0, 0]
    assert r[:3, 0].tolist() == [0, 10, 15]  # 0 from nothing, 10 - 0, 20 - (0 + 10) / 2


def test_multi_parallelogram_uses_every_available_parallelogram():
    # Vertex 4 closes a fan around vertex 0 where two parallelograms are available.
    faces = np.array([[0, 1, 2], [0, 2, 3], [0, 3, 4], [0, 4, 1]])
    triples = np.array([[-1, -1, -1], [0, -1, -1], [0, 1, -1], [0, 2, 1], [0, 3, 2]])
    slots, _ = coding_slots(np.arange(5), 5)
    plan = multi_parallelogram_plan(faces, triples, slots, 5)
    assert plan.den[4] == 2
    q = np.array([[7, -3], [-12, 5], [4, 9], [-5, -8], [0, 0]], dtype=np.int64)
    q0, q1, q2, q3 = q[:4]

    def rounded(total, den):  # round(x / den) as the integer predictor defines it
        return (total + den // 2) // den

    # Vertex 4 (triangles 0-3-4 and 0-4-1): the parallelograms across edge 0-3 (opposite 2) and
    # across edge 0-1 (opposite 2), averaged. Vertex 3: only the one across edge 0-2 (opposite 1)
    # is complete when it is decoded. Vertex 2: none, the gate midpoint; vertex 1: the gate vertex.
    expected = np.array([np.zeros(2, np.int64), q0, rounded(q0 + q1, 2), q0 + q2 - q1,
                         rounded((q0 + q3 - q2) + (q0 + q1 - q2), 2)])
    assert np.array_equal(q - residuals_from_coefficients(q, plan), expected)
    assert np.array_equal(coefficients_from_residuals(residuals_from_coefficients(q, plan), plan), q)


@st.composite
def parallelogram_plans(draw):
    """Plans whose vertices are predicted by 0 to 18 parallelograms (weights 1, 1, -1, den d),
    by other integer terms, or by nothing: what the adaptive weights take and what they leave."""
    m = draw(st.integers(0, 20))
    ptr, refs, weights, den = [0], [], [], []
    for s in range(m):
        kind = draw(st.sampled_from(["parallelograms", "other"])) if s else "other"
        if kind == "parallelograms":
            d = draw(st.integers(1, 18))
            for _ in range(d):
                refs += draw(st.lists(st.integers(0, s - 1), min_size=3, max_size=3))
                weights += [1, 1, -1]
            den.append(d)
        else:
            k = draw(st.integers(0, min(s, 3)))
            refs += draw(st.lists(st.integers(0, s - 1), min_size=k, max_size=k)) if s else []
            weights += draw(st.lists(st.integers(-2, 2), min_size=k, max_size=k))
            den.append(draw(st.integers(1, 4)))
        ptr.append(len(refs))
    return PredictionPlan(np.array(ptr, np.int64), np.array(refs, np.int64), np.array(weights, np.int64),
                          np.array(den, np.int64), adaptive=True)


@given(parallelogram_plans(), st.integers(1, 6), st.sampled_from([40, 2**10, 2**40]), st.data())
def test_adaptive_weights_match_the_reference_and_invert(plan, n, bound, data):
    m = plan.n_coded
    q = np.array(data.draw(st.lists(st.lists(st.integers(-bound, bound), min_size=n, max_size=n),
                                    min_size=m, max_size=m)), dtype=np.int64).reshape(m, n)
    r = residuals_from_coefficients(q, plan)
    assert r.tolist() == _reference.weighted_residuals(q.tolist(), plan)
    back = coefficients_from_residuals(r, plan)
    assert np.array_equal(back, q)
    assert back.tolist() == _reference.weighted_reconstruct(r.tolist(), plan)


def test_adaptive_weights_follow_the_parallelogram_that_predicted_best():
    # Vertex 4 has two parallelograms: (0, 1, 2) always right, (0, 3, 2) off by 50 in every
    # coefficient. The plain average errs by 25; the adaptive weights, after the first
    # coefficient, lean to the first parallelogram.
    ptr = np.array([0, 0, 0, 0, 0, 6], np.int64)
    refs = np.array([0, 1, 2, 0, 3, 2], np.int64)
    plan = PredictionPlan(ptr, refs, np.array([1, 1, -1, 1, 1, -1], np.int64), np.array([1, 1, 1, 1, 2], np.int64),
                          adaptive=True)
    q = np.zeros((5, 8), np.int64)
    q[3] = 50  # the second parallelogram predicts 50 too many
    averaged = residuals_from_coefficients(q, PredictionPlan(plan.ptr, plan.refs, plan.weights, plan.den))
    adaptive = residuals_from_coefficients(q, plan)
    assert np.all(averaged[4] == -25)
    assert adaptive[4, 0] == -25 and np.all(np.abs(adaptive[4, 2:]) <= 1)


@settings(deadline=None, max_examples=120)
@given(meshes(), st.sampled_from([None, 0.3]))
def test_the_multi_parallelogram_kernel_builds_numpys_plan(mesh, dummy_share):
    """The numba plan is the numpy one it replaced (tests.naive.predict), array for array, on
    meshes of every kind (holes, handles, non-manifold, several components), with or without
    some decoded vertices unavailable (a patch's ghosts: slot -1)."""
    faces, n = mesh
    decoded, d2o = traverse(faces, n)
    if dummy_share is not None and n:
        hidden = np.random.default_rng(n).random(n) < dummy_share
        kept = np.flatnonzero(~hidden)
        shown = (d2o >= 0) & ~hidden[np.maximum(d2o, 0)]
        d2o, n = np.where(shown, np.searchsorted(kept, np.maximum(d2o, 0)), -1), len(kept)
    slots, _ = coding_slots(d2o, n)
    got = multi_parallelogram_plan(decoded.traversal_faces, decoded.prediction_triples, slots, n)
    want = _reference.multi_parallelogram_plan(decoded.traversal_faces, decoded.prediction_triples, slots, n)
    for name in ("ptr", "refs", "weights", "den"):
        assert np.array_equal(getattr(got, name), getattr(want, name)), name


@pytest.mark.parametrize("spokes", [5, 40, 90])
def test_the_plan_of_a_high_valence_fan_is_numpys(spokes):
    """A vertex with more edge corners than the kernel's short sort handles (an apex of many
    triangles, a closed fan and a non-manifold fin on one of its edges)."""
    ring = [[0, 1 + i, 1 + (i + 1) % spokes] for i in range(spokes)]
    faces = np.array(ring + [[1, 2, spokes + 1], [2, 1, spokes + 2]], dtype=np.int64)
    n = spokes + 3
    decoded, d2o = traverse(faces, n)
    slots, _ = coding_slots(d2o, n)
    got = multi_parallelogram_plan(decoded.traversal_faces, decoded.prediction_triples, slots, n)
    want = _reference.multi_parallelogram_plan(decoded.traversal_faces, decoded.prediction_triples, slots, n)
    for name in ("ptr", "refs", "weights", "den"):
        assert np.array_equal(getattr(got, name), getattr(want, name)), name


def test_a_plan_refuses_faces_or_slots_out_of_range():
    faces = np.array([[0, 1, 2]])
    triples = np.full((3, 3), -1)
    with pytest.raises(ValueError, match="outside"):
        multi_parallelogram_plan(faces, triples, np.array([0, 1]), 2)
    with pytest.raises(ValueError, match="slots outside"):
        multi_parallelogram_plan(faces, triples, np.array([0, 1, 5]), 3)


@settings(deadline=None, max_examples=60)
@given(st.integers(0, 80), st.integers(1, 5), st.integers(0, 2 ** 32 - 1))
def test_a_vertexs_parallelograms_sort_like_lexsort(count, spread, seed):
    """The kernel's sort of one vertex's (x, y, o) rows, short (insertion) or long (argsorts)."""
    from coddyac_batch.predict import _kernels
    quads = np.random.default_rng(seed).integers(0, spread, (count + 4, 3))
    got = quads.copy()
    _kernels._sort_quads(got, 2, 2 + count)
    block = quads[2:2 + count]
    assert np.array_equal(got[2:2 + count], block[np.lexsort((block[:, 2], block[:, 1], block[:, 0]))])
    assert np.array_equal(got[:2], quads[:2]) and np.array_equal(got[2 + count:], quads[2 + count:])
