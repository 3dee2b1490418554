"""The work the encoder and the decoder hand to their workers: module-level functions of picklable
arguments, so that a distributed scheduler can ship them. Each reads its own chunk from the
source (pass 1, pass 3), its own patch's coefficients from a scratch (the patch coding) or its
own patch's blob from the archive (the decoding), and writes what is big to a scratch or to the
archive, returning only what is small. :func:`serial_map` runs them in this process."""

from __future__ import annotations

import numpy as np

from coddyac_batch import metrics
from coddyac_batch.errors import InputError
from coddyac_batch.patches import patch_coding
from coddyac_batch.patches.spatial import StandalonePatch
from coddyac_batch.patches.standalone import patch_blob
from coddyac_batch.pca import Projection, eigenbasis, gram_chunk, gram_combine, gram_finalize, reconstruct
from coddyac_batch.storage.scratch import ScratchRows

#: Largest |quantized coefficient| allowed, far inside int64 so predictor sums never overflow.
MAX_QUANTIZED = 2 ** 40
#: Vertices per float64 sub-block inside a chunk task.
SUB_BLOCK = 4096


def _sub_blocks(block: np.ndarray):
    """Views of at most SUB_BLOCK vertices: float64 temporaries stay small whatever the chunk."""
    for start in range(0, block.shape[1], SUB_BLOCK):
        yield start, block[:, start:start + SUB_BLOCK]


def gram_pass(source, items, samples=None, leaves: int = 1):
    """Pass 1 of a run of chunks: the partial Gram matrix of every leaf cell (None for a leaf
    none of the run's vertices is in), and the trajectories of their vertices that the choice
    of N and q samples.

    ``items`` are (chunk number, span, sampled rows of the chunk, leaf of each of its vertices,
    or None where there is one leaf). The sampled trajectories come back as (F, k, 3) arrays,
    or, given a :class:`TrajectoryScratch`, are written there and come back as chunk numbers;
    the run's largest coordinate magnitude and where it is come last (:func:`_peak`). A task
    takes a run of chunks, so that only a few (3F x 3F) partial results a leaf are held at once
    however many chunks there are."""
    partials, kept, peaks = [[] for _ in range(leaves)], [], []
    for chunk, span, rows, leaf in items:
        block = source.read(*span)
        for start, sub in _sub_blocks(block):
            if leaf is None:
                partials[0].append(gram_chunk(sub))
                continue
            here = leaf[start:start + sub.shape[1]]
            for k in np.unique(here):
                partials[k].append(gram_chunk(sub[:, here == k]))
        partials = [[gram_combine(p)] if p else [] for p in partials]
        picked = np.ascontiguousarray(block[:, rows])
        kept.append(picked if samples is None else samples.write(chunk, picked))
        peaks.append(_peak(block, span[0]))
    return [p[0] if p else None for p in partials], kept, max(peaks, key=lambda p: p[0])


def eigen_task(part, center: bool):
    """A cell's Gram partial decomposed: (Eigenbasis, the mean trajectory it was centred on). A
    task of its own, so that a scheduler decomposes the cells of every level side by side
    (LAPACK on one thread each: the bytes do not depend on how many run at once)."""
    gram, mean = gram_finalize(part, center=center)
    return eigenbasis(gram), mean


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


def projection_pass(item, bases, samples=None):
    """Pass 2 of a chunk: float32 coefficients, in the unrounded bases, of its sampled vertices.
    ``item`` is (what :func:`gram_pass` kept for it, the cell of each sampled vertex or None for
    one cell); ``bases`` is every cell's (basis, mean). A vertex has zeros past its cell's N."""
    kept, cells = item
    block = kept if samples is None else samples.read(kept)
    width = max(basis.shape[1] for basis, _ in bases)
    out = np.zeros((block.shape[1], width), np.float32)
    for k, ids in _cell_rows(cells, block.shape[1], len(bases)):
        basis, mean = bases[k]
        projection = Projection(basis, mean)
        for start, sub in _sub_blocks(block if cells is None else block[:, ids]):
            out[ids[start:start + sub.shape[1]], :basis.shape[1]] = projection(sub)
    return out


def _cell_rows(cells, count: int, n_cells: int):
    """(cell, rows of it) for the cells present among ``count`` vertices whose cells are
    ``cells`` (None: all in cell 0)."""
    if cells is None:
        if count:
            yield 0, np.arange(count)
        return
    for k in range(n_cells):
        ids = np.flatnonzero(cells == k)
        if len(ids):
            yield k, ids


