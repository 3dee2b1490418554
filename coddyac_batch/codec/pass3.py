"""Pass 3 of the encoder, for one temporal segment: every cell's coefficients refitted to its
stored basis, quantized and written to a scratch for the patch coding, and the error measured
(the rate policy, :mod:`coddyac_batch.codec.ratecontrol.policy`, decides whether to run it again).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from coddyac_batch import metrics
from coddyac_batch.archive import ArchiveBuilder
from coddyac_batch.codec.ratecontrol import policy
from coddyac_batch.codec.ratecontrol.policy import LevelOption, tightened_steps
from coddyac_batch.codec.settings import Settings
from coddyac_batch.codec.tasks import final_pass_to_scratch
from coddyac_batch.errors import InputError
from coddyac_batch.storage.scratch import CoefficientScratch, ScratchRows, row_starts


@dataclass
class Pass3Result:
    """One pass 3: every cell's stored basis, the choice it ran with, its error (weighed as the
    segment's frames weigh), the partials by frame group (None for a whole sequence), and
    ``rows_of(p)``, patch p's coefficients for its coding task."""

    stored: list
    choice: list
    error: dict
    partials: list | None
    rows_of: object


class Pass3:
    """Pass 3 of one segment: refit to the stored bases, quantize, measure the error. Its
    coefficients go to a scratch, one per attempt (numbered by ``attempts``, a counter the whole
    segment shares), so a resumed job never mixes two steps' values. ``weights``: the segment's
    share of each of its frames (None: a whole sequence, its error over every frame)."""

    def __init__(self, source, spans, option: LevelOption, settings: Settings, map_fn, builder: ArchiveBuilder,
                 scratch_root: str, attempts, weights: np.ndarray | None):
        self.source, self.spans, self.option, self.settings = source, spans, option, settings
        self.map_fn, self.builder, self.scratch_root, self.attempts = map_fn, builder, scratch_root, attempts
        self.groups, self.group_weights = frame_groups(weights)

    def run(self, choice: list, budget: float, target_kg: float | None) -> Pass3Result:
        """Pass 3, tightening every cell's step while it misses ``target_kg`` (None: a bit
        target, which the error does not steer)."""
        rates, parts, settings = self.option.rates, self.option.parts, self.settings
        auto_step = settings.step is None and target_kg is not None
        one_cell = self.option.n_cells == 1
        for _ in range(8):
            stored = rates.stored_for(choice)
            scratch = CoefficientScratch(f"{self.scratch_root}/{next(self.attempts)}", self.builder.storage_options)
            items = [(c, (a, b), parts.owner[a:b], None if one_cell else self.option.cell_of[a:b])
                     for c, (a, b) in enumerate(self.spans)]
            task = functools.partial(final_pass_to_scratch, self.source, scratch=scratch, n_patches=parts.n_patches,
                                     bases=[(s.basis, s.mean) for s in stored], steps=[q for _, q in choice],
                                     frame_groups=self.groups)
            results = self.map_fn(task, items, stage="quantization and error (pass 3)",
                                  vertices=self.source.n_vertices)
            counts = np.stack([r[0] for r in results])
            itemsizes = np.array([r[1] for r in results], dtype=np.int64)
            width = max(n for n, _ in choice)

            starts = row_starts(counts)

            def rows_of(p, scratch=scratch, counts=counts, itemsizes=itemsizes, width=width, starts=starts):
                return ScratchRows(scratch, p, counts, itemsizes, width, starts)
            if self.groups is None:
                partials = None
                error = metrics.error_aggregate(metrics.error_combine(r[-1] for r in results))
            else:
                partials = [metrics.error_combine(group) for group in zip(*(r[-1] for r in results))]
                error = metrics.error_over_frames(partials, self.group_weights)
            results = None
            # Tighten the steps until the target holds, unless the user fixed them.
            if not auto_step:
                break
            tighter = tightened_steps(rates, choice, error, target_kg, budget)
            if tighter is None:
                break
            choice = tighter
        return Pass3Result(stored, choice, error, partials, rows_of)


def frame_groups(weights: np.ndarray | None) -> tuple[list | None, list | None]:
    """Pass 3's frame groups of a segment and their weights: the run of frames it alone holds
    (weight 1), then each frame it shares, alone (None, None: a whole sequence)."""
    if weights is None:
        return None, None
    own = np.flatnonzero(weights == 1.0)
    groups = [(int(own[0]), int(own[-1]) + 1)]
    shared = [int(f) for f in np.flatnonzero(weights != 1.0)]
    return groups + [(f, f + 1) for f in shared], [1.0] + [float(weights[f]) for f in shared]


def meet_max_error(passes: Pass3, choice: list, budget: float, scale: float, result: Pass3Result,
                    peak: float) -> Pass3Result:
    """Lower the error budget until no vertex is farther than ``settings.max_error`` from its
    original, as pass 3 measures it (what the decoder rebuilds, to within float32 rounding: the
    measure must leave MAX_ERROR_MARGIN of the bound). Each attempt chooses N and q of every
    cell for the lower budget and runs pass 3 again. ``result`` is the first attempt's; returns
    the one that meets the bound."""
    settings, rates = passes.settings, passes.option.rates
    bound = policy.max_error_bound(settings.max_error, peak)
    for _ in range(policy.MAX_ERROR_ATTEMPTS):
        if result.error["max_error"] <= bound:
            rates.release(result.choice)
            return result
        # The largest distance shrinks more slowly than the total error: aim below the ratio.
        budget *= min(0.5, (bound / result.error["max_error"]) ** 2)
        choice = rates.search(budget, settings)[0]
        result = passes.run(choice, budget, 100.0 * math.sqrt(budget / scale))
    error = result.error
    if error["max_error"] <= bound:
        rates.release(result.choice)
        return result
    sizes = "/".join(str(n) for n, _ in result.choice)
    raise InputError(f"max error {settings.max_error:g} not reached in {policy.MAX_ERROR_ATTEMPTS} attempts (the "
                     f"closest: {error['max_error']:g} at KG {error['kg']:.4g} with N={sizes}; a vertex whose motion "
                     f"needs every one of the {3 * passes.source.n_frames} basis vectors cannot be bounded closer)")
