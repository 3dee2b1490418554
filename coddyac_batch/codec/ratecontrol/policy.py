"""The encoder's rate policy: which levels of cells it weighs, each cell's error budget and the
most basis vectors it considers, the level and every cell's (N, q) it chooses, the share of a bit
target a temporal segment is given, and how it tightens the steps when pass 3 measures the error
missing its target (a KG target, or a max error). The encoder (:mod:`coddyac_batch.codec.encoder`)
runs the passes in order and asks this module at each choice; the searches themselves are
:mod:`.cells` and :mod:`.sample`'s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from coddyac_batch.codec.ratecontrol.cells import CellRates
from coddyac_batch.codec.ratecontrol.sample import RateControl, RateSample
from coddyac_batch.codec.ratecontrol.search import grid_index, grid_step
from coddyac_batch.codec.settings import Settings
from coddyac_batch.errors import InputError
from coddyac_batch.patches import Partition, mesh_patches, partition
from coddyac_batch.patches.cells import CellLevel
from coddyac_batch.pca.gram import centered_energy, weighted_energy

#: The lowest KG error a bit target searches down to.
LOWEST_KG = 1e-4

#: A max-error target is met by pass 3's measure with this share of it to spare (the decoder's
#: float32 coefficients and another BLAS may move a vertex by a few units of float rounding).
MAX_ERROR_MARGIN = 2.0 ** -16

#: Attempts (each a pass 3 over the input) at meeting a max-error target.
MAX_ERROR_ATTEMPTS = 12

#: Estimated bits of an archive's metadata (zarr.json files, checksums), each patch's chunk
#: framing, and the zstd framing of the patch rows per coded bit: "other" measured 11.6-14.0
#: kbit with one patch on the shared sets, 600-900 bits more a patch (elephant_gallop cut in 6
#: and 21 patches).
METADATA_BITS = 11_000

PATCH_FRAMING_BITS = 600

ZSTD_FRAMING = 0.002

#: Estimated bits of each temporal segment's entry in the header, its streams' offsets and its
#: basis and mean streams' framing: 6.5 kbit more "other" for 4 segments than for one, measured.
SEGMENT_METADATA_BITS = 2200


@dataclass
class LevelOption:
    """One level of cells the encoder weighs: its partition, patches, rate sample, the cell of
    every vertex (V,) (of its owning patch), every cell's patch count, and its rate controls."""

    level: CellLevel
    parts: Partition
    patch_items: list
    sample: RateSample
    cell_of: np.ndarray
    cell_patches: list
    rates: CellRates | None = None

    @property
    def n_cells(self) -> int:
        return self.level.cells


def level_options(levels, n_vertices: int, faces: np.ndarray, predictor: str, map_fn) -> list[LevelOption]:
    """Every level's partition and rate sample. Level 1 is the one basis over the user's patches;
    a level of K > 1 cells has K patches, one a cell (a level where a patch would own no vertex,
    all of them owned by its neighbours, has a cell with nothing to code and is left out)."""
    options = []
    for level in levels:
        parts = partition(n_vertices, faces, level.chunk_vertices, cells=level.bisection)
        if level.cells > 1 and np.bincount(parts.owner, minlength=level.cells).min() == 0:
            continue
        items = [(*patch, predictor) for patch in mesh_patches(parts, faces)]
        sample = RateSample.choose(items, parts.n_patches, n_vertices, map_fn)
        if level.cells == 1:
            cell_of, cell_patches = np.zeros(n_vertices, dtype=np.int32), [parts.n_patches]
        else:
            cell_of, cell_patches = parts.owner.astype(np.int32), [1] * level.cells
        options.append(LevelOption(level, parts, items, sample, cell_of, cell_patches))
    return options


def largest_useful_basis(eig, budget: float, rows: int) -> int:
    """Past the size where truncation leaves under 2% of the error budget, more basis vectors
    cannot pay for themselves: consider a few beyond it, no more (at most the full basis, 3F:
    a motion of high rank and a low target may need every vector)."""
    tails = np.concatenate([np.cumsum(eig.values[::-1])[::-1], [0.0]])
    enough = int(np.argmax(tails <= 0.02 * budget))
    return max(1, min(rows, enough + 8))


def basis_limits(eigs: list, counts: np.ndarray, settings: Settings, lowest: float, n_vertices: int,
                 rows: int) -> list[int]:
    """The most basis vectors each cell's choice of N considers (``eigs``: its Eigenbasis,
    ``counts``: the vertices it owns), for the lowest error budget the search may reach."""
    n_max = []
    for k, eig in enumerate(eigs):
        # No more basis vectors than the motion has directions: past its numerical rank an
        # eigenvector is rounding noise, whose stored copy may round to nothing.
        cell_lowest = lowest * max(int(counts[k]), 1) / n_vertices
        n_max.append(min(settings.basis_size or largest_useful_basis(eig, cell_lowest, rows), eig.rank))
    return n_max


def cell_rates(option: LevelOption, eigs: list, means: list, full: np.ndarray, ids: np.ndarray,
               counts: np.ndarray, n_max: list, profile, rows: int) -> CellRates:
    """The rate control of each cell of one level, from pass 2's projection ``full`` of the
    sampled vertices ``ids`` (every level's sample) on every cell's eigenbasis (``eigs``, and
    the ``means`` it was centred on)."""
    rates = []
    for k in range(option.n_cells):
        codings = [g for g in option.sample.codings if option.n_cells == 1 or
                   (len(g.owned) and option.cell_of[g.owned[0]] == k)]
        sample = option.sample if option.n_cells == 1 else option.sample.of_cell(option.cell_of, k, codings)
        cell_full = full[np.searchsorted(ids, sample.ids), :n_max[k]]
        rates.append(RateControl(profile, eigs[k], means[k] if profile.subtract_mean else None, sample,
                                 cell_full, int(counts[k]), rows))
    return CellRates(rates, [int(c) for c in counts])


