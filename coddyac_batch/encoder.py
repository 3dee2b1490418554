"""The CoDDyaC encoder (paper section 3, steps 1 to 6), as passes over chunks of vertices.

1. trajectories as columns of a 3F x V matrix (never formed whole: chunks of vertices);
2. PCA: the 3F x 3F Gram matrix accumulated chunk by chunk, eigen-decomposed;
3. each vertex's coefficients in the first N eigenvectors;
4. EdgeBreaker traversal of the connectivity; each new vertex predicted from decoded ones;
5. residuals quantized (on the integer lattice, so decoded values replace the originals) and
   arithmetic coded;
6. the basis stored.

The encoder reads its input only through ``source.read(start, stop)`` (every frame of a vertex
range) and runs every per-chunk and per-patch step through ``map_fn(function, items, stage=...,
vertices=...)``: :func:`tasks.serial_map` here, a dask map in ``pipelines/`` (the kernels never
see dask). Partial results are combined in chunk order, so the archive's bytes do not depend on
the scheduler.

The passes: code the connectivity and vertex order of the whole mesh, cut the faces as the decoder
restores them into patches, for every level of cells weighed (one basis, or a basis per patch of
2, 4, .. patches: :mod:`coddyac_batch.patches.cells`), and pick the samples that choose N and q
(from the faces alone); pass 1 sums a Gram matrix per leaf cell and keeps the samples'
trajectories; every cell's Gram matrix is decomposed and pass 2 projects the sample on it; the
level and every cell's N and q are chosen; pass 3 refits, quantizes and measures the error; then
every patch is coded.
What passes from task to task goes through scratches beside the archive
(:mod:`coddyac_batch.storage.scratch`) and each patch task writes its own part of the archive, so
no process holds anything the size of the mesh's trajectories or coefficients.
"""

from __future__ import annotations

import functools
import itertools
import math
import tempfile
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import connectivity, metrics
from .archive import FORMAT_VERSION, ArchiveBuilder, ArchiveContents, read_archive
from .archive.blob import patch_index
from .io import Animation, AnimationSource
from .patches import Partition, code_connectivity, mesh_patches, partition
from .patches.cells import CellLevel, cell_levels, leaf_count
from .pca import gram_combine
from .pca.gram import centered_energy
from .pca.storage import join_bases
from .ratecontrol import grid_index, grid_step
from .ratecontrol.cells import CellRates
from .ratecontrol.sample import RateControl, RateSample, samples_every_patch
from .storage.remote import remove_location
from .storage.scratch import CoefficientScratch, ScratchRows, TrajectoryScratch
from .settings import PROFILES, Settings
from .tasks import blob_task, eigen_task, final_pass_to_scratch, gram_pass, projection_pass, serial_map
from .errors import InputError
from .validate import check_scale

#: Most basis vectors considered when choosing N.
MAX_BASIS = 256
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
#: Consecutive read chunks one Gram task sums at most (bounds the partial results held at once).
GRAM_RUN = 16
#: Gram tasks made at least (when there are that many chunks), so that workers share them evenly.
GRAM_MIN_TASKS = 8
@dataclass
class EncodeResult:
    """The archive contents and what was measured while encoding.

    Attributes
    ----------
    contents : ArchiveContents
    error : dict with kg, mse, max_error measured against the input
    """

    contents: ArchiveContents
    error: dict


