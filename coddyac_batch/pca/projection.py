"""Projection of trajectories onto a (stored) basis and reconstruction from coefficients."""

from __future__ import annotations

import numpy as np

from .gram import trajectories


def project(vertices: np.ndarray, basis: np.ndarray, mean: np.ndarray) -> np.ndarray:
    """Least-squares coefficients of a chunk of trajectories in ``basis``.

    The basis as stored (e.g. rounded to float32) is not exactly orthonormal, so the coefficients
    are refitted to it: solving the normal equations makes the reconstruction the best one the
    decoder can produce from that basis, not from the unrounded one.

    Parameters
    ----------
    vertices : (F, v, 3) float array
    basis : (3F, N) float array, as the decoder will see it
    mean : (3F,) float array subtracted before projecting

    Returns
    -------
    (v, N) float64 coefficients
    """
    b = np.asarray(basis, dtype=np.float64)
    x = trajectories(vertices) - np.asarray(mean, dtype=np.float64)[:, None]
    if b.shape[1] == 0:
        return np.zeros((x.shape[1], 0))
    normal = b.T @ b
    return np.linalg.solve(normal, b.T @ x).T


def reconstruct(coefficients: np.ndarray, basis: np.ndarray, mean: np.ndarray) -> np.ndarray:
    """Trajectories from coefficients: (v, N) x basis (3F, N) + mean (3F,) -> (F, v, 3) float32."""
    b = np.asarray(basis, dtype=np.float64)
    x = b @ np.asarray(coefficients, dtype=np.float64).T + np.asarray(mean, dtype=np.float64)[:, None]
    frames = b.shape[0] // 3
    return np.ascontiguousarray(x.reshape(frames, 3, -1).transpose(0, 2, 1), dtype=np.float32)
