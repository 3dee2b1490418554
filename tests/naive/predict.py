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
