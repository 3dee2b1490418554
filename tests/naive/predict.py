"""Slow pure-Python reference of the integer predictor, for tests."""

import numpy as np


def predict(q_rows, s, plan):
    n = len(q_rows[0]) if q_rows else 0
    acc = [0] * n
    for j in range(int(plan.ptr[s]), int(plan.ptr[s + 1])):
        r, w = int(plan.refs[j]), int(plan.weights[j])
        for k in range(n):
            acc[k] += w * int(q_rows[r][k])
    d = int(plan.den[s])
    return [(a + d // 2) // d for a in acc]


def residuals(quantized, plan):
    rows = [list(map(int, r)) for r in quantized]
    return [[rows[s][k] - p for k, p in enumerate(predict(rows, s, plan))] for s in range(len(rows))]


def reconstruct(res, plan):
    rows = []
    for s, r in enumerate(res):
        rows.append([0] * len(r))
        pred = predict(rows, s, plan)
        rows[s] = [int(a) + p for a, p in zip(r, pred)]
    return rows


# The adaptive weights of predictor "weighted-parallelogram" (FORMAT.md section 6), written from
# the specification, independently of the kernels.
WEIGHT_ONE, ERR_FLOOR, ERR_CAP, MAX_WEIGHTED = 1 << 16, 4, 1 << 20, 16


def _parallelogram_terms(s, plan):
    """Vertex s's parallelograms [(x, y, o), ...] when its terms are d >= 2 of them, else None."""
    a, b, d = int(plan.ptr[s]), int(plan.ptr[s + 1]), int(plan.den[s])
    if not (2 <= d <= MAX_WEIGHTED and b - a == 3 * d):
        return None
    terms = [tuple(int(plan.refs[a + 3 * j + i]) for i in range(3)) for j in range(d)]
    if any([int(w) for w in plan.weights[a + 3 * j:a + 3 * j + 3]] != [1, 1, -1] for j in range(d)):
        return None
    return terms


def _weighted_row(rows, s, plan, decoded_value):
    """Vertex s's coefficients predicted one at a time; ``decoded_value(k, prediction)`` gives
    the value the row takes at k (the encoder's own, or the decoder's residual + prediction)."""
    terms = _parallelogram_terms(s, plan)
    n = len(rows[0]) if rows else 0
    if terms is None:
        return [decoded_value(k, p) for k, p in enumerate(predict(rows, s, plan))]
    errors = [0] * len(terms)
    values = []
    for k in range(n):
        p = [rows[x][k] + rows[y][k] - rows[o][k] for x, y, o in terms]
        w = [WEIGHT_ONE // (e + ERR_FLOOR) for e in errors]
        if sum(w) == 0:
            w = [1] * len(terms)
        total = sum(w)
        prediction = (sum(wj * pj for wj, pj in zip(w, p)) + total // 2) // total
        value = decoded_value(k, prediction)
        values.append(value)
        rows[s][k] = value
        errors = [min(e + (min((pj - value) ** 2, ERR_CAP) if abs(pj - value) <= 1024 else ERR_CAP), ERR_CAP)
                  for e, pj in zip(errors, p)]
    return values


def weighted_residuals(quantized, plan):
    rows = [list(map(int, r)) for r in quantized]
    out = []
    for s in range(len(rows)):
        own, predictions = list(rows[s]), []

        def value(k, prediction):
            predictions.append(prediction)
            return own[k]
        _weighted_row(rows, s, plan, value)
        out.append([v - p for v, p in zip(own, predictions)])
    return out


def weighted_reconstruct(res, plan):
    rows = [[0] * len(r) for r in res]
    for s, r in enumerate(res):
        rows[s] = _weighted_row(rows, s, plan, lambda k, p: int(r[k]) + p)
    return rows


# The multi-parallelogram plan as numpy computed it before predict.plan's numba kernel: the
# property tests require the kernel's plan to be this one, array for array.
def multi_parallelogram_plan(traversal_faces, prediction_triples, slot_of_decoded, n_slots):
    from coddyac_batch.predict import PredictionPlan
    from coddyac_batch.predict.plan import single_parallelogram_plan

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
