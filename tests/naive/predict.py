"""Slow pure-Python reference of the integer predictor, for tests."""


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