def error_budgets(settings: Settings, part, weights: np.ndarray | None) -> tuple[float, float, float]:
    """A segment's error scale, budget and lowest budget, from its Gram partial ``part``:
    ``scale`` is the squared error of KG 100 (a bit target's and a max error's budgets are
    scaled from it), ``budget`` the target KG's, and ``lowest`` the least a bit target or a max
    error may search down to (pass 2 considers every size it could use). A segment's frames weigh
    by its share of them (``weights``; None: a whole sequence)."""
    scale = max(centered_energy(part) if weights is None else weighted_energy(part, weights), 0.0)
    budget = (settings.target_kg / 100.0) ** 2 * scale
    if scale <= 0:
        # A sequence that never leaves its centroids: any error is infinite KG; aim for tiny.
        budget = 1e-12 * max(float(np.trace(part.gram)), 1e-30)
        scale = budget / (settings.target_kg / 100.0) ** 2
    lowest = budget
    if settings.target_bpvf is not None:
        lowest = (LOWEST_KG / 100.0) ** 2 * scale
    elif settings.max_error is not None:
        lowest = budget * 0.5 ** MAX_ERROR_ATTEMPTS
    return scale, budget, lowest


def segment_settings(settings: Settings, n_frames: int, coded_frames: int) -> Settings:
    """The settings every temporal segment of a sequence of ``n_frames`` is coded with: a bit
    target's bits shared out over the ``coded_frames`` its segments code (a frame two segments
    share counts for each)."""
    if settings.target_bpvf is None:
        return settings
    return replace(settings, target_bpvf=settings.target_bpvf * n_frames / coded_frames)


class TooFewBits(InputError):
    """A bit target below what the mesh and the smallest coefficients take (``least`` bpvf)."""

    def __init__(self, message: str, least: float):
        super().__init__(message)
        self.least = least


def choose_level(options: list[LevelOption], settings: Settings, mesh_bytes: int, budget: float, lowest: float,
                   scale: float, vertex_frames: int, where: str,
                   mesh_share: float = 1.0) -> tuple[LevelOption, list, float]:
    """The level of cells, its choice of (N, q) a cell and the error budget: for a bit target,
    the level reaching the smallest error in the bits; else the fewest bits at ``budget``
    (ties: fewer cells)."""
    best = None
    if settings.target_bpvf is not None:
        least = math.inf
        for option in options:
            fixed = fixed_bits(mesh_bytes, option.parts.n_patches, mesh_share)
            room = (settings.target_bpvf * vertex_frames - fixed) / (1 + ZSTD_FRAMING)
            fewest = option.rates.search(scale, settings)[1]
            least = min(least, (fewest * (1 + ZSTD_FRAMING) + fixed) / vertex_frames)
            if fewest > room:
                continue
            choice, found = option.rates.search_for_bits(room, settings, lowest, scale)
            if best is None or found < best[2]:
                best = (option, choice, found)
        if best is None:
            raise TooFewBits(f"{where}: {settings.target_bpvf:g} bpvf is too few: the mesh, its vertex order and "
                              f"the smallest coefficients take {least:.4g} bpvf", least)
        return best
    for option in options:
        choice, bits = option.rates.search(budget, settings)
        total = bits * (1 + ZSTD_FRAMING) + PATCH_FRAMING_BITS * option.parts.n_patches
        if best is None or total < best[2]:
            best = (option, choice, total)
    return best[0], best[1], budget


def tightened_steps(rates: CellRates, choice: list, error: dict, target_kg: float, budget: float) -> list | None:
    """Every cell's step tightened where pass 3's ``error`` misses ``target_kg`` (rounding the
    basis makes the error model only nearly exact); None where the target holds, or where the
    basis sizes of ``choice`` alone miss it (a finer step cannot help)."""
    excess = error_excess(error, target_kg, budget, rates.rows * rates.n_vertices)
    if excess <= 1.0 or rates.truncation_error(choice) >= budget:
        return None
    return [(n, grid_step(grid_index(q * 0.97 / excess))) for n, q in choice]


def max_error_bound(max_error: float, peak: float) -> float:
    """What pass 3 must measure for ``max_error`` to hold in the decoder's output: the bound less
    its float32 rounding. Refuses a bound within that rounding, before any pass is spent on it."""
    margin = max(max_error * MAX_ERROR_MARGIN, peak * 2.0 ** -20)
    if max_error <= 2 * margin:
        raise InputError(f"max error {max_error:g} is within the float32 rounding of coordinates as large as "
                         f"{peak:g}: no decoder output can promise it")
    return max_error - margin


def fixed_bits(mesh_bytes: int, n_patches: int, mesh_share: float = 1.0) -> float:
    """Bits of an archive that no choice of N and q changes: the mesh's ``mesh_bytes``, and an estimate
    of the metadata and of the patches' framing (a segment is charged ``mesh_share`` of what
    the archive holds once)."""
    once = 8 * mesh_bytes + METADATA_BITS
    if mesh_share == 1.0:
        return once + PATCH_FRAMING_BITS * n_patches
    return mesh_share * once + SEGMENT_METADATA_BITS + PATCH_FRAMING_BITS * n_patches


def error_excess(error: dict, target_kg: float, budget: float, values: int) -> float:
    """How far the error overshoots the target, as a ratio of lengths (<= 1: it does not). An
    animation that never leaves its frames' centroids has an infinite KG for any error: there
    the budget it was given, a squared error, is the target."""
    if math.isfinite(error["kg"]):
        return error["kg"] / target_kg
    return math.sqrt(error["mse"] * values / budget)

