"""The Gram (autocorrelation) matrix as a chunk / combine / finalize reduction.

Each chunk of vertices yields a small partial result ``{n, sum, sumsq-free gram}`` whose size
depends only on the frame count, so memory never grows with the vertex count and the same
functions serve the in-memory path and the out-of-core dask pipeline.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coddyac_batch.common.determinism import single_threaded_blas


def trajectories(vertices: np.ndarray) -> np.ndarray:
    """Trajectory matrix of a chunk of vertices.

    Parameters
    ----------
    vertices : (F, v, 3) float array

    Returns
    -------
    (3F, v) float64 array, row ``3 f + c`` holding coordinate c of frame f.
    """
    if vertices.ndim != 3 or vertices.shape[2] != 3:
        raise ValueError(f"vertices must have shape (frames, vertices, 3), got {vertices.shape}")
    frames, count, _ = vertices.shape
    return np.ascontiguousarray(vertices.transpose(0, 2, 1), dtype=np.float64).reshape(3 * frames, count)


@dataclass
class GramPartial:
    """Partial Gram reduction over some vertices.

    Attributes
    ----------
    n : int
        Number of vertices accumulated.
    total : (3F,) float64
        Sum of the trajectories.
    gram : (3F, 3F) float64
        Sum of the outer products of the trajectories (uncentered).
    """

    n: int
    total: np.ndarray
    gram: np.ndarray


@single_threaded_blas()
def gram_chunk(vertices: np.ndarray) -> GramPartial:
    """Partial Gram matrix of one chunk of vertices, ``vertices`` (F, v, 3)."""
    x = trajectories(vertices)
    return GramPartial(n=x.shape[1], total=x.sum(axis=1), gram=x @ x.T)


def gram_combine(parts) -> GramPartial:
    """Sum partial results; the order of ``parts`` does not change the result beyond rounding."""
    parts = list(parts)
    if not parts:
        raise ValueError("gram_combine needs at least one partial result")
    n = sum(p.n for p in parts)
    total = np.sum([p.total for p in parts], axis=0)
    gram = np.sum([p.gram for p in parts], axis=0)
    return GramPartial(n=n, total=total, gram=gram)


def gram_finalize(part: GramPartial, center: bool) -> tuple[np.ndarray, np.ndarray]:
    """The Gram matrix to decompose and the mean trajectory it was centred on.

    Parameters
    ----------
    part : GramPartial over all vertices
    center : bool
        Subtract the mean trajectory (default profile) or not (the paper).

    Returns
    -------
    gram : (3F, 3F) float64, symmetric
    mean : (3F,) float64, zeros when ``center`` is false
    """
    if part.n == 0:
        raise ValueError("Gram matrix over zero vertices")
    if center:
        mean = part.total / part.n
        gram = part.gram - part.n * np.outer(mean, mean)
    else:
        mean = np.zeros_like(part.total)
        gram = part.gram.copy()
    # Symmetrise away the rounding of the chunked sums so eigh sees an exactly symmetric matrix.
    gram = 0.5 * (gram + gram.T)
    return gram, mean


@single_threaded_blas()
def centered_energy(part: GramPartial) -> float:
    """``||A - E(A)||_F^2``: the KG error's denominator, each frame's centroid removed.

    The mean trajectory is exactly the per-frame centroid, so this is the trace of the centred
    Gram matrix.
    """
    mean = part.total / part.n
    return float(np.trace(part.gram) - part.n * float(mean @ mean))


@single_threaded_blas()
def weighted_energy(part: GramPartial, weights: np.ndarray) -> float:
    """:func:`centered_energy` with frame f's part weighed by ``weights[f]`` (F,): a temporal
    segment's share of the KG error's denominator (:func:`coddyac_batch.codec.segments.frame_weights`)."""
    mean = part.total / part.n
    per_row = np.diagonal(part.gram) - part.n * mean * mean
    return float(np.repeat(np.asarray(weights, dtype=np.float64), 3) @ per_row)
