"""Which already-decoded vertices predict each coded vertex, and with what integer weights.

Every prediction is ``round(sum_j w_j Q[ref_j] / den)`` over quantized coefficient vectors Q of
vertices coded earlier (the rounding is ``floor((x + den // 2) / den)``, exact in int64). This
one form covers the paper's parallelogram ``a + b - o`` (den 1), the average of several
parallelograms (den K), the gate midpoint ``(a + b) / 2`` and plain delta coding (one ref).

The coding order is the decoded-vertex order of the connectivity stage, keeping only the first
copy of each original vertex (a non-manifold vertex split into copies is coded once) and skipping
the dummy vertices that close holes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coddyac_batch.common.kernels import Kernels

_kernels = Kernels("coddyac_batch.predict._kernels")


@dataclass
class PredictionPlan:
    """Integer linear predictors in compressed-row form.

    Attributes
    ----------
    ptr : (M + 1,) int64 -- terms of coded vertex s are ``ptr[s]:ptr[s + 1]``
    refs : (K,) int64 -- coded slot of each term, always < s
    weights : (K,) int64
    den : (M,) int64 -- positive denominators
    adaptive : bool -- a vertex predicted by d >= 2 parallelograms (terms (x, y, o) with weights
        (1, 1, -1), den d) weighs them, for each coefficient, by how well they predicted its
        earlier coefficients instead of averaging them (predictor "weighted-parallelogram";
        FORMAT.md section 6)
    """

    ptr: np.ndarray
    refs: np.ndarray
    weights: np.ndarray
    den: np.ndarray
    adaptive: bool = False

    @property
    def n_coded(self) -> int:
        return len(self.den)


def coding_slots(decoded_to_original: np.ndarray, n_original: int) -> tuple[np.ndarray, np.ndarray]:
    """Coding slot of every decoded vertex, and the original vertex of every slot.

    Parameters
    ----------
    decoded_to_original : (V',) int64, -1 for dummy vertices
    n_original : int

    Returns
    -------
    slot_of_decoded : (V',) int64 -- slot holding that vertex's coefficients, -1 for dummies
    original_of_slot : (M,) int64 -- M = n_original; slots follow the first appearance of each original
    """
    d2o = np.asarray(decoded_to_original, dtype=np.int64)
    real = np.flatnonzero(d2o >= 0)
    first_seen = np.full(n_original, -1, dtype=np.int64)
    # Reversed assignment leaves the smallest decoded id of each original vertex.
    first_seen[d2o[real[::-1]]] = real[::-1]
    if np.any(first_seen < 0):
        raise ValueError("decoded_to_original does not cover every original vertex")
    firsts = np.sort(first_seen)
    original_of_slot = d2o[firsts]
    slot_of_original = np.empty(n_original, dtype=np.int64)
    slot_of_original[original_of_slot] = np.arange(n_original)
    slot_of_decoded = np.full(len(d2o), -1, dtype=np.int64)
    slot_of_decoded[real] = slot_of_original[d2o[real]]
    return slot_of_decoded, original_of_slot


def _first_decoded_of_slot(slot_of_decoded: np.ndarray, n_slots: int) -> np.ndarray:
    firsts = np.full(n_slots, -1, dtype=np.int64)
    real = np.flatnonzero(slot_of_decoded >= 0)
    firsts[slot_of_decoded[real[::-1]]] = real[::-1]
    return firsts


def _triple_slots(triples: np.ndarray, slot_of_decoded: np.ndarray) -> np.ndarray:
    t = np.asarray(triples, dtype=np.int64)
    return np.where(t >= 0, slot_of_decoded[np.clip(t, 0, None)], -1)


def single_parallelogram_plan(prediction_triples: np.ndarray, slot_of_decoded: np.ndarray,
                              n_slots: int) -> PredictionPlan:
    """The paper's predictor: one parallelogram ``a + b - o`` across the gate of the C operation.

    A vertex with no complete parallelogram falls back to the gate midpoint, one gate vertex, or
    the previously coded vertex (delta), whichever is available; the first has no terms (0).

    Parameters
    ----------
    prediction_triples : (V', 3) int64, the connectivity stage's (gate a, gate b, opposite o)
    slot_of_decoded : (V',) int64 from :func:`coding_slots`
    n_slots : int
    """
    firsts = _first_decoded_of_slot(slot_of_decoded, n_slots)
    triples = _triple_slots(prediction_triples[firsts], slot_of_decoded).reshape(n_slots, 3)
    a, b, o = triples[:, 0], triples[:, 1], triples[:, 2]
    slot = np.arange(n_slots, dtype=np.int64)
    full = (a >= 0) & (b >= 0) & (o >= 0)
    midpoint = ~full & (a >= 0) & (b >= 0)
    one_gate = ~full & ~midpoint & (a >= 0)
    delta = ~full & ~midpoint & ~one_gate & (slot > 0)
    # Each slot's terms as three candidates (ref, weight), unused ones masked out.
    refs3 = np.stack([np.where(full | midpoint | one_gate, a, slot - 1), b, o], axis=1)
    weights3 = np.zeros((n_slots, 3), dtype=np.int64)
    weights3[full] = (1, 1, -1)
    weights3[midpoint, :2] = 1
    weights3[one_gate | delta, 0] = 1
    used = np.zeros((n_slots, 3), dtype=bool)
    used[full] = True
    used[midpoint, :2] = True
    used[one_gate | delta, 0] = True
    ptr = np.zeros(n_slots + 1, dtype=np.int64)
    ptr[1:] = np.cumsum(used.sum(axis=1))
    den = np.where(midpoint, 2, 1).astype(np.int64)
    return PredictionPlan(ptr, refs3[used].astype(np.int64), weights3[used], den)


def multi_parallelogram_plan(traversal_faces: np.ndarray, prediction_triples: np.ndarray,
                             slot_of_decoded: np.ndarray, n_slots: int) -> PredictionPlan:
    """Average of every parallelogram available when the vertex is decoded.

    The decoder knows the whole connectivity before it decodes a coefficient, so a new vertex can
    be predicted from every triangle (v, x, y) whose x, y and the opposite o of the triangle across
    edge xy are already decoded, not only from the triangle of its C operation. Averaging the
    parallelograms cancels part of their independent errors.

    Parameters
    ----------
    traversal_faces : (T', 3) int64, consistently oriented faces in decoded ids
    prediction_triples, slot_of_decoded, n_slots : as in :func:`single_parallelogram_plan`
    """
    faces = np.ascontiguousarray(traversal_faces, dtype=np.int64).reshape(-1, 3)
    slots = np.ascontiguousarray(slot_of_decoded, dtype=np.int64)
    if faces.size and not 0 <= faces.min() <= faces.max() < len(slots):
        raise ValueError(f"traversal faces name decoded vertices outside 0..{len(slots) - 1}")
    if slots.size and not -1 <= slots.min() <= slots.max() < n_slots:
        raise ValueError(f"slots outside -1..{n_slots - 1}")
    single = single_parallelogram_plan(prediction_triples, slot_of_decoded, n_slots)
    return PredictionPlan(*_kernels.multi_parallelogram_terms(faces, slots, n_slots, single.ptr, single.refs,
                                                              single.weights, single.den))


def plan_for(predictor: str, decoded, slot_of_decoded: np.ndarray, n_slots: int) -> PredictionPlan:
    """The predictor a header names ("parallelogram", "multi-parallelogram" or
    "weighted-parallelogram"), built from the decoded connectivity; encoder and decoder both
    call this."""
    if predictor == "parallelogram":
        return single_parallelogram_plan(decoded.prediction_triples, slot_of_decoded, n_slots)
    if predictor in ("multi-parallelogram", "weighted-parallelogram"):
        plan = multi_parallelogram_plan(decoded.traversal_faces, decoded.prediction_triples,
                                        slot_of_decoded, n_slots)
        plan.adaptive = predictor == "weighted-parallelogram"
        return plan
    raise ValueError(f"unknown predictor {predictor!r}")
