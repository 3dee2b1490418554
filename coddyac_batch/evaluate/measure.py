"""The error of a decoded animation against its input, frame block by frame block, so that
neither is ever held whole: the input read by frame ranges (``VertexSource.read_frames``), the
decoded frames given by a callable."""

from __future__ import annotations

import time

import numpy as np

from coddyac_batch import metrics
from coddyac_batch.metrics.sted import StedAccumulator, bounding_diagonal

#: Float32 values of the input (and as many decoded) compared at a time.
BLOCK_VALUES = 1 << 24


def frame_blocks(n_frames: int, n_vertices: int):
    """Runs (a, b) of frames of about BLOCK_VALUES values each."""
    step = max(1, BLOCK_VALUES // max(1, 3 * n_vertices))
    for a in range(0, n_frames, step):
        yield a, min(n_frames, a + step)


def measured_error(source, decoded_frames) -> tuple[dict, float, np.ndarray, np.ndarray]:
    """KG, MSE, max error and STED (:mod:`coddyac_batch.metrics.sted`: ``sted``, ``sted_s``,
    ``sted_t``) of ``decoded_frames(a, b) -> (b - a, V, 3)`` against ``source`` (a VertexSource),
    the seconds ``decoded_frames`` took in all, and every frame's RMS and largest vertex error
    (F,) each (what the error-over-time picture shows)."""
    partials, decode_seconds, spatio_temporal = [], 0.0, None
    rms = np.empty(source.n_frames)
    largest = np.empty(source.n_frames)
    for a, b in frame_blocks(source.n_frames, source.n_vertices):
        original = source.read_frames(0, source.n_vertices, a, b)
        start = time.perf_counter()
        decoded = decoded_frames(a, b)
        decode_seconds += time.perf_counter() - start
        partials.append(metrics.error_chunk(original, decoded))
        if spatio_temporal is None:
            spatio_temporal = StedAccumulator(source.faces, source.n_vertices, bounding_diagonal(original[0]))
        spatio_temporal.add(original, decoded)
        distance = np.sqrt(((decoded.astype(np.float64) - original) ** 2).sum(axis=-1))
        rms[a:b] = np.sqrt((distance ** 2).mean(axis=1))
        largest[a:b] = distance.max(axis=1)
    return {**metrics.error_over_frames(partials), **spatio_temporal.result()}, decode_seconds, rms, largest
