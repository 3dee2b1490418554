"""Eigen-decomposition of the Gram matrix into an ordered, sign-normalised basis."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coddyac_batch.common.determinism import single_threaded_blas

#: Eigenvalues below this fraction of the largest are rounding noise, not motion: eigh computes
#: each to within about eps x the largest, and float32 input carries about 1e-14 of relative
#: noise energy, so a direction that small is no direction of the data (and its eigenvector is
#: arbitrary).
RANK_TOLERANCE = 1e-12


@dataclass
class Eigenbasis:
    """Eigenvalues (descending) and orthonormal eigenvectors of a Gram matrix.

    Attributes
    ----------
    values : (3F,) float64, descending, clipped at 0
    vectors : (3F, 3F) float64, column k belongs to ``values[k]``
    """

    values: np.ndarray
    vectors: np.ndarray

    def truncation_error(self, n: int) -> float:
        """``||A - A_n||_F^2``: the energy of the discarded eigenvalues."""
        return float(self.values[n:].sum())

    @property
    def rank(self) -> int:
        """Numerical rank: the eigenvalues above RANK_TOLERANCE x the largest (at least 1, so
        that even a motionless sequence has a basis vector)."""
        largest = float(self.values[0]) if len(self.values) else 0.0
        return max(1, int(np.count_nonzero(self.values > RANK_TOLERANCE * largest)))

    def basis(self, n: int) -> np.ndarray:
        """The first n eigenvectors, (3F, n) float64."""
        return np.ascontiguousarray(self.vectors[:, :n])


@single_threaded_blas()
def eigenbasis(gram: np.ndarray) -> Eigenbasis:
    """Decompose a symmetric Gram matrix (3F, 3F).

    Signs are fixed (largest-magnitude entry of each eigenvector positive) so that the same data
    gives the same archive bytes on any machine and scheduler.
    """
    if gram.ndim != 2 or gram.shape[0] != gram.shape[1]:
        raise ValueError(f"gram must be square, got shape {gram.shape}")
    import scipy.linalg  # here: decoding, which never decomposes, need not import it (0.18 s)

    values, vectors = scipy.linalg.eigh(gram)
    order = np.argsort(values)[::-1]
    values = np.clip(values[order], 0.0, None)
    vectors = vectors[:, order]
    pivot = np.argmax(np.abs(vectors), axis=0)
    signs = np.sign(vectors[pivot, np.arange(vectors.shape[1])])
    signs[signs == 0] = 1.0
    return Eigenbasis(values=values, vectors=np.ascontiguousarray(vectors * signs))
