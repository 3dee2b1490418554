"""Rate control over the cells of a level (format version 7): each cell's N and q chosen by its
own :class:`RateControl`, the error budget shared so that every cell has the same mean squared
error (the cells' squared errors add up to the archive's, and at one MSE the KG error of the
whole is what the target asks). One cell is the single basis of every earlier version.

A choice is a list of (N, q), one a cell, in cell order.
"""

from __future__ import annotations

import math

import numpy as np

from coddyac_batch.codec.ratecontrol.sample import RateControl
from coddyac_batch.codec.settings import Settings

#: A search for a bit budget narrows the error budget to within this factor (of e^x): 0.5%,
#: so 0.25% in KG, finer than the step grid's 0.27% ratio.
BUDGET_PRECISION = 0.005
#: Bits of the header's entry of each cell past the first ([patches, N, step] in JSON) and of its
#: columns' headers, which the stored basis already counts.
CELL_HEADER_BITS = 8 * 32


class CellRates:
    """The rate controls of a level's cells: ``rates`` (one RateControl a cell) and the
    vertices each cell owns, ``counts``."""

    def __init__(self, rates: list[RateControl], counts: list[int]):
        self.rates, self.counts = rates, counts
        self.n_vertices = sum(counts)
        self.rows = rates[0].rows

    def __len__(self) -> int:
        return len(self.rates)

    def _budgets(self, budget: float) -> list[float]:
        return [budget * count / self.n_vertices for count in self.counts]

    def search(self, budget: float, settings: Settings) -> tuple[list, int]:
        """Every cell's (N, q) for a squared-error ``budget`` over the whole mesh, and their bits."""
        found = [rate.search(b, settings) for rate, b in zip(self.rates, self._budgets(budget))]
        return [(n, q) for n, q, _ in found], sum(bits for _, _, bits in found) + self.header_bits

    @property
    def header_bits(self) -> int:
        return CELL_HEADER_BITS * (len(self.rates) - 1)

    def search_for_bits(self, bits: float, settings: Settings, low: float, high: float) -> tuple[list, float]:
        """The smallest squared-error budget in [low, high] whose choice takes at most ``bits``
        (the caller has checked that ``high``'s does): (choice, budget). The bits fall as the
        budget grows; a bisection of its logarithm to BUDGET_PRECISION finds it."""
        lo, hi = math.log(low), math.log(high)
        while hi - lo > BUDGET_PRECISION:
            mid = 0.5 * (lo + hi)
            if self.search(math.exp(mid), settings)[1] <= bits:
                hi = mid
            else:
                lo = mid
        return self.search(math.exp(hi), settings)[0], math.exp(hi)

    def stored_for(self, choice: list) -> list:
        """Every cell's StoredBasis for ``choice``."""
        return [rate.stored_for(n, q) for rate, (n, q) in zip(self.rates, choice)]

    def truncation_error(self, choice: list) -> float:
        return sum(rate.eig.truncation_error(n) for rate, (n, _) in zip(self.rates, choice))

    def adaptive_weights_pay(self, choice: list) -> bool:
        """Whether the adaptive parallelogram weights code the sampled patches of every cell, at
        ``choice``, in fewer bytes than their plain average."""
        sizes = np.array([rate.weighted_and_plain_bytes(n, q) for rate, (n, q) in zip(self.rates, choice)])
        adaptive = any(g.plan.adaptive for rate in self.rates for g in rate.codings)
        return adaptive and int(sizes[:, 0].sum()) <= int(sizes[:, 1].sum())

    def release(self, choice: list) -> None:
        for rate, (n, _) in zip(self.rates, choice):
            rate.release(n)