def final_pass(source, span, cells, bases, steps, frame_groups=None):
    """Pass 3 of a chunk: refitted, quantized coefficients (zeros past a vertex's cell's N) and
    the error they leave. ``cells``: each vertex's cell (None: one cell); ``bases``: every
    cell's (basis, mean); ``steps``: every cell's q. ``frame_groups``: None for the error over
    every frame, or (a, b) frame ranges for a list of errors, one a range (a temporal segment's
    own frames and each it shares, which weigh differently)."""
    block = source.read(*span)
    width = max(basis.shape[1] for basis, _ in bases)
    quantized = np.zeros((block.shape[1], width), np.int64)
    errors = []
    for k, ids in _cell_rows(cells, block.shape[1], len(bases)):
        basis, mean = bases[k]
        projection = Projection(basis, mean)
        for start, sub in _sub_blocks(block if cells is None else block[:, ids]):
            q = quantize(projection(sub), steps[k])
            quantized[ids[start:start + sub.shape[1]], :basis.shape[1]] = q
            # The error a sub-block at a time: no rebuilt copy of the chunk is held.
            rebuilt = reconstruct(q, basis, mean, step=steps[k])
            errors.append(metrics.error_chunk(sub, rebuilt) if frame_groups is None else
                          [metrics.error_chunk(sub[a:b], rebuilt[a:b]) for a, b in frame_groups])
    if frame_groups is None:
        return _compact(quantized), metrics.error_combine(errors)
    return _compact(quantized), [metrics.error_combine(group) for group in zip(*errors)]


def final_pass_to_scratch(source, item, bases, steps, scratch, n_patches, frame_groups=None):
    """Pass 3 of a chunk, its coefficients written to the scratch: ``item`` is (chunk number,
    span, owning patch of each of its vertices, cell of each or None); returns (rows per patch,
    bytes per value, error or errors by ``frame_groups``)."""
    chunk, span, owner, cells = item
    owner = np.asarray(owner)  # a standalone cut's owners are read here, from its scratch
    quantized, error = final_pass(source, span, cells, bases, steps, frame_groups)
    return (*scratch.write(chunk, owner, quantized, n_patches), error)


def _compact(quantized: np.ndarray) -> np.ndarray:
    """int32 when the values fit (they almost always do): half the memory for V x N."""
    if quantized.size == 0 or np.abs(quantized).max() < 2 ** 31 - 1:
        return quantized.astype(np.int32)
    return quantized


def coding_task(item):
    """A patch's coding (its traversal and prediction plan); ``item`` is (faces, owned ids,
    predictor), or (StandalonePatch, None, predictor) for a patch that codes its own mesh."""
    faces, owned, predictor = item
    if isinstance(faces, StandalonePatch):
        return faces.view(predictor).coding
    return patch_coding(faces, owned, predictor)


def patch_mesh_task(patch: StandalonePatch) -> tuple[int, int]:
    """Code a standalone patch's mesh part into its scratch: (its bytes, its owned vertices)."""
    return patch.code_mesh()


def blob_task(item):
    """Code one patch: its traversal is rebuilt here, so no task holds every patch's. Returns
    the blob, or, given a writer, writes it into the archive itself and returns its length.

    ``item`` is (p, faces, owned, predictor, quantized, n, writer): ``owned`` the patch's
    vertices in increasing id, ``quantized`` their coefficient rows in that order (or a
    ScratchRows to load them from), of which the first ``n`` (its cell's N) are coded."""
    p, faces, owned, predictor, quantized, n, writer = item
    if isinstance(quantized, ScratchRows):
        quantized = quantized.load()
    if isinstance(faces, StandalonePatch):
        # Its coding rebuilt from its coded mesh part, as the decoder rebuilds it.
        mesh = faces.mesh()
        view = faces.view(predictor, mesh)
        rows = quantized[np.searchsorted(np.sort(view.owned), view.owned), :n]
        blob = patch_blob(mesh, view.coding, rows)
    else:
        coding = patch_coding(faces, owned, predictor)
        blob = coding.blob(quantized[np.searchsorted(owned, coding.owned), :n])
    return blob if writer is None else writer(p, blob)


def quantize(coefficients: np.ndarray, step: float) -> np.ndarray:
    q = np.round(coefficients / step)
    if q.size and np.abs(q).max() > MAX_QUANTIZED:
        raise InputError(f"step {step:g} is too small for coefficients of magnitude "
                         f"{np.abs(coefficients).max():g} (more than 2^40 steps)")
    return q.astype(np.int64)


def serial_map(function, items, stage: str = "", vertices: int | None = None) -> list:
    """The ``map_fn`` that runs every task here, one after the other. Every ``map_fn`` takes the
    stage's name and the vertices its items cover, for a scheduler's log (this one has none)."""
    return [function(item) for item in items]


# The decoder's tasks.

def patch_task(job):
    """Decode one piece of an archive (a :class:`coddyac_batch.codec.readers.PatchJob`: its blob, or
    where the task reads it itself, and the function of its format version)."""
    return job.run()


def patch_to_scratch_task(item):
    """Decode one piece and write its coefficients to a scratch, rows ``[id, cell, q_0 .. q_N-1]``
    (zeros past the piece's own N, up to the header's) sorted by destination vertex block, then
    id; returns (rows per block, bytes per value, faces, or their count where the faces are not
    wanted). ``item`` is (scratch, piece number, block size, blocks, the piece's cell, PatchJob,
    N, whether the faces are wanted)."""
    scratch, p, block, n_blocks, cell, job, width, want_faces = item
    patch = job.run()
    order = np.argsort(patch.owned, kind="stable")
    ids = patch.owned[order]
    rows = np.zeros((len(ids), width + 2), dtype=np.int64)
    rows[:, 0], rows[:, 1] = ids, cell
    rows[:, 2:2 + patch.quantized.shape[1]] = patch.quantized[order]
    counts, size = scratch.write(p, ids // block, rows, n_blocks)
    return counts, size, patch.faces if want_faces else len(patch.faces)
