"""The work the encoder and the decoder hand to their workers: module-level functions of picklable
arguments, so that a distributed scheduler can ship them. Each reads its own chunk from the
source (pass 1, pass 3), its own patch's coefficients from a scratch (the patch coding) or its
own patch's blob from the archive (the decoding), and writes what is big to a scratch or to the
archive, returning only what is small. :func:`serial_map` runs them in this process."""

from __future__ import annotations

import numpy as np

from . import metrics
from .errors import InputError
from .patches import patch_coding
from .pca import Projection, gram_chunk, gram_combine, reconstruct
from .storage.scratch import ScratchRows

#: Largest |quantized coefficient| allowed, far inside int64 so predictor sums never overflow.
MAX_QUANTIZED = 2 ** 40
#: Vertices per float64 sub-block inside a chunk task.
SUB_BLOCK = 4096


def _sub_blocks(block: np.ndarray):
    """Views of at most SUB_BLOCK vertices: float64 temporaries stay small whatever the chunk."""
    for start in range(0, block.shape[1], SUB_BLOCK):
        yield start, block[:, start:start + SUB_BLOCK]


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
        q = quantize(projection(sub), step)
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
    """Decode one piece of an archive (a :class:`coddyac_batch.readers.PatchJob`: its blob, or
    where the task reads it itself, and the function of its format version)."""
    return job.run()


def patch_to_scratch_task(item):
    """Decode one piece and write its coefficients to a scratch, rows ``[id, q_0 .. q_N-1]``
    sorted by destination vertex block, then id; returns (rows per block, bytes per value, faces).
    ``item`` is (scratch, piece number, block size, blocks, PatchJob)."""
    scratch, p, block, n_blocks, job = item
    patch = job.run()
    order = np.argsort(patch.owned, kind="stable")
    ids = patch.owned[order]
    rows = np.column_stack([ids, patch.quantized[order]]).astype(np.int64)
    counts, size = scratch.write(p, ids // block, rows, n_blocks)
    return counts, size, patch.faces
