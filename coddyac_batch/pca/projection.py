"""Projection of trajectories onto a (stored) basis and reconstruction from coefficients."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np

from coddyac_batch.common.determinism import single_threaded_blas
from coddyac_batch.common.kernels import Kernels
from coddyac_batch.pca.gram import trajectories

_kernels = Kernels("coddyac_batch.pca._kernels")

#: Most vertices reconstructed at a time: bounds the float64 temporaries whatever the input size.
RECONSTRUCT_BLOCK = 4096
#: Bytes of one block's float64 product, which sets how many vertices a block has (at least
#: MIN_RECONSTRUCT_BLOCK): small enough to stay in cache for the pass that writes it out, and below
#: the mmap threshold the jobs pin (coddyac_batch.common.memory), where each product would otherwise be
#: a fresh mapping whose page faults cost more than the product (measured: 0.1 s of a 0.13 s
#: block of 33 frames of 169k vertices).
PRODUCT_BYTES = 1 << 19
MIN_RECONSTRUCT_BLOCK = 64


#: A stored basis whose columns keep less than this share of their length independent of the
#: columns before them cannot be refitted to reliably (the encoder never stores one).
MIN_INDEPENDENCE = 0.25


def independence(basis: np.ndarray) -> np.ndarray:
    """How independent each column of ``basis`` (R, N) is of the columns before it: the
    length of its component orthogonal to them over its own length, in [0, 1] (0 for a zero
    column), from a QR decomposition."""
    b = np.asarray(basis, dtype=np.float64)
    if b.shape[1] == 0:
        return np.zeros(0)
    with single_threaded_blas():
        return _shares(np.linalg.qr(b, mode="r"), b)


def _shares(r: np.ndarray, b: np.ndarray) -> np.ndarray:
    """:func:`independence` from the R of ``b = Q R``: |R_kk| over the length of column k."""
    norms = np.linalg.norm(b, axis=0)
    return np.divide(np.abs(np.diag(r)), norms, out=np.zeros(b.shape[1]), where=norms > 0)


class Projection:
    """Least-squares coefficients in ``basis`` of trajectories minus ``mean``, for many chunks.

    The basis as stored (e.g. rounded) is not exactly orthonormal, so the coefficients are
    refitted to it: the least-squares fit makes the reconstruction the best one the decoder can
    produce from that basis, not from the unrounded one. The fit's left inverse
    ``R^-1 Q^T`` (from ``basis = Q R``) is computed once, so each chunk costs one matrix product.

    Parameters
    ----------
    basis : (3F, N) float array, as the decoder will see it; its columns must be independent
        (:func:`independence` at least MIN_INDEPENDENCE), else ValueError
    mean : (3F,) float array subtracted before projecting
    """

    @single_threaded_blas()
    def __init__(self, basis: np.ndarray, mean: np.ndarray):
        b = np.asarray(basis, dtype=np.float64)
        self.n = b.shape[1]
        if self.n:
            q, r = np.linalg.qr(b)
            shares = _shares(r, b)
            if shares.min() < MIN_INDEPENDENCE:
                raise ValueError(f"basis column {int(np.argmin(shares))} of {self.n} is (nearly) a "
                                 "combination of the columns before it: the least-squares refit "
                                 "is ill-posed")
            import scipy.linalg  # here, as in basis.py: not on a decoder's path

            self.left = scipy.linalg.solve_triangular(r, q.T)
        else:
            self.left = np.zeros((0, b.shape[0]))
        self.offset = self.left @ np.asarray(mean, dtype=np.float64)

    @single_threaded_blas()
    def __call__(self, vertices: np.ndarray) -> np.ndarray:
        """(v, N) float64 coefficients of a (F, v, 3) chunk."""
        z = self.left @ trajectories(vertices)
        z -= self.offset[:, None]
        return z.T


def project(vertices: np.ndarray, basis: np.ndarray, mean: np.ndarray) -> np.ndarray:
    """Least-squares coefficients (v, N) float64 of a (F, v, 3) chunk (see :class:`Projection`)."""
    return Projection(basis, mean)(vertices)


@single_threaded_blas()
def reconstruct(coefficients: np.ndarray, basis: np.ndarray, mean: np.ndarray, out: np.ndarray | None = None,
                vertices: np.ndarray | None = None, step: float | None = None, threads: int = 1) -> np.ndarray:
    """Trajectories from coefficients: (v, N) x basis (3F, N) + mean (3F,) -> (F, v, 3) float32,
    computed in float64 a block of vertices at a time. Given ``step``, the coefficients are
    quantized integers, multiplied by it in float64 (as the encoder does when it measures the
    error: the decoders rebuild exactly what it measured).

    Given ``out`` ((F, V, 3) float32, C-contiguous) and ``vertices`` ((v,) distinct ids below V),
    the trajectory of coefficient row i goes to ``out[:, vertices[i]]`` instead (the vertices of
    one basis among several) and ``out`` is returned.

    ``threads`` > 1 computes the blocks on that many threads (for a caller that is not itself one
    of several workers): each block's product is the same single-threaded BLAS call whichever
    thread runs it, so the values do not depend on the count."""
    b = np.asarray(basis, dtype=np.float64)
    m = np.ascontiguousarray(mean, dtype=np.float64)
    frames = b.shape[0] // 3
    if b.shape[0] != 3 * frames or m.shape != (b.shape[0],) or coefficients.shape[1:] != b.shape[1:]:
        raise ValueError(f"coefficients {coefficients.shape}, basis {b.shape} and mean {m.shape} do not agree")
    if out is None:
        out, vertices = np.empty((frames, len(coefficients), 3), dtype=np.float32), np.arange(len(coefficients))
    vertices = np.asarray(vertices, dtype=np.int64)
    fits = out.dtype == np.float32 and out.flags.c_contiguous and out.shape[0] == frames and out.shape[2:] == (3,)
    in_range = not vertices.size or 0 <= vertices.min() <= vertices.max() < out.shape[1]
    if not (fits and in_range and vertices.shape == (len(coefficients),)):
        raise ValueError(f"no place in an output {out.shape} {out.dtype} for {len(coefficients)} "
                         f"trajectories of {frames} frames")
    per_block = min(RECONSTRUCT_BLOCK, max(MIN_RECONSTRUCT_BLOCK, PRODUCT_BYTES // (8 * max(1, b.shape[0]))))
    starts = range(0, len(coefficients), per_block)
    workers = max(1, min(threads, len(starts)))
    # Each worker takes a run of blocks and reuses two buffers for all of them: a fresh
    # block-sized temporary each time is, once freed, trimmed from the heap and faulted back in by
    # the next (measured: 5x the time of the blocks' arithmetic on the main thread).
    runs = [starts[w::workers] for w in range(workers)]

    def rebuild(run: range) -> None:
        scaled = np.empty((per_block, b.shape[1]), dtype=np.float64)
        products = np.empty(b.shape[0] * per_block, dtype=np.float64)
        for a in run:
            n = min(per_block, len(coefficients) - a)
            block = scaled[:n]
            # The same float64 values as ``asarray(coefficients, float64) * step``.
            if step is None:
                np.copyto(block, coefficients[a:a + n], casting="unsafe")
            else:
                np.multiply(coefficients[a:a + n], step, out=block, casting="unsafe")
            product = products[:b.shape[0] * n].reshape(b.shape[0], n)
            np.matmul(b, block.T, out=product)
            _kernels.put_trajectories(product, m, vertices[a:a + n], out)

    if workers > 1:
        with ThreadPoolExecutor(workers) as pool:
            list(pool.map(rebuild, runs))
    else:
        rebuild(runs[0])
    return out
