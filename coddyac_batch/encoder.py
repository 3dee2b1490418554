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
restores them into patches and pick the sample that chooses N and q (from the faces alone);
pass 1 sums the Gram matrix and keeps the sample's trajectories; pass 2 projects the sample;
N and q are chosen; pass 3 refits, quantizes and measures the error; then every patch is coded.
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

from . import metrics
from .archive import FORMAT_VERSION, ArchiveBuilder, ArchiveContents, read_archive
from .archive.blob import patch_index
from .io import Animation, AnimationSource
from .patches import bisection_cells, code_mesh, mesh_patches, partition
from .pca import eigenbasis, gram_combine, gram_finalize
from .pca.gram import centered_energy
from .ratecontrol import grid_index, grid_step
from .ratecontrol.sample import RateControl, RateSample
from .storage.remote import remove_location
from .storage.scratch import CoefficientScratch, ScratchRows, TrajectoryScratch
from .settings import PROFILES, Settings
from .tasks import blob_task, final_pass_to_scratch, gram_pass, projection_pass, serial_map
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
    # The mesh is coded whole; both sides cut the faces the decoder restores into patches. The
    # cells depend on the vertex graph only (FORMAT.md section 5): they are cut from the input's
    # faces on a thread while the mesh is coded, then the restored faces are assigned to them.
    with ThreadPoolExecutor(1) as cutter:
        cells = cutter.submit(bisection_cells, n_vertices, faces, settings.patch_vertices)
        mesh_streams, faces = code_mesh(faces, n_vertices)
        parts = partition(n_vertices, faces, settings.patch_vertices, cells=cells.result())
    patch_items = [(*patch, profile.predictor) for patch in mesh_patches(parts, faces)]
    sample = RateSample.choose(patch_items, parts.n_patches, n_vertices, map_fn)
    samples = TrajectoryScratch(f"{builder.root}/scratch/sample", builder.storage_options)

    # Pass 1: the Gram matrix, and the sampled trajectories.
    items = list(zip(range(len(spans)), spans, _chunk_rows(sample.mask, spans)))
    results = map_fn(functools.partial(gram_pass, source, samples=samples), _gram_runs(items),
                     stage="Gram matrix (pass 1)", vertices=n_vertices)
    part = gram_combine(g for g, _, _ in results)
    kept = [k for _, run, _ in results for k in run]
    peak = max((peak for _, _, peak in results), key=lambda p: p[0])
    check_scale(*peak, source.source)
    if settings.max_error is not None:
        _max_error_bound(settings.max_error, peak[0])
    results = None
    gram, mean64 = gram_finalize(part, center=profile.subtract_mean)
    eig = eigenbasis(gram)
    # The squared error of KG 100 (a bit target's and a max error's budgets are scaled from it).
    scale = max(centered_energy(part), 0.0)
    budget = (settings.target_kg / 100.0) ** 2 * scale
    if scale <= 0:
        # A sequence that never leaves its centroids: any error is infinite KG; aim for tiny.
        budget = 1e-12 * max(float(np.trace(part.gram)), 1e-30)
        scale = budget / (settings.target_kg / 100.0) ** 2

    # Pass 2: the sample's coefficients in the unrounded basis, enough of them to choose N.
    # No more basis vectors than the motion has directions: past its numerical rank an
    # eigenvector is rounding noise, whose stored copy may round to nothing. (A bit target or a
    # max error considers every size the lowest budget it may reach could use.)
    lowest = budget
    if settings.target_bpvf is not None:
        lowest = (LOWEST_KG / 100.0) ** 2 * scale
    elif settings.max_error is not None:
        lowest = budget * 0.5 ** MAX_ERROR_ATTEMPTS
    n_max = min(settings.basis_size or _largest_useful_basis(eig, lowest, rows), eig.rank)
    pass2 = functools.partial(projection_pass, basis=eig.basis(n_max), mean=mean64, samples=samples)
    rate = RateControl(profile, eig, mean64 if profile.subtract_mean else None, sample,
                        np.concatenate(map_fn(pass2, kept, stage="projection (pass 2)", vertices=len(sample.ids))),
                        n_vertices, rows)
    kept = None
    if settings.target_bpvf is not None:
        fixed = _fixed_bits(mesh_streams, parts.n_patches)
        room = (settings.target_bpvf * n_vertices * frames - fixed) / (1 + ZSTD_FRAMING)
        fewest = rate.search(scale, settings)[2]
        if fewest > room:
            least = (fewest * (1 + ZSTD_FRAMING) + fixed) / (n_vertices * frames)
            raise InputError(f"{source.source}: {settings.target_bpvf:g} bpvf is too few: the mesh, its vertex "
                             f"order and the smallest coefficients take {least:.4g} bpvf")
        n, step, budget = rate.search_for_bits(room, settings, lowest, scale)
    else:
        n, step, _ = rate.search(budget, settings)

    predictor = profile.predictor
    if predictor == "weighted-parallelogram" and not rate.adaptive_weights_pay(n, step):
        predictor = "multi-parallelogram"
        patch_items = [(faces_p, owned, predictor) for faces_p, owned, _ in patch_items]

    # Pass 3, then every patch coded, each task loading its own coefficients from the scratch.
    attempts = itertools.count()
    kg_target = settings.target_kg if settings.target_bpvf is None else None
    if settings.max_error is None:
        rate.release(n)
    stored, step, error, rows_of = _quantize_all(source, spans, parts, settings, rate, n, step, budget, map_fn,
                                                 builder, attempts, kg_target)
    if settings.max_error is not None:
        n, (stored, step, error, rows_of) = _meet_max_error(
            source, spans, parts, settings, rate, n, budget, scale, map_fn, builder, attempts,
            (stored, step, error, rows_of), peak[0])
    rate = sample = None
    writer = builder.start(parts.n_patches)
    lengths = map_fn(blob_task, [(p, *item, rows_of(p), writer) for p, item in enumerate(patch_items)],
                     stage="patch coding", vertices=n_vertices)
    remove_location(f"{builder.root}/scratch", builder.storage_options)
    header = {
        "format_version": FORMAT_VERSION,
        "profile": profile.name,
        "frames": int(frames),
        "vertices": int(n_vertices),
        "triangles": int(len(faces)),
        "basis_size": int(n),
        "step": float(step),
        "basis_codec": profile.basis_codec,
        "predictor": predictor,
        "mean": profile.subtract_mean,
        "chunk_vertices": int(settings.patch_vertices),
        "patches": int(parts.n_patches),
        "error": {k: float(v) for k, v in error.items()},
        "target": settings.target(),
    }
    streams = {**mesh_streams, "patch_index": patch_index(lengths), **stored.streams}
    contents = ArchiveContents(header=header, streams=streams, basis=stored.arrays.get("basis"),
                               mean=stored.arrays.get("mean"))
    return EncodeResult(contents, error)


