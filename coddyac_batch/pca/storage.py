"""How the basis and the mean trajectory are stored (:func:`store_basis` on the encoder's side,
:func:`decode_columns` on the decoder's).

``float64`` and ``float32`` keep them as plain arrays. ``quantized`` (the default profile) rounds
each column to a step of its own and codes the integers along time: basis vectors and the mean are
trajectories too, smooth from frame to frame, so the difference to the previous frame (or the
linear extrapolation of the two previous frames) is small.

Steps are allocated so that every column adds the same error: rounding column k with step d_k
perturbs the reconstruction by about ``R d_k^2 / 12 * energy_k`` (R = 3F rows, energy_k the sum of
squares of that column's coefficients), and the fewest bits for a given total put
``d_k = sqrt(12 budget / (R columns energy_k))``. The coefficients are then refitted to the
rounded basis, which recovers part of that error.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

from coddyac_batch import entropy
from coddyac_batch.errors import CorruptArchiveError
from coddyac_batch.pca.projection import independence

#: Temporal predictors of a quantized column: none, previous frame, linear extrapolation.
PREDICTOR_ORDERS = (0, 1, 2)
#: A column stores its step as float32 and its predictor order as one byte.
COLUMN_HEADER = struct.Struct("<fB")
#: Columns past this share the last entropy context.
MAX_CONTEXTS = 32
#: No basis step coarser than this: a unit-norm column quantized with step 1 is already almost
#: gone. (The mean is no unit vector: its steps have no such bound.)
MAX_STEP = 1.0
#: No step finer than this share of the column's largest value: the integers stay below 2^40,
#: far inside what the entropy coder takes, and a float32 input holds no finer detail anyway.
MIN_RELATIVE_STEP = 2.0 ** -40
#: Rounding must leave each stored basis column at least this share of its length independent of
#: the columns before it, so that refitting coefficients to the stored basis stays well posed.
STORED_INDEPENDENCE = 0.5
#: The smallest positive float32 of full precision: steps are stored as float32.
_FLOAT32_TINY = float(np.finfo(np.float32).tiny)


def column_steps(rows: int, energies: np.ndarray, budget: float, peaks: np.ndarray,
                 largest: np.ndarray) -> np.ndarray:
    """Quantization step of each column for a total squared-error ``budget``.

    Parameters
    ----------
    rows : int, R = 3F
    energies : (K,) float64, the sum of squared coefficients multiplying each column
    budget : float > 0
    peaks : (K,) float64, the largest magnitude in each column (bounds the step from below)
    largest : (K,) float64, the coarsest step each column may have (MAX_STEP, or inf)
    """
    e = np.maximum(np.asarray(energies, dtype=np.float64), 1e-300)
    steps = np.sqrt(12.0 * budget / (rows * len(e) * e))
    steps = np.minimum(steps, largest)
    steps = np.maximum(steps, np.asarray(peaks, dtype=np.float64) * MIN_RELATIVE_STEP)
    return _as_stored(steps)


def _as_stored(steps: np.ndarray) -> np.ndarray:
    # float32 is how the step is stored: the encoder must use exactly what the decoder reads.
    return np.maximum(steps, _FLOAT32_TINY).astype(np.float32).astype(np.float64)


def encode_basis(basis: np.ndarray, steps: np.ndarray) -> tuple[bytes, np.ndarray, np.ndarray]:
    """:func:`encode_columns` for basis columns, none of which rounding may make dependent on
    the columns before it: a column whose step would (a column of little energy gets a coarse
    step, and may round to zero or to a copy of another) gets finer steps until it no longer does.
    Returns (stream, stored columns, the steps coded).

    Parameters
    ----------
    basis : (R, K) float64 with orthonormal columns
    steps : (K,) float64 from :func:`column_steps` (float32 values, as every refined one is)
    """
    steps = np.asarray(steps, dtype=np.float64)
    floor = _as_stored(np.abs(basis).max(axis=0, initial=0.0) * MIN_RELATIVE_STEP)
    while True:
        stream, stored = encode_columns(basis, steps)
        weak = independence(stored) < STORED_INDEPENDENCE
        if not weak.any() or np.all(steps[weak] <= floor[weak]):
            return stream, stored, steps
        steps = np.where(weak, np.maximum(_as_stored(steps / 2), floor), steps)


def _temporal_residuals(q: np.ndarray, order: int) -> np.ndarray:
    """Residual of a (F, 3) column of integers under the temporal predictor ``order``."""
    pred = np.zeros_like(q)
    if order >= 1 and len(q) > 1:
        pred[1:] = q[:-1]
    if order == 2 and len(q) > 2:
        pred[2:] = 2 * q[1:-1] - q[:-2]
    return q - pred


def _from_residuals(r: np.ndarray, order: int) -> np.ndarray:
    """Inverse of :func:`_temporal_residuals` (running sums, one per predictor order)."""
    if order == 0 or len(r) < 2:
        return r.copy() if order == 0 else np.cumsum(r, axis=0)
    if order == 1:
        return np.cumsum(r, axis=0)
    # r[1] is a first difference, r[2:] second differences.
    return np.cumsum(np.concatenate([r[:1], np.cumsum(r[1:], axis=0)]), axis=0)


def _cost(r: np.ndarray) -> float:
    return float(np.log2(1.0 + np.abs(r)).sum())


def encode_columns(columns: np.ndarray, steps: np.ndarray, ranks: np.ndarray | None = None) -> tuple[bytes, np.ndarray]:
    """Quantize and code trajectory-shaped columns.

    Parameters
    ----------
    columns : (R, K) float64, R = 3F rows in frame-major xyz order
    steps : (K,) float64 from :func:`column_steps`
    ranks : (K,) int, each column's entropy context (past MAX_CONTEXTS, the last): its rank in
        its basis (default ``0 .. K-1``: one basis)

    Returns
    -------
    stream : bytes
    stored : (R, K) float64, exactly what :func:`decode_columns` returns
    """
    rows, k = columns.shape
    header = bytearray()
    residuals = []
    stored = np.empty((rows, k))
    for j in range(k):
        q = np.round(columns[:, j] / steps[j]).astype(np.int64).reshape(-1, 3)
        candidates = [_temporal_residuals(q, order) for order in PREDICTOR_ORDERS]
        order = int(np.argmin([_cost(r) for r in candidates]))
        header += COLUMN_HEADER.pack(steps[j], order)
        residuals.append(candidates[order].ravel())
        stored[:, j] = q.ravel() * steps[j]
    values = np.concatenate(residuals) if residuals else np.zeros(0, np.int64)
    contexts = _contexts(rows, k, ranks)
    return bytes(header) + entropy.encode_ints(values, contexts, MAX_CONTEXTS), stored


def _contexts(rows: int, k: int, ranks: np.ndarray | None) -> np.ndarray:
    ranks = np.arange(k) if ranks is None else np.asarray(ranks, dtype=np.int64)
    return np.repeat(np.minimum(ranks, MAX_CONTEXTS - 1), rows).astype(np.int32)


def decode_columns(stream: bytes, rows: int, k: int, what: str = "basis",
                   ranks: np.ndarray | None = None) -> np.ndarray:
    """Inverse of :func:`encode_columns`: (R, K) float64."""
    size = COLUMN_HEADER.size * k
    if len(stream) < size:
        raise CorruptArchiveError(f"stream '{what}': {len(stream)} bytes, shorter than its {size}-byte header")
    steps, orders = np.empty(k), np.empty(k, dtype=np.int64)
    for j in range(k):
        steps[j], orders[j] = COLUMN_HEADER.unpack_from(stream, COLUMN_HEADER.size * j)
    if np.any(orders > max(PREDICTOR_ORDERS)) or not np.all(np.isfinite(steps)) or np.any(steps <= 0):
        raise CorruptArchiveError(f"stream '{what}': bad column step or predictor")
    # The contexts take 4 bytes a value: refuse a header's (rows, k) before building them.
    if rows * k > entropy.INTS_PER_BYTE * (len(stream) - size):
        raise CorruptArchiveError(f"stream '{what}': {len(stream) - size} bytes cannot hold {k} columns "
                                  f"of {rows} rows")
    values = entropy.decode_ints(stream[size:], _contexts(rows, k, ranks), MAX_CONTEXTS)
    out = np.empty((rows, k))
    for j in range(k):
        r = values[j * rows:(j + 1) * rows].reshape(-1, 3)
        out[:, j] = _from_residuals(r, int(orders[j])).ravel() * steps[j]
    return out


@dataclass
class StoredBasis:
    """One basis and mean as the decoder will see them, and how they are stored on their own.

    Attributes
    ----------
    basis : (3F, N) float64 -- what the decoder multiplies by
    mean : (3F,) float64 -- what the decoder adds (zeros without a mean)
    arrays : dict -- "basis" / "mean" plain arrays for the archive (float codecs)
    streams : dict -- "basis" / "mean" coded streams (quantized codec)
    steps : (N,) float64 basis column steps, and mean_step, as coded (quantized codec)
    """

    basis: np.ndarray
    mean: np.ndarray
    arrays: dict
    streams: dict
    steps: np.ndarray | None = None
    mean_step: float | None = None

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
    stream, stored, coded_steps = encode_basis(basis, steps[:basis.shape[1]])
    streams = {"basis": stream}
    stored_mean, mean_step = zero, None
    if mean is not None:
        streams["mean"], m = encode_columns(mean[:, None], steps[-1:])
        stored_mean, mean_step = m[:, 0], float(steps[-1])
    return StoredBasis(stored, stored_mean, {}, streams, coded_steps, mean_step)


def join_bases(cells: list[StoredBasis]) -> tuple[dict, dict]:
    """The archive's "basis" and "mean" (streams, arrays) for the bases of its cells (FORMAT.md
    section 4): one cell's as they are; several cells' (quantized only) coded together, every
    cell's columns in turn, each in the context of its rank in its basis, and the means as one
    column each, sharing one context (they are alike)."""
    if len(cells) == 1:
        return cells[0].streams, cells[0].arrays
    if any(cell.steps is None for cell in cells):
        raise ValueError("only quantized bases of several cells are stored together")
    columns = np.column_stack([cell.basis for cell in cells])
    ranks = np.concatenate([np.arange(cell.basis.shape[1]) for cell in cells])
    streams = {"basis": encode_columns(columns, np.concatenate([cell.steps for cell in cells]), ranks)[0]}
    if cells[0].mean_step is not None:
        means = np.column_stack([cell.mean for cell in cells])
        streams["mean"] = encode_columns(means, np.array([cell.mean_step for cell in cells]),
                                         np.zeros(len(cells), dtype=np.int64))[0]
    return streams, {}


def decode_bases(streams: dict, arrays: dict, rows: int, sizes: list[int], has_mean: bool) -> list[tuple]:
    """Inverse of :func:`join_bases`: the (basis (3F, N_k), mean (3F,)) float64 of every cell
    whose basis sizes are ``sizes``, from the archive's streams (quantized) or arrays (float
    codecs, one cell)."""
    if "basis" not in streams:
        mean = arrays["mean"].astype(np.float64) if has_mean else np.zeros(rows)
        return [(arrays["basis"].astype(np.float64), mean)]
    ranks = np.concatenate([np.arange(n) for n in sizes])
    columns = decode_columns(streams["basis"], rows, int(ranks.size), "basis", ranks)
    if has_mean:
        means = decode_columns(streams["mean"], rows, len(sizes), "mean", np.zeros(len(sizes), dtype=np.int64))
    else:
        means = np.zeros((rows, len(sizes)))
    bounds = np.concatenate([[0], np.cumsum(sizes)])
    return [(columns[:, a:b], means[:, k]) for k, (a, b) in enumerate(zip(bounds[:-1], bounds[1:]))]
