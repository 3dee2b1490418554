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
    faces = np.asarray(traversal_faces, dtype=np.int64).reshape(-1, 3)
    target, x, y, o = _parallelograms(faces, slot_of_decoded)
    order = np.lexsort((o, y, x, target))
    target, x, y, o = target[order], x[order], y[order], o[order]
    counts = np.bincount(target, minlength=n_slots)
    single = single_parallelogram_plan(prediction_triples, slot_of_decoded, n_slots)
    ptr = np.zeros(n_slots + 1, dtype=np.int64)
    has = counts > 0
    single_len = np.diff(single.ptr)
    lengths = np.where(has, 3 * counts, single_len)
    ptr[1:] = np.cumsum(lengths)
    refs = np.empty(ptr[-1], dtype=np.int64)
    weights = np.empty(ptr[-1], dtype=np.int64)
    den = np.where(has, counts, single.den).astype(np.int64)
    # Parallelogram i of target s lands at ptr[s] + 3 * (its rank among s's parallelograms).
    group_start = np.cumsum(counts) - counts
    rank = np.arange(len(target)) - group_start[target]
    pos = (ptr[target] + 3 * rank)[:, None] + np.arange(3)
    refs[pos] = np.stack([x, y, o], axis=1)
    weights[pos] = np.array([1, 1, -1], dtype=np.int64)
    # The slots without a parallelogram keep the single plan's terms, copied all at once (a
    # patch border has many of them: a loop over them was a third of a small patch's plan).
    missing = np.flatnonzero(~has)
    lens = single_len[missing]
    within = np.arange(int(lens.sum())) - np.repeat(np.cumsum(lens) - lens, lens)
    source = np.repeat(single.ptr[missing], lens) + within
    destination = np.repeat(ptr[missing], lens) + within
    refs[destination] = single.refs[source]
    weights[destination] = single.weights[source]
    return PredictionPlan(ptr, refs, weights, den)


def _parallelograms(faces: np.ndarray, slot_of_decoded: np.ndarray):
    """All (target, x, y, o) slot quadruples usable when the target is decoded."""
    if len(faces) == 0:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty, empty, empty
    t = len(faces)
    # Corner k of face f is opposite the edge (faces[f, k+1], faces[f, k+2]).
    tip = faces.ravel()
    e0 = np.roll(faces, -1, axis=1).ravel()
    e1 = np.roll(faces, -2, axis=1).ravel()
    lo, hi = np.minimum(e0, e1), np.maximum(e0, e1)
    key = lo * (int(faces.max()) + 1) + hi
    order = np.argsort(key, kind="stable")
    sk = key[order]
    same_next = np.flatnonzero(sk[1:] == sk[:-1])
    # Manifold edges have exactly two corners facing them: pair them up both ways.
    c1, c2 = order[same_next], order[same_next + 1]
    across = np.full(3 * t, -1, dtype=np.int64)
    across[c1] = tip[c2]
    across[c2] = tip[c1]
    corners = np.flatnonzero(across >= 0)
    target = slot_of_decoded[tip[corners]]
    x = slot_of_decoded[e0[corners]]
    y = slot_of_decoded[e1[corners]]
    o = slot_of_decoded[across[corners]]
    ok = (target >= 0) & (x >= 0) & (y >= 0) & (o >= 0) & (x < target) & (y < target) & (o < target)
    # Only the first decoded copy of a vertex is coded; its slot equals that of later copies, so
    # keep quadruples from every copy (they all describe the same original vertex).
    return target[ok], x[ok], y[ok], o[ok]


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