def _quantize_all(source, spans, parts, settings: Settings, rate: RateControl, n: int, step: float,
                  budget: float, map_fn, builder: ArchiveBuilder, attempts, target_kg: float | None):
    """Pass 3: refit to the stored basis, quantize, measure the error; tighten the step if it
    missed ``target_kg`` (None: a bit target, which the error does not steer). Returns (stored
    basis, step, error, rows_of(p) giving patch p's coefficients for its task). The coefficients
    go to a scratch beside the archive, one per attempt (numbered by ``attempts``, a counter the
    whole encoding shares), so a resumed job never mixes two steps' values."""
    auto_step = settings.step is None and target_kg is not None
    for _ in range(8):
        stored = rate.stored_for(n, step)
        scratch = CoefficientScratch(f"{builder.root}/scratch/{next(attempts)}", builder.storage_options)
        items = [(c, span, parts.owner[span[0]:span[1]]) for c, span in enumerate(spans)]
        task = functools.partial(final_pass_to_scratch, source, scratch=scratch, n_patches=parts.n_patches,
                                 basis=stored.basis, mean=stored.mean, step=step)
        results = map_fn(task, items, stage="quantization and error (pass 3)", vertices=source.n_vertices)
        counts = np.stack([r[0] for r in results])
        itemsizes = np.array([r[1] for r in results], dtype=np.int64)

        def rows_of(p, scratch=scratch, counts=counts, itemsizes=itemsizes):
            return ScratchRows(scratch, p, counts, itemsizes, n)
        error = metrics.error_aggregate(metrics.error_combine(r[-1] for r in results))
        results = None
        # Rounding the basis makes the error model only nearly exact: tighten the step until the
        # target holds (unless the user fixed it, or a fixed N alone misses the target).
        if not auto_step:
            break
        excess = _excess(error, target_kg, budget, rate.rows * rate.n_vertices)
        if excess <= 1.0 or rate.eig.truncation_error(n) >= budget:
            break
        step = grid_step(grid_index(step * 0.97 / excess))
    return stored, step, error, rows_of


def _meet_max_error(source, spans, parts, settings: Settings, rate: RateControl, n: int, budget: float,
                    scale: float, map_fn, builder: ArchiveBuilder, attempts, result: tuple, peak: float):
    """Lower the error budget until no vertex is farther than ``settings.max_error`` from its
    original, as pass 3 measures it (what the decoder rebuilds, to within float32 rounding: the
    measure must leave MAX_ERROR_MARGIN of the bound). Each attempt chooses N and q for the
    lower budget and runs pass 3 again. ``result`` is the first attempt's :func:`_quantize_all`;
    returns (N, the result that meets the bound)."""
    bound = _max_error_bound(settings.max_error, peak)
    for _ in range(MAX_ERROR_ATTEMPTS):
        error = result[2]
        if error["max_error"] <= bound:
            rate.release(n)
            return n, result
        # The largest distance shrinks more slowly than the total error: aim below the ratio.
        budget *= min(0.5, (bound / error["max_error"]) ** 2)
        n, step, _ = rate.search(budget, settings)
        result = _quantize_all(source, spans, parts, settings, rate, n, step, budget, map_fn, builder, attempts,
                               100.0 * math.sqrt(budget / scale))
    error = result[2]
    if error["max_error"] <= bound:
        rate.release(n)
        return n, result
    raise InputError(f"max error {settings.max_error:g} not reached in {MAX_ERROR_ATTEMPTS} attempts (the "
                     f"closest: {error['max_error']:g} at KG {error['kg']:.4g} with N={n}; a vertex whose motion "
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
