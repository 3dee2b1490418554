"""Prediction of quantized PCA coefficients, shared by the encoder and the decoder.

Both sides build the same :class:`PredictionPlan` from the decoded connectivity, and both run the
same integer predictor, so the decoder reproduces the encoder's predictions bit for bit.
"""

from .plan import (PredictionPlan, coding_slots, multi_parallelogram_plan, plan_for,
                   single_parallelogram_plan)
from .codec import residuals_from_coefficients, coefficients_from_residuals

__all__ = [
    "PredictionPlan", "coding_slots", "single_parallelogram_plan", "multi_parallelogram_plan", "plan_for",
    "residuals_from_coefficients", "coefficients_from_residuals",
]
