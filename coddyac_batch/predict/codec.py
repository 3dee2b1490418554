"""Validated wrappers around the predictor kernels: the one piece of math both sides share."""

from __future__ import annotations

import numpy as np

from coddyac_batch.common.kernels import Kernels
from coddyac_batch.predict.plan import PredictionPlan

_kernels = Kernels("coddyac_batch.predict._kernels")


def _check_plan(plan: PredictionPlan, rows: int) -> None:
    if plan.n_coded != rows:
        raise ValueError(f"plan covers {plan.n_coded} vertices but the array has {rows} rows")
    if len(plan.ptr) != rows + 1 or (len(plan.refs) and (plan.refs.min() < 0)):
        raise ValueError("malformed prediction plan")
    if np.any(plan.den <= 0):
        raise ValueError("prediction denominators must be positive")
    if len(plan.refs):
        owner = np.repeat(np.arange(rows), np.diff(plan.ptr))
        if np.any(plan.refs >= owner):
            raise ValueError("a prediction refers to a vertex not yet decoded")


def _as_matrix(a: np.ndarray, name: str) -> np.ndarray:
    a = np.ascontiguousarray(a, dtype=np.int64)
    if a.ndim != 2:
        raise ValueError(f"{name} must be (vertices, coefficients), got shape {a.shape}")
    return a


def residuals_from_coefficients(quantized: np.ndarray, plan: PredictionPlan) -> np.ndarray:
    """Prediction residuals of quantized coefficients (encoder side).

    Parameters
    ----------
    quantized : (M, N) int64, coefficients / step rounded, in coding order
    plan : PredictionPlan over M coded vertices

    Returns
    -------
    (M, N) int64 residuals
    """
    q = _as_matrix(quantized, "quantized")
    _check_plan(plan, q.shape[0])
    out = np.empty_like(q)
    if plan.adaptive:
        _kernels._weighted(q, plan.ptr, plan.refs, plan.weights, plan.den, out, False)
    else:
        _kernels._residuals(q, plan.ptr, plan.refs, plan.weights, plan.den, out)
    return out


def coefficients_from_residuals(residuals: np.ndarray, plan: PredictionPlan) -> np.ndarray:
    """Quantized coefficients from residuals, in coding order (decoder side); exact inverse of
    :func:`residuals_from_coefficients`."""
    r = _as_matrix(residuals, "residuals")
    _check_plan(plan, r.shape[0])
    out = np.empty_like(r)
    if plan.adaptive:
        _kernels._weighted(r, plan.ptr, plan.refs, plan.weights, plan.den, out, True)
    else:
        _kernels._reconstruct(r, plan.ptr, plan.refs, plan.weights, plan.den, out)
    return out
