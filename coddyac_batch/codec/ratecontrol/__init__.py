"""Choosing the basis size N and the step q for a target KG error: the search over (N, q)
(:mod:`.search`) and the sample of vertices and patches it measures (:mod:`.sample`)."""

from coddyac_batch.codec.ratecontrol.search import (
                     STEP_GRID,
                     choose_basis_and_step,
                     grid_index,
                     grid_step,
                     quantization_error,
                     step_for_budget,
)

__all__ = ["STEP_GRID", "choose_basis_and_step", "grid_index", "grid_step", "quantization_error",
           "step_for_budget"]
