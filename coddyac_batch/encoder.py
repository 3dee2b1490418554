"""The CoDDyaC encoder (paper section 3, steps 1 to 6), as passes over chunks of vertices.

1. trajectories as columns of a 3F x V matrix (never formed whole: chunks of vertices);
2. PCA: the 3F x 3F Gram matrix accumulated chunk by chunk, eigen-decomposed;
3. each vertex's coefficients in the first N eigenvectors;
4. EdgeBreaker traversal of the connectivity; each new vertex predicted from decoded ones;
5. residuals quantized (on the integer lattice, so decoded values replace the originals) and
   arithmetic coded;
6. the basis stored.

The encoder reads its input only through ``source.read(start, stop)`` (every frame of a vertex
range) and runs every per-chunk and per-patch step through ``map_fn(function, items)``: the plain
``map`` here, a dask map in ``pipelines/`` (the kernels never see dask). Partial results are
combined in chunk order, so the archive's bytes do not depend on the scheduler.

The passes: code the connectivity and vertex order of the whole mesh, cut the faces as the decoder
restores them into patches and pick the sample that chooses N and q (from the faces alone);
pass 1 sums the Gram matrix and keeps the sample's trajectories; pass 2 projects the sample;
N and q are chosen; pass 3 refits, quantizes and measures the error; then every patch is coded.
Given an archive builder, what passes from task to task goes through scratches beside the
archive (:mod:`coddyac_batch.scratch`) and each patch task writes its own part of the archive,
so no process holds anything the size of the mesh's trajectories or coefficients.
"""

from __future__ import annotations

import functools
import math
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from . import metrics
from .archive import FORMAT_VERSION, ArchiveContents
from .archive.blob import patch_index
from .errors import InputError
from .pca import Projection, eigenbasis, gram_chunk, gram_combine, gram_finalize, reconstruct
from .pca.gram import centered_energy
from .pca.storage import MAX_STEP, column_steps, encode_basis, encode_columns
from .partition import bisection_cells, partition
from .patches import code_mesh, mesh_patches, patch_coding
from .ratecontrol import choose_basis_and_step, grid_index, grid_step, quantization_error
from .remote import remove_location
from .scratch import CoefficientScratch, ScratchRows, TrajectoryScratch
from .settings import PROFILES, Settings
from .validate import check_scale

#: Largest |quantized coefficient| allowed, far inside int64 so predictor sums never overflow.
MAX_QUANTIZED = 2 ** 40
#: Most basis vectors considered when choosing N.
MAX_BASIS = 256
#: Coefficients kept for choosing N and q: at most this many values (float32), so memory stays
#: bounded however many vertices there are.
CANDIDATE_VALUES = 2 ** 26
#: Patches coded to measure the rate while choosing N and q: about this many vertices. (50 000
#: and 100 000 choose the same N and q on elephant_gallop x4 and x16; the smaller sample takes
#: 0.3-0.5 s less.)
RATE_SAMPLE_VERTICES = 50_000
#: Vertices whose coefficients estimate the quantization error while choosing N and q.
ERROR_SAMPLE_VERTICES = 65_536
#: Consecutive read chunks one Gram task sums at most (bounds the partial results held at once).
GRAM_RUN = 16
#: Gram tasks made at least (when there are that many chunks), so that workers share them evenly.
GRAM_MIN_TASKS = 8
#: Vertices whose coefficients are handed to the patch coding tasks at a time.
BLOB_GROUP_VERTICES = 262_144
#: Vertices per float64 sub-block inside a chunk task.
SUB_BLOCK = 4096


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


def _chunks(n: int, size: int) -> list[tuple[int, int]]:
    return [(start, min(n, start + size)) for start in range(0, n, size)]


def _serial_map(function, items):
    return [function(item) for item in items]


# Per-chunk passes. Module-level functions of picklable arguments, so that a distributed
# scheduler can ship them; each reads its own chunk from the source.

def _sub_blocks(block: np.ndarray):
    """Views of at most SUB_BLOCK vertices: float64 temporaries stay small whatever the chunk."""
    for start in range(0, block.shape[1], SUB_BLOCK):
        yield start, block[:, start:start + SUB_BLOCK]