def _gram_runs(chunks):
    """Consecutive runs of at most GRAM_RUN chunks, as even as possible and at least
    GRAM_MIN_TASKS of them (when there are that many chunks), so no worker waits on a long one."""
    n_runs = min(len(chunks), max(-(-len(chunks) // GRAM_RUN), GRAM_MIN_TASKS))
    bounds = np.linspace(0, len(chunks), n_runs + 1).round().astype(int)
    return [chunks[a:b] for a, b in zip(bounds[:-1], bounds[1:])]


def encode(vertices: np.ndarray, faces: np.ndarray, settings: Settings = Settings()) -> EncodeResult:
    """Compress an animation held in memory: (F, V, 3) float32 vertices, (T, 3) int64 faces.

    The same passes as every other job (:func:`encode_source`), into a temporary archive whose
    contents come back with their patch blobs in memory."""
    with tempfile.TemporaryDirectory(prefix="coddyac-") as scratch:
        builder = ArchiveBuilder(Path(scratch) / "archive.zarr")
        source = AnimationSource(Animation(vertices=vertices, faces=faces, source="input"))
        result = encode_source(source, settings, serial_map, builder)
        builder.finish(result.contents)
        contents = read_archive(builder.root)
        contents.patches = [contents.patches[p] for p in range(len(contents.patches))]
        contents.path = None
    return EncodeResult(contents, result.error)


def _largest_useful_basis(eig, budget: float, rows: int) -> int:
    """Past the size where truncation leaves under 2% of the error budget, more basis vectors
    cannot pay for themselves: consider a few beyond it, no more (at most MAX_BASIS)."""
    tails = np.concatenate([np.cumsum(eig.values[::-1])[::-1], [0.0]])
    enough = int(np.argmax(tails <= 0.02 * budget))
    return max(1, min(rows, MAX_BASIS, enough + 8))


def _chunk_rows(sampled: np.ndarray, spans) -> list[np.ndarray]:
    """The sampled vertices of every chunk, chunk-relative."""
    return [np.flatnonzero(sampled[a:b]) for a, b in spans]


@dataclass
class _Option:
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


def _options(levels, n_vertices: int, faces: np.ndarray, predictor: str, map_fn) -> list[_Option]:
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
        options.append(_Option(level, parts, items, sample, cell_of, cell_patches))
    return options


def _cell_grams(option: _Option, leaf_grams: list, n_leaves: int) -> list:
    """The Gram partial of every cell of ``option``: the runs of leaves it is the union of."""
    per_cell = n_leaves // option.n_cells
    return [gram_combine(leaf_grams[k * per_cell:(k + 1) * per_cell]) for k in range(option.n_cells)]


def _cell_rates(option: _Option, decomposed: list, profile, settings: Settings, lowest: float, spans, kept,
                mask: np.ndarray, samples, map_fn, n_vertices: int, rows: int) -> CellRates:
    """Pass 2 for one level: the kept trajectories (of the vertices in ``mask``, every level's
    sample) projected on every cell's eigenbasis (``decomposed``: (Eigenbasis, mean) a cell),
    and the rate control of each cell."""
    counts = np.bincount(option.cell_of, minlength=option.n_cells)
    eigs, means = [eig for eig, _ in decomposed], [mean for _, mean in decomposed]
    n_max = []
    for k, eig in enumerate(eigs):
        # No more basis vectors than the motion has directions: past its numerical rank an
        # eigenvector is rounding noise, whose stored copy may round to nothing.
        cell_lowest = lowest * max(int(counts[k]), 1) / n_vertices
        n_max.append(min(settings.basis_size or _largest_useful_basis(eig, cell_lowest, rows), eig.rank))
    bases = [(eig.basis(n), mean) for eig, n, mean in zip(eigs, n_max, means)]
    sampled = _chunk_rows(mask, spans)
    items = [(chunk, None if option.n_cells == 1 else option.cell_of[spans[chunk][0] + sampled[chunk]])
             for chunk in kept]
    full = np.concatenate(map_fn(functools.partial(projection_pass, bases=bases, samples=samples), items,
                                 stage="projection (pass 2)", vertices=int(mask.sum())))
    ids = np.flatnonzero(mask)
    rates = []
    for k in range(option.n_cells):
        codings = [g for g in option.sample.codings if option.n_cells == 1 or
                   (len(g.owned) and option.cell_of[g.owned[0]] == k)]
        sample = option.sample if option.n_cells == 1 else option.sample.of_cell(option.cell_of, k, codings)
        cell_full = full[np.searchsorted(ids, sample.ids), :n_max[k]]
        rates.append(RateControl(profile, eigs[k], means[k] if profile.subtract_mean else None, sample,
                                 cell_full, int(counts[k]), rows))
    return CellRates(rates, [int(c) for c in counts])


def encode_source(source, settings: Settings, map_fn, builder: ArchiveBuilder) -> EncodeResult:
    """Compress an animation read by vertex ranges into the archive ``builder`` makes.

    Parameters
    ----------
    source : object with ``n_frames``, ``n_vertices``, ``faces`` ((T, 3) int64, validated) and
        ``read(start, stop) -> (F, stop - start, 3) float32`` (validated)
    settings : Settings
    map_fn : callable (function, items, stage=name, vertices=count) -> list of results in
        order; runs the per-chunk and per-patch steps (:func:`tasks.serial_map`, or a dask map in
        ``pipelines/``), told each stage's name and the vertices its items cover for the log
    builder : ArchiveBuilder; the patch tasks write their blobs into it, and what passes between
        tasks goes through scratches beside it; ``builder.finish(result.contents)`` completes it

    Returns
    -------
    EncodeResult, its contents without the blobs
    """
    profile = PROFILES[settings.profile]
    frames, n_vertices, faces = source.n_frames, source.n_vertices, np.asarray(source.faces, np.int64)
    rows = 3 * frames
    spans = [(a, min(n_vertices, a + settings.read_vertices)) for a in range(0, n_vertices, settings.read_vertices)]
    leaves = leaf_count(n_vertices, frames, -(-n_vertices // settings.patch_vertices),
                        profile.cell_bases and samples_every_patch(n_vertices), settings.max_cells)
    # The mesh is coded whole; both sides cut the faces the decoder restores into patches. The
    # cells depend on the vertex graph only (FORMAT.md section 5): they are cut from the input's
    # faces on a thread while the connectivity is coded, then the restored faces are assigned to
    # them. The vertex order is coded on that thread next, while the passes read the input:
    # nothing needs its stream before the choice of N and q.
    side = ThreadPoolExecutor(1, thread_name_prefix="coddyac-mesh")
    try:
        levels = side.submit(cell_levels, n_vertices, faces, settings.patch_vertices, leaves)
        connectivity_stream, faces, decoded_to_original = code_connectivity(faces, n_vertices)
        order_stream = side.submit(connectivity.encode_vertex_order, decoded_to_original, n_vertices)
        decoded_to_original = None
        levels = levels.result()
    finally:
        side.shutdown(wait=False)
    options = _options(levels, n_vertices, faces, profile.predictor, map_fn)
    n_leaves = levels[-1].cells
    leaf_of = levels[-1].bisection if n_leaves > 1 else None
    mask = np.logical_or.reduce([option.sample.mask for option in options])
    samples = TrajectoryScratch(f"{builder.root}/scratch/sample", builder.storage_options)

    # Pass 1: the Gram matrix of every leaf cell, and the sampled trajectories.
    items = [(c, span, r, None if leaf_of is None else leaf_of[span[0]:span[1]])
             for c, (span, r) in enumerate(zip(spans, _chunk_rows(mask, spans)))]
    results = map_fn(functools.partial(gram_pass, source, samples=samples, leaves=n_leaves), _gram_runs(items),
                     stage="Gram matrix (pass 1)", vertices=n_vertices)
    # Every leaf holds a vertex (a bisection cell is never empty), so some run summed it.
    leaf_grams = [gram_combine(r[0][k] for r in results if r[0][k] is not None) for k in range(n_leaves)]
    kept = [k for _, run, _ in results for k in run]
    peak = max((peak for _, _, peak in results), key=lambda p: p[0])
    check_scale(*peak, source.source)
    if settings.max_error is not None:
        _max_error_bound(settings.max_error, peak[0])
    results = None
    part = gram_combine(leaf_grams)
    # The squared error of KG 100 (a bit target's and a max error's budgets are scaled from it).
    scale = max(centered_energy(part), 0.0)
    budget = (settings.target_kg / 100.0) ** 2 * scale
    if scale <= 0:
        # A sequence that never leaves its centroids: any error is infinite KG; aim for tiny.
        budget = 1e-12 * max(float(np.trace(part.gram)), 1e-30)
        scale = budget / (settings.target_kg / 100.0) ** 2

    # Pass 2, for every level: each cell's coefficients of the sample in its unrounded basis,
    # enough of them to choose N. (A bit target or a max error considers every size the lowest
    # budget it may reach could use.)
    lowest = budget
    if settings.target_bpvf is not None:
        lowest = (LOWEST_KG / 100.0) ** 2 * scale
    elif settings.max_error is not None:
        lowest = budget * 0.5 ** MAX_ERROR_ATTEMPTS
    grams = [_cell_grams(option, leaf_grams, n_leaves) for option in options]
    decomposed = iter(map_fn(functools.partial(eigen_task, center=profile.subtract_mean),
                             [g for level in grams for g in level], stage="eigenbases"))
    for option in options:
        option.rates = _cell_rates(option, [next(decomposed) for _ in range(option.n_cells)], profile, settings,
                                   lowest, spans, kept, mask, samples, map_fn, n_vertices, rows)
    kept = leaf_grams = grams = decomposed = None
    mesh_streams = {"connectivity": connectivity_stream, "order": order_stream.result()}
    option, choice, budget = _choose_option(options, settings, mesh_streams, budget, lowest, scale,
                                            n_vertices * frames, source.source)
    options = None
    rates, parts, patch_items = option.rates, option.parts, option.patch_items

    predictor = profile.predictor
    if predictor == "weighted-parallelogram" and not rates.adaptive_weights_pay(choice):
        predictor = "multi-parallelogram"
        patch_items = [(faces_p, owned, predictor) for faces_p, owned, _ in patch_items]

    # Pass 3, then every patch coded, each task loading its own coefficients from the scratch.
    attempts = itertools.count()
    kg_target = settings.target_kg if settings.target_bpvf is None else None
    if settings.max_error is None:
        rates.release(choice)
    stored, choice, error, rows_of = _quantize_all(source, spans, option, settings, choice, budget, map_fn,
                                                   builder, attempts, kg_target)
    if settings.max_error is not None:
        choice, (stored, error, rows_of) = _meet_max_error(source, spans, option, settings, choice, budget, scale,
                                                           map_fn, builder, attempts, (stored, error, rows_of),
                                                           peak[0])
    option.rates = rates = None
    writer = builder.start(parts.n_patches)
    cell_of_patch = np.repeat(np.arange(len(choice)), option.cell_patches)
    blobs = [(p, *item, rows_of(p), choice[cell_of_patch[p]][0], writer) for p, item in enumerate(patch_items)]
    lengths = map_fn(blob_task, blobs, stage="patch coding", vertices=n_vertices)
    remove_location(f"{builder.root}/scratch", builder.storage_options)
    header = {
        "format_version": FORMAT_VERSION,
        "profile": profile.name,
        "frames": int(frames),
        "vertices": int(n_vertices),
        "triangles": int(len(faces)),
        "basis_size": int(max(n for n, _ in choice)),
        "cells": [[int(count), int(n), float(q)] for count, (n, q) in zip(option.cell_patches, choice)],
        "basis_codec": profile.basis_codec,
        "predictor": predictor,
        "mean": profile.subtract_mean,
        "chunk_vertices": int(option.level.chunk_vertices),
        "patches": int(parts.n_patches),
        "error": {k: float(v) for k, v in error.items()},
        "target": settings.target(),
    }
    basis_streams, basis_arrays = join_bases(stored)
    streams = {**mesh_streams, "patch_index": patch_index(lengths), **basis_streams}
    contents = ArchiveContents(header=header, streams=streams, basis=basis_arrays.get("basis"),
                               mean=basis_arrays.get("mean"))
    return EncodeResult(contents, error)


def _choose_option(options: list[_Option], settings: Settings, mesh_streams: dict, budget: float, lowest: float,
                   scale: float, vertex_frames: int, where: str) -> tuple[_Option, list, float]:
    """The level of cells, its choice of (N, q) a cell and the error budget: for a bit target,
    the level reaching the smallest error in the bits; else the fewest bits at ``budget``
    (ties: fewer cells)."""
    best = None
    if settings.target_bpvf is not None:
        least = math.inf
        for option in options:
            fixed = _fixed_bits(mesh_streams, option.parts.n_patches)
            room = (settings.target_bpvf * vertex_frames - fixed) / (1 + ZSTD_FRAMING)
            fewest = option.rates.search(scale, settings)[1]
            least = min(least, (fewest * (1 + ZSTD_FRAMING) + fixed) / vertex_frames)
            if fewest > room:
                continue
            choice, found = option.rates.search_for_bits(room, settings, lowest, scale)
            if best is None or found < best[2]:
                best = (option, choice, found)
        if best is None:
            raise InputError(f"{where}: {settings.target_bpvf:g} bpvf is too few: the mesh, its vertex order and "
                             f"the smallest coefficients take {least:.4g} bpvf")
        return best
    for option in options:
        choice, bits = option.rates.search(budget, settings)
        total = bits * (1 + ZSTD_FRAMING) + PATCH_FRAMING_BITS * option.parts.n_patches
        if best is None or total < best[2]:
            best = (option, choice, total)
    return best[0], best[1], budget


def _quantize_all(source, spans, option: _Option, settings: Settings, choice: list, budget: float, map_fn,
                  builder: ArchiveBuilder, attempts, target_kg: float | None):
    """Pass 3: refit to the stored bases, quantize, measure the error; tighten every cell's
    step if it missed ``target_kg`` (None: a bit target, which the error does not steer).
    Returns (every cell's stored basis, the choice, error, rows_of(p) giving patch p's
    coefficients for its task). The coefficients go to a scratch beside the archive, one per
    attempt (numbered by ``attempts``, a counter the whole encoding shares), so a resumed job
    never mixes two steps' values."""
    rates, parts = option.rates, option.parts
    auto_step = settings.step is None and target_kg is not None
    one_cell = option.n_cells == 1
    for _ in range(8):
        stored = rates.stored_for(choice)
        scratch = CoefficientScratch(f"{builder.root}/scratch/{next(attempts)}", builder.storage_options)
        items = [(c, (a, b), parts.owner[a:b], None if one_cell else option.cell_of[a:b])
                 for c, (a, b) in enumerate(spans)]
        task = functools.partial(final_pass_to_scratch, source, scratch=scratch, n_patches=parts.n_patches,
                                 bases=[(s.basis, s.mean) for s in stored], steps=[q for _, q in choice])
        results = map_fn(task, items, stage="quantization and error (pass 3)", vertices=source.n_vertices)
        counts = np.stack([r[0] for r in results])
        itemsizes = np.array([r[1] for r in results], dtype=np.int64)
        width = max(n for n, _ in choice)

        def rows_of(p, scratch=scratch, counts=counts, itemsizes=itemsizes, width=width):
            return ScratchRows(scratch, p, counts, itemsizes, width)
        error = metrics.error_aggregate(metrics.error_combine(r[-1] for r in results))
        results = None
        # Rounding the basis makes the error model only nearly exact: tighten the steps until
        # the target holds (unless the user fixed them, or a fixed N alone misses the target).
        if not auto_step:
            break
        excess = _excess(error, target_kg, budget, rates.rows * rates.n_vertices)
        if excess <= 1.0 or rates.truncation_error(choice) >= budget:
            break
        choice = [(n, grid_step(grid_index(q * 0.97 / excess))) for n, q in choice]
    return stored, choice, error, rows_of


def _meet_max_error(source, spans, option: _Option, settings: Settings, choice: list, budget: float, scale: float,
                    map_fn, builder: ArchiveBuilder, attempts, result: tuple, peak: float):
    """Lower the error budget until no vertex is farther than ``settings.max_error`` from its
    original, as pass 3 measures it (what the decoder rebuilds, to within float32 rounding: the
    measure must leave MAX_ERROR_MARGIN of the bound). Each attempt chooses N and q of every
    cell for the lower budget and runs pass 3 again. ``result`` is the first attempt's
    (stored, error, rows_of); returns (the choice, the result that meets the bound)."""
    bound = _max_error_bound(settings.max_error, peak)
    rates = option.rates
    for _ in range(MAX_ERROR_ATTEMPTS):
        error = result[1]
        if error["max_error"] <= bound:
            rates.release(choice)
            return choice, result
        # The largest distance shrinks more slowly than the total error: aim below the ratio.
        budget *= min(0.5, (bound / error["max_error"]) ** 2)
        choice = rates.search(budget, settings)[0]
        stored, choice, error, rows_of = _quantize_all(source, spans, option, settings, choice, budget, map_fn,
                                                       builder, attempts, 100.0 * math.sqrt(budget / scale))
        result = (stored, error, rows_of)
    error = result[1]
    if error["max_error"] <= bound:
        rates.release(choice)
        return choice, result
    sizes = "/".join(str(n) for n, _ in choice)
    raise InputError(f"max error {settings.max_error:g} not reached in {MAX_ERROR_ATTEMPTS} attempts (the "
                     f"closest: {error['max_error']:g} at KG {error['kg']:.4g} with N={sizes}; a vertex whose motion "
                     f"needs more than {MAX_BASIS} basis vectors cannot be bounded closer)")


def _max_error_bound(max_error: float, peak: float) -> float:
    """What pass 3 must measure for ``max_error`` to hold in the decoder's output: the bound less
    its float32 rounding. Refuses a bound within that rounding, before any pass is spent on it."""
    margin = max(max_error * MAX_ERROR_MARGIN, peak * 2.0 ** -20)
    if max_error <= 2 * margin:
        raise InputError(f"max error {max_error:g} is within the float32 rounding of coordinates as large as "
                         f"{peak:g}: no decoder output can promise it")
    return max_error - margin


def _fixed_bits(mesh_streams: dict, n_patches: int) -> int:
    """Bits of an archive that no choice of N and q changes: the mesh's streams, and an estimate
    of the metadata and of the patches' framing."""
    return 8 * sum(len(s) for s in mesh_streams.values()) + METADATA_BITS + PATCH_FRAMING_BITS * n_patches


def _excess(error: dict, target_kg: float, budget: float, values: int) -> float:
    """How far the error overshoots the target, as a ratio of lengths (<= 1: it does not). An
    animation that never leaves its frames' centroids has an infinite KG for any error: there
    the budget it was given, a squared error, is the target."""
    if math.isfinite(error["kg"]):
        return error["kg"] / target_kg
    return math.sqrt(error["mse"] * values / budget)
