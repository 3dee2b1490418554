"""Prediction of quantized PCA coefficients, shared by the encoder and the decoder.

Both sides build the same :class:`PredictionPlan` from the decoded connectivity, and both run the
same integer predictor, so the decoder reproduces the encoder's predictions bit for bit.
"""

from coddyac_batch.predict.codec import coefficients_from_residuals, residuals_from_coefficients
from coddyac_batch.predict.plan import (
                   PredictionPlan,
                   coding_slots,
                   multi_parallelogram_plan,
                   plan_for,
                   single_parallelogram_plan,
)

__all__ = [
    "PredictionPlan", "coding_slots", "single_parallelogram_plan", "multi_parallelogram_plan", "plan_for",
    "residuals_from_coefficients", "coefficients_from_residuals",
]