def _gram_runs(chunks):
    """Consecutive runs of at most GRAM_RUN chunks, as even as possible and at least
    GRAM_MIN_TASKS of them (when there are that many chunks), so no worker waits on a long one."""
    n_runs = min(len(chunks), max(-(-len(chunks) // GRAM_RUN), GRAM_MIN_TASKS))
    bounds = np.linspace(0, len(chunks), n_runs + 1).round().astype(int)
    return [chunks[a:b] for a, b in zip(bounds[:-1], bounds[1:])]


def gram_pass(source, items, samples=None):
    """Pass 1 of a run of chunks: their partial Gram matrix, and the trajectories of their
    vertices that the choice of N and q samples.

    ``items`` are (chunk number, span, sampled rows of the chunk). The sampled trajectories come
    back as (F, k, 3) arrays, or, given a :class:`TrajectoryScratch`, are written there and come
    back as chunk numbers; the run's largest coordinate magnitude and where it is come last
    (:func:`_peak`). A task takes a run of chunks, so that only a few (3F x 3F) partial
    results are held at once however many chunks there are."""
    partials, kept, peaks = [], [], []
    for chunk, span, rows in items:
        block = source.read(*span)
        partials.extend(gram_chunk(sub) for _, sub in _sub_blocks(block))
        partials = [gram_combine(partials)]
        picked = np.ascontiguousarray(block[:, rows])
        kept.append(picked if samples is None else samples.write(chunk, picked))
        peaks.append(_peak(block, span[0]))
    return partials[0], kept, max(peaks, key=lambda p: p[0])


def _peak(block: np.ndarray, start: int) -> tuple[float, int, int, int]:
    """The largest coordinate magnitude of a (F, v, 3) block, and its frame, vertex and axis."""
    if block.size == 0:
        return 0.0, 0, start, 0
    # The largest and the smallest value, not argmax(|block|): no temporary the block's size.
    high, low = int(np.argmax(block)), int(np.argmin(block))
    flat = block.reshape(-1)
    where = high if abs(flat[high]) >= abs(flat[low]) else low
    frame, vertex, axis = np.unravel_index(where, block.shape)
    return float(abs(flat[where])), int(frame), start + int(vertex), int(axis)


def projection_pass(item, basis, mean, samples=None):
    """Pass 2 of a chunk: float32 coefficients, in the unrounded basis, of its sampled vertices
    (``item``: what :func:`gram_pass` kept for it)."""
    block = item if samples is None else samples.read(item)
    if block.shape[1] == 0:
        return np.zeros((0, basis.shape[1]), np.float32)
    projection = Projection(basis, mean)
    return np.concatenate([projection(sub).astype(np.float32) for _, sub in _sub_blocks(block)])


def final_pass(source, span, basis, mean, step):
    """Pass 3 of a chunk: refitted, quantized coefficients and the error they leave."""
    block = source.read(*span)
    projection = Projection(basis, mean)
    quantized, errors = [], []
    for _, sub in _sub_blocks(block):
        q = _quantize(projection(sub), step)
        errors.append(metrics.error_chunk(sub, reconstruct(q * step, basis, mean)))
        quantized.append(q)
    return _compact(np.concatenate(quantized)), metrics.error_combine(errors)


def final_pass_to_scratch(source, item, basis, mean, step, scratch, n_patches):
    """Pass 3 of a chunk, its coefficients written to the scratch: ``item`` is (chunk number,
    span, owning patch of each of its vertices); returns (rows per patch, bytes per value, error)."""
    chunk, span, owner = item
    quantized, error = final_pass(source, span, basis, mean, step)
    return (*scratch.write(chunk, owner, quantized, n_patches), error)


def _compact(quantized: np.ndarray) -> np.ndarray:
    """int32 when the values fit (they almost always do): half the memory for V x N."""
    if quantized.size == 0 or np.abs(quantized).max() < 2 ** 31 - 1:
        return quantized.astype(np.int32)
    return quantized


def coding_task(item):
    faces, owned, predictor = item
    return patch_coding(faces, owned, predictor)


def blob_task(item):
    """Code one patch: its traversal is rebuilt here, so no task holds every patch's. Returns
    the blob, or, given a writer, writes it into the archive itself and returns its length.

    ``item`` is (p, faces, owned, predictor, quantized, writer): ``owned`` the patch's vertices
    in increasing id, ``quantized`` their coefficient rows in that order (or a ScratchRows to
    load them from)."""
    p, faces, owned, predictor, quantized, writer = item
    if isinstance(quantized, ScratchRows):
        quantized = quantized.load()
    coding = patch_coding(faces, owned, predictor)
    blob = coding.blob(quantized[np.searchsorted(owned, coding.owned)])
    return blob if writer is None else writer(p, blob)


def _quantize(coefficients: np.ndarray, step: float) -> np.ndarray:
    q = np.round(coefficients / step)
    if q.size and np.abs(q).max() > MAX_QUANTIZED:
        raise InputError(f"step {step:g} is too small for coefficients of magnitude "
                         f"{np.abs(coefficients).max():g} (more than 2^40 steps)")
    return q.astype(np.int64)


class ChunkedRows:
    """Rows of a (V, N) array kept as the per-chunk pieces the tasks returned (no V x N copy)."""

    def __init__(self, spans, pieces):
        self.starts = np.array([a for a, _ in spans], dtype=np.int64)
        self.pieces = pieces

    def take(self, rows: np.ndarray) -> np.ndarray:
        """The rows ``rows`` (sorted global ids), gathered from the pieces."""
        dtype = np.result_type(*self.pieces)
        out = np.empty((len(rows),) + self.pieces[0].shape[1:], dtype=dtype)
        which = np.searchsorted(self.starts, rows, side="right") - 1
        # rows are sorted, so each chunk's rows form one run
        bounds = np.concatenate([[0], np.flatnonzero(np.diff(which)) + 1, [len(rows)]])
        for lo, hi in zip(bounds[:-1], bounds[1:]):
            if hi > lo:
                chunk = which[lo]
                out[lo:hi] = self.pieces[chunk][rows[lo:hi] - self.starts[chunk]]
        return out


class ArraySource:
    """An in-memory animation seen as a source (what :func:`encode` compresses)."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray):
        self.vertices = vertices
        self.faces = faces
        self.n_frames, self.n_vertices, _ = vertices.shape

    def read(self, start: int, stop: int) -> np.ndarray:
        return np.ascontiguousarray(self.vertices[:, start:stop])


@dataclass
class StoredBasis:
    """The basis and mean as the decoder will see them, and how they are stored.

    Attributes
    ----------
    basis : (3F, N) float64 -- what the decoder multiplies by
    mean : (3F,) float64 -- what the decoder adds (zeros without a mean)
    arrays : dict -- "basis" / "mean" plain arrays for the archive (float codecs)
    streams : dict -- "basis" / "mean" coded streams (quantized codec)
    """

    basis: np.ndarray
    mean: np.ndarray
    arrays: dict
    streams: dict

    @property
    def bits(self) -> int:
        return 8 * (sum(a.nbytes for a in self.arrays.values()) + sum(len(b) for b in self.streams.values()))


def store_basis(codec: str, basis: np.ndarray, mean: np.ndarray | None, energies: np.ndarray,
                n_vertices: int, budget: float) -> StoredBasis:
    """Round the basis (and mean) the way ``codec`` stores them.

    Parameters
    ----------
    codec : "float64", "float32" or "quantized"
    basis : (3F, N) float64 orthonormal eigenvectors
    mean : (3F,) float64 or None
    energies : (N,) float64, sum of squared coefficients of each basis vector (its eigenvalue)
    n_vertices : int, the mean multiplies every vertex: its energy is V
    budget : float, squared error the quantized codec may add
    """
    rows = basis.shape[0]
    zero = np.zeros(rows)
    if codec != "quantized":
        stored = basis.astype(codec)
        arrays = {"basis": stored}
        if mean is not None:
            arrays["mean"] = mean.astype(np.float32)
        stored_mean = arrays["mean"].astype(np.float64) if mean is not None else zero
        return StoredBasis(stored.astype(np.float64), stored_mean, arrays, {})
    columns = basis if mean is None else np.column_stack([basis, mean])
    weights = np.concatenate([energies, [float(n_vertices)] if mean is not None else []])
    largest = np.where(np.arange(columns.shape[1]) < basis.shape[1], MAX_STEP, np.inf)
    steps = column_steps(rows, weights, max(budget, 1e-300), np.abs(columns).max(axis=0), largest)
    stream, stored = encode_basis(basis, steps[:basis.shape[1]])
    streams = {"basis": stream}
    stored_mean = zero
    if mean is not None:
        streams["mean"], m = encode_columns(mean[:, None], steps[-1:])
        stored_mean = m[:, 0]
    return StoredBasis(stored, stored_mean, {}, streams)


def encode(vertices: np.ndarray, faces: np.ndarray, settings: Settings = Settings()) -> EncodeResult:
    """Compress an animation held in memory: (F, V, 3) float32 vertices, (T, 3) int64 faces."""
    return encode_source(ArraySource(vertices, faces), settings)


def _largest_useful_basis(eig, budget: float, rows: int) -> int:
    """Past the size where truncation leaves under 2% of the error budget, more basis vectors
    cannot pay for themselves: consider a few beyond it, no more (at most MAX_BASIS)."""
    tails = np.concatenate([np.cumsum(eig.values[::-1])[::-1], [0.0]])
    enough = int(np.argmax(tails <= 0.02 * budget))
    return max(1, min(rows, MAX_BASIS, enough + 8))


def _rate_sample(n_patches: int, n_vertices: int) -> list[int]:
    """Evenly spaced patches holding about RATE_SAMPLE_VERTICES vertices (all when fewer)."""
    stride = max(1, round(n_vertices / RATE_SAMPLE_VERTICES))
    return list(range(0, n_patches, stride))


def _groups(sizes, vertices: int):
    """Consecutive runs of patch numbers owning about ``vertices`` vertices each (``sizes``: the
    vertices each patch owns)."""
    group, count = [], 0
    for p, size in enumerate(sizes):
        group.append(p)
        count += size
        if count >= vertices:
            yield group
            group, count = [], 0
    if group:
        yield group


def _chunk_rows(sampled: np.ndarray, spans) -> list[np.ndarray]:
    """The sampled vertices of every chunk, chunk-relative."""
    return [np.flatnonzero(sampled[a:b]) for a, b in spans]


def encode_source(source, settings: Settings = Settings(), map_fn=_serial_map, builder=None) -> EncodeResult:
    """Compress an animation read by vertex ranges.

    Parameters
    ----------
    source : object with ``n_frames``, ``n_vertices``, ``faces`` ((T, 3) int64, validated) and
        ``read(start, stop) -> (F, stop - start, 3) float32`` (validated)
    settings : Settings
    map_fn : callable (function, list) -> list of results in order; runs the per-chunk and
        per-patch steps (serially by default)
    builder : ArchiveBuilder or None; given one, the patch tasks write their blobs into it and
        the contents hold none (``builder.finish(contents)`` completes the archive); without
        one, the contents hold the blobs

    Returns
    -------
    EncodeResult
    """
    profile = PROFILES[settings.profile]
    frames, n_vertices, faces = source.n_frames, source.n_vertices, np.asarray(source.faces, np.int64)
    rows = 3 * frames
    spans = _chunks(n_vertices, settings.read_vertices)
    # The mesh is coded whole; both sides cut the faces the decoder restores into patches. The
    # cells depend on the vertex graph only (FORMAT.md section 5): they are cut from the input's
    # faces on a thread while the mesh is coded, then the restored faces are assigned to them.
    with ThreadPoolExecutor(1) as cutter:
        cells = cutter.submit(bisection_cells, n_vertices, faces, settings.patch_vertices)
        mesh_streams, faces = code_mesh(faces, n_vertices)
        parts = partition(n_vertices, faces, settings.patch_vertices, cells=cells.result())
    patch_items = [(*patch, profile.predictor) for patch in mesh_patches(parts, faces)]
    sample = _Sample.choose(patch_items, parts.n_patches, n_vertices, map_fn)
    samples = None if builder is None else \
        TrajectoryScratch(f"{builder.root}/scratch/sample", builder.storage_options)

    # Pass 1: the Gram matrix, and the sampled trajectories.
    items = list(zip(range(len(spans)), spans, _chunk_rows(sample.mask, spans)))
    results = map_fn(functools.partial(gram_pass, source, samples=samples), _gram_runs(items))
    part = gram_combine(g for g, _, _ in results)
    kept = [k for _, run, _ in results for k in run]
    check_scale(*max((peak for _, _, peak in results), key=lambda p: p[0]), getattr(source, "source", "input"))
    results = None
    gram, mean64 = gram_finalize(part, center=profile.subtract_mean)
    eig = eigenbasis(gram)
    budget = (settings.target_kg / 100.0) ** 2 * max(centered_energy(part), 0.0)
    if budget <= 0:
        # A sequence that never leaves its centroids: any error is infinite KG; aim for tiny.
        budget = 1e-12 * max(float(np.trace(part.gram)), 1e-30)

    # Pass 2: the sample's coefficients in the unrounded basis, enough of them to choose N.
    # No more basis vectors than the motion has directions: past its numerical rank an
    # eigenvector is rounding noise, whose stored copy may round to nothing.
    n_max = min(settings.basis_size or _largest_useful_basis(eig, budget, rows), eig.rank)
    pass2 = functools.partial(projection_pass, basis=eig.basis(n_max), mean=mean64, samples=samples)
    rate = _RateControl(profile, eig, mean64 if profile.subtract_mean else None, sample,
                        np.concatenate(map_fn(pass2, kept)), n_vertices, rows)
    kept = None
    n, step = rate.choose(budget, settings)

    # Pass 3, then every patch coded.
    stored, step, error, rows_of = _quantize_all(source, spans, parts, settings, rate, n, step, budget, map_fn,
                                                 builder)
    rate = sample = None
    writer = builder.start(parts.n_patches) if builder is not None else None
    # In memory, patches are coded in groups, so that only a group's coefficients are copied out
    # at a time; from the scratch, every task loads its own.
    group_vertices = BLOB_GROUP_VERTICES if builder is None else n_vertices
    results = []
    for group in _groups([len(owned) for _, owned, _ in patch_items], group_vertices):
        results += map_fn(blob_task, [(p, *patch_items[p], rows_of(p, patch_items[p][1]), writer) for p in group])
    if builder is not None:
        remove_location(f"{builder.root}/scratch", builder.storage_options)
    lengths = results if writer is not None else [len(b) for b in results]
    header = {
        "format_version": FORMAT_VERSION,
        "profile": profile.name,
        "frames": int(frames),
        "vertices": int(n_vertices),
        "triangles": int(len(faces)),
        "basis_size": int(n),
        "step": float(step),
        "basis_codec": profile.basis_codec,
        "predictor": profile.predictor,
        "mean": profile.subtract_mean,
        "chunk_vertices": int(settings.patch_vertices),
        "patches": int(parts.n_patches),
        "error": {k: float(v) for k, v in error.items()},
    }
    streams = {**mesh_streams, "patch_index": patch_index(lengths), **stored.streams}
    contents = ArchiveContents(header=header, streams=streams, basis=stored.arrays.get("basis"),
                               mean=stored.arrays.get("mean"), patches=None if writer is not None else results)
    return EncodeResult(contents, error)


@dataclass
class _Sample:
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

    @classmethod
    def choose(cls, patch_items, n_patches: int, n_vertices: int, map_fn) -> "_Sample":
        codings = map_fn(coding_task, [patch_items[p] for p in _rate_sample(n_patches, n_vertices)])
        stride = max(1, -(-n_vertices // ERROR_SAMPLE_VERTICES))
        mask = np.zeros(n_vertices, dtype=bool)
        mask[::stride] = True
        for g in codings:
            mask[g.owned] = True
        ids = np.flatnonzero(mask)
        return cls(mask, ids, np.searchsorted(ids, np.arange(0, n_vertices, stride)), codings)


class _RateControl:
    """N and q from the sample's coefficients (``full``: (sampled vertices, N_max) float32, in
    the unrounded basis), and the basis as it will be stored for any (N, q)."""

    def __init__(self, profile, eig, mean, sample: _Sample, full: np.ndarray, n_vertices: int, rows: int):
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

    def stored_for(self, n: int, step: float) -> StoredBasis:
        basis_budget = quantization_error(self.error_sample[:, :n], step) / self.share * self.rows / self.n_vertices
        return store_basis(self.profile.basis_codec, self.eig.basis(n), self.mean, self.eig.values[:n],
                           self.n_vertices, basis_budget)

    def choose(self, budget: float, settings: Settings) -> tuple[int, float]:
        # Rounding the basis costs bits per basis value (3F per vector), rounding coefficients
        # per vertex (V per vector): at the rate optimum their errors stand in the ratio 3F : V.
        basis_share = self.rows / (self.rows + self.n_vertices) if self.profile.basis_codec == "quantized" else 0.0

        def patch_bytes(job) -> int:
            g, rows_of_patch, n, step = job
            return len(g.residual_stream(_quantize(rows_of_patch[:, :n], step)))

        def measure_bits(n: int, step: float) -> int:
            # The driver's own work, a dozen times: the sampled patches are coded on threads (the
            # coder's kernels release the GIL), not as tasks.
            jobs = [(g, rows_of_patch, n, step) for g, rows_of_patch in zip(self.codings, self.patch_rows)]
            coded = sum(threads.map(patch_bytes, jobs))
            return round(8 * coded * self.n_vertices / self.coded_in_sample) + self.stored_for(n, step).bits

        with ThreadPoolExecutor(max(1, min(len(self.codings), os.cpu_count() or 1))) as threads:
            n, step = choose_basis_and_step(self.eig.values * self.share, self.error_sample, budget * self.share,
                                            measure_bits, basis_size=settings.basis_size, step=settings.step,
                                            coefficient_share=1.0 - basis_share)
        # Only the chosen size sets basis steps from now on: release the rest of the sample.
        self.error_sample = self.error_sample[:, :n].copy(order="F")
        self.patch_rows = self.codings = None
        return n, step


def _quantize_all(source, spans, parts, settings: Settings, rate: _RateControl, n: int, step: float,
                  budget: float, map_fn, builder):
    """Pass 3: refit to the stored basis, quantize, measure the error; tighten the step if it
    missed. Returns (stored basis, step, error, rows_of(p, owned) giving patch p's coefficients
    for its task). With a builder, the coefficients go to a scratch beside the archive instead of
    to this process (one per attempt, so a resumed job never mixes two steps' values)."""
    auto_step = settings.step is None
    for attempt in range(8):
        stored = rate.stored_for(n, step)
        pass3 = dict(basis=stored.basis, mean=stored.mean, step=step)
        if builder is None:
            results = map_fn(functools.partial(final_pass, source, **pass3), spans)
            quantized = ChunkedRows(spans, [q for q, _ in results])

            def rows_of(p, owned, quantized=quantized):
                return quantized.take(owned)
        else:
            scratch = CoefficientScratch(f"{builder.root}/scratch/{attempt}", builder.storage_options)
            items = [(c, span, parts.owner[span[0]:span[1]]) for c, span in enumerate(spans)]
            results = map_fn(functools.partial(final_pass_to_scratch, source, scratch=scratch,
                                               n_patches=parts.n_patches, **pass3), items)
            counts = np.stack([r[0] for r in results])
            itemsizes = np.array([r[1] for r in results], dtype=np.int64)

            def rows_of(p, owned, scratch=scratch, counts=counts, itemsizes=itemsizes):
                return ScratchRows(scratch, p, counts, itemsizes, n)
        error = metrics.error_aggregate(metrics.error_combine(r[-1] for r in results))
        results = None
        # Rounding the basis makes the error model only nearly exact: tighten the step until the
        # target holds (unless the user fixed it, or a fixed N alone misses the target).
        excess = _excess(error, settings.target_kg, budget, rate.rows * rate.n_vertices)
        if not auto_step or excess <= 1.0 or rate.eig.truncation_error(n) >= budget:
            break
        step = grid_step(grid_index(step * 0.97 / excess))
    return stored, step, error, rows_of


def _excess(error: dict, target_kg: float, budget: float, values: int) -> float:
    """How far the error overshoots the target, as a ratio of lengths (<= 1: it does not). An
    animation that never leaves its frames' centroids has an infinite KG for any error: there
    the budget it was given, a squared error, is the target."""
    if math.isfinite(error["kg"]):
        return error["kg"] / target_kg
    return math.sqrt(error["mse"] * values / budget)
