"""The sample that chooses N and q, and the choice itself over it.

The sample depends on the connectivity only (every k-th vertex for the error, the vertices of a
few patches, coded for real, for the bits), so it is known before any trajectory is read and
pass 1 keeps its trajectories on the way; pass 2 projects only them.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace

import numpy as np

from coddyac_batch.codec.ratecontrol.search import choose_basis_and_step, quantization_error
from coddyac_batch.codec.settings import Settings
from coddyac_batch.codec.tasks import coding_task, quantize
from coddyac_batch.pca.storage import StoredBasis, store_basis

#: Patches coded to measure the rate while choosing N and q: about this many vertices. (50 000
#: and 100 000 choose the same N and q on elephant_gallop x4 and x16; the smaller sample takes
#: 0.3-0.5 s less.)
RATE_SAMPLE_VERTICES = 50_000
#: Vertices whose coefficients estimate the quantization error while choosing N and q.
ERROR_SAMPLE_VERTICES = 65_536


def _rate_sample(n_patches: int, n_vertices: int) -> list[int]:
    """Evenly spaced patches holding about RATE_SAMPLE_VERTICES vertices (all when fewer)."""
    stride = max(1, round(n_vertices / RATE_SAMPLE_VERTICES))
    return list(range(0, n_patches, stride))


def samples_every_patch(n_vertices: int) -> bool:
    """Whether the rate sample of a mesh this size is every patch (every cell's rate measured)."""
    return max(1, round(n_vertices / RATE_SAMPLE_VERTICES)) == 1


@dataclass
class RateSample:
    """The vertices that choose N and q: every k-th one for the error, the vertices of a few
    patches (coded for real) for the bits. They depend on the connectivity only, so they are
    known before any trajectory is read, and pass 1 keeps their trajectories on the way.

    mask : (V,) bool, the sampled vertices; ids : their ids, increasing
    error_rows : rows of ``ids`` in the error sample; codings : the rate patches' PatchCoding
    """

    mask: np.ndarray
    ids: np.ndarray
    error_rows: np.ndarray
    codings: list

    def of_cell(self, cell_of: np.ndarray, k: int, codings: list) -> RateSample:
        """The part of the sample in cell ``k`` (``cell_of``: (V,) cell of every vertex), whose
        rate patches are ``codings``."""
        inside = cell_of[self.ids] == k
        rows = np.full(len(self.ids), -1, dtype=np.int64)
        rows[inside] = np.arange(int(inside.sum()))
        error_rows = rows[self.error_rows]
        return RateSample(self.mask & (cell_of == k), self.ids[inside], error_rows[error_rows >= 0], codings)

    @classmethod
    def choose(cls, patch_items, n_patches: int, n_vertices: int, map_fn) -> RateSample:
        sampled = [patch_items[p] for p in _rate_sample(n_patches, n_vertices)]
        known = [owned for _, owned, _ in sampled]
        codings = map_fn(coding_task, sampled, stage="patch traversals (rate sample)",
                         vertices=None if any(o is None for o in known) else sum(map(len, known)))
        stride = max(1, -(-n_vertices // ERROR_SAMPLE_VERTICES))
        mask = np.zeros(n_vertices, dtype=bool)
        mask[::stride] = True
        for g in codings:
            mask[g.owned] = True
        ids = np.flatnonzero(mask)
        return cls(mask, ids, np.searchsorted(ids, np.arange(0, n_vertices, stride)), codings)


class RateControl:
    """N and q from the sample's coefficients (``full``: (sampled vertices, N_max) float32, in
    the unrounded basis), and the basis as it will be stored for any (N, q)."""

    def __init__(self, profile, eig, mean, sample: RateSample, full: np.ndarray, n_vertices: int, rows: int):
        self.profile, self.eig, self.mean = profile, eig, mean
        self.n_vertices, self.rows = n_vertices, rows
        self.codings = sample.codings
        # The error sample stands for all vertices: energies are scaled by its share of them.
        self.share = len(sample.error_rows) / n_vertices
        # Column-major float64: choosing N slices columns, and each slice is then used as it is.
        self.error_sample = np.asfortranarray(full[sample.error_rows], dtype=np.float64)
        # Each sampled patch's coefficients (in its coding order), gathered once for every (N, q).
        self.patch_rows = [np.asfortranarray(full[np.searchsorted(sample.ids, g.owned)], dtype=np.float64)
                           for g in self.codings]
        self.coded_in_sample = sum(len(g.owned) for g in self.codings)
        self._bits: dict[tuple[int, float], int] = {}
        self._coded: dict[tuple[int, float], int] = {}

    def stored_for(self, n: int, step: float) -> StoredBasis:
        basis_budget = quantization_error(self.error_sample[:, :n], step) / self.share * self.rows / self.n_vertices
        return store_basis(self.profile.basis_codec, self.eig.basis(n), self.mean, self.eig.values[:n],
                           self.n_vertices, basis_budget)

    def _coded_bytes(self, n: int, step: float, codings) -> int:
        """Bytes of the sampled patches' residual streams at (N, q) with ``codings`` (one a
        patch, in the order of ``patch_rows``), coded for real on threads: the coder's kernels
        release the GIL."""
        def patch_bytes(job) -> int:
            coding, rows_of_patch = job
            return len(coding.residual_stream(quantize(rows_of_patch[:, :n], step)))

        with ThreadPoolExecutor(max(1, min(len(codings), os.cpu_count() or 1))) as threads:
            return sum(threads.map(patch_bytes, zip(codings, self.patch_rows)))

    def _measure_bits(self, n: int, step: float) -> int:
        """Bits of the parts of the archive that (N, q) decide: the sampled patches' bytes scaled
        to every vertex, and the basis as it would be stored. Cached: searches for a bit budget
        ask again and again."""
        if (n, step) not in self._bits:
            self._coded[(n, step)] = self._coded_bytes(n, step, self.codings)
            self._bits[(n, step)] = round(8 * self._coded[(n, step)] * self.n_vertices / self.coded_in_sample) + \
                self.stored_for(n, step).bits
        return self._bits[(n, step)]

    def _basis_share(self) -> float:
        # Rounding the basis costs bits per basis value (3F per vector), rounding coefficients
        # per vertex (V per vector): at the rate optimum their errors stand in the ratio 3F : V.
        return self.rows / (self.rows + self.n_vertices) if self.profile.basis_codec == "quantized" else 0.0

    def search(self, budget: float, settings: Settings) -> tuple[int, float, int]:
        """(N, q) meeting a squared-error ``budget`` with the fewest bits, and those bits."""
        n, step = choose_basis_and_step(self.eig.values * self.share, self.error_sample, budget * self.share,
                                        self._measure_bits, basis_size=settings.basis_size, step=settings.step,
                                        coefficient_share=1.0 - self._basis_share())
        return n, step, self._measure_bits(n, step)

    def weighted_and_plain_bytes(self, n: int, step: float) -> tuple[int, int]:
        """Bytes of the sampled patches at (N, q) with the adaptive parallelogram weights
        ("weighted-parallelogram") and with their plain average ("multi-parallelogram", the same
        plan with the weights off): where motion has few coefficients to learn from the weights
        may not pay, and the header then names the average. Equal where no plan adapts."""
        self._measure_bits(n, step)  # the sample's bytes with the weights, cached
        weighted = self._coded[(n, step)]
        if not any(g.plan.adaptive for g in self.codings):
            return weighted, weighted
        plain = [replace(g, plan=replace(g.plan, adaptive=False)) for g in self.codings]
        return weighted, self._coded_bytes(n, step, plain)

    def release(self, n: int) -> None:
        """Only the chosen size sets basis steps from now on: let the rest of the sample go."""
        self.error_sample = self.error_sample[:, :n].copy(order="F")
        self.patch_rows = self.codings = None
        self._bits, self._coded = {}, {}
