"""Exact error metrics between an original and a decoded animation.

All three metrics come from one pass over vertex chunks, in float64:

- **KG error** (Karni & Gotsman): ``100 * ||A - A'||_F / ||A - E(A)||_F``, ``A`` the original
  (all frames, vertices, coordinates), ``E(A)`` each frame's mean vertex position repeated over its
  vertices.  When the denominator is exactly zero (a mesh that never leaves its per-frame
  centroid, e.g. a single vertex) KG is defined as ``0.0`` if the decoded animation is exact and
  ``inf`` otherwise.
- **MSE**: mean over frames, vertices and coordinates of the squared error (the paper's measure).
- **max error**: largest Euclidean distance between a decoded vertex and its original (over all
  frames and vertices).

The denominator needs per-frame means over *all* vertices, which a chunk does not see.  Each chunk
therefore contributes, per frame and coordinate, its vertex count, mean and sum of squared
deviations from its own mean; partials combine exactly with the pairwise update of Chan, Golub &
LeVeque (no ``sum(x^2) - sum(x)^2/n`` cancellation, which is severe for a mesh far from the
origin).  Means are kept relative to a per-frame shift (a vertex of the chunk), so that the
difference of two chunk means, on which the update depends to first order, carries rounding of
the size of the mesh's extent rather than of its distance from the origin.

The pieces follow the dask chunk / combine / aggregate pattern: :func:`error_chunk`,
:func:`error_combine`, :func:`error_aggregate`, which the encoder's tasks and
:func:`error_report` use. :func:`error_chunk` is a numba kernel (``_kernels.py``) that reads the
chunk in place, in any dtype and strides; tests/naive/metrics.py is its numpy twin.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

from coddyac_batch.common.kernels import Kernel

error_chunk_kernel = Kernel("coddyac_batch.metrics._kernels", "error_chunk_kernel")

__all__ = [
    "REPORT_BLOCK_VERTICES",
    "error_aggregate",
    "error_chunk",
    "error_combine",
    "error_report",
    "kg_error",
    "max_error",
    "mse",
]

#: Vertices per chunk read at once by :func:`error_report` (from a memory map or zarr array, a
#: chunk is what is held in memory; the kernel itself allocates only (F, 3) arrays).
REPORT_BLOCK_VERTICES = 16384


def _check_pair(original, decoded, what: str) -> tuple[int, int]:
    so, sd = tuple(original.shape), tuple(decoded.shape)
    if len(so) != 3 or so[2] != 3:
        raise ValueError(f"{what}: original has shape {so}, expected (frames, vertices, 3)")
    if sd != so:
        raise ValueError(f"{what}: decoded has shape {sd} but original has shape {so}")
    if so[0] == 0:
        raise ValueError(f"{what}: arrays of shape {so} have no frames")
    return int(so[0]), int(so[1])


def error_chunk(original_chunk, decoded_chunk) -> dict:
    """Partial error statistics of one vertex chunk.

    Parameters
    ----------
    original_chunk, decoded_chunk : (F, v, 3) array_like of real numbers
        The same vertices (all frames) of the original and decoded animation.  Any real dtype and
        any strides; the inputs are read in place (no float64 copies) and never modified.

    Returns
    -------
    partial : dict
        ``n`` (int, vertices), ``sse`` (float, sum of squared errors), ``max_sq`` (float, largest
        squared vertex distance; ``-inf`` for an empty chunk), ``shift`` ((F, 3) float64, a
        per-frame reference point), ``mean`` ((F, 3) float64, per-frame mean of the original
        chunk minus ``shift``), ``m2`` ((F, 3) float64, per-frame sum of squared deviations of
        the original chunk from its mean).

    Notes
    -----
    Computed by a numba kernel (``_metrics_kernels.error_chunk_kernel``) in float64 scalars;
    :func:`_error_chunk_reference` is the numpy formulation it is tested against (equal up to
    the summation order of ``sse``; ``max_sq`` bit-identical).
    """
    original_chunk = np.asarray(original_chunk)
    decoded_chunk = np.asarray(decoded_chunk)
    n_frames, n = _check_pair(original_chunk, decoded_chunk, "error_chunk")
    if n == 0:
        return _empty_partial(n_frames)
    a = _kernel_operand(original_chunk)
    d = _kernel_operand(decoded_chunk)
    shift = np.empty((n_frames, 3))
    mean = np.empty((n_frames, 3))
    m2 = np.empty((n_frames, 3))
    sse, max_sq = error_chunk_kernel(a, d, shift, mean, m2)
    return {
        "n": n,
        "sse": float(sse),
        "max_sq": float(max_sq),
        "shift": shift,
        "mean": mean,
        "m2": m2,
    }


def _kernel_operand(x: np.ndarray) -> np.ndarray:
    """``x`` as a native float32 or float64 array, converted only where needed (exactly where the
    float64 the reference uses would be exact too)."""
    dt = x.dtype
    if dt.kind == "f" and dt.itemsize in (4, 8):
        return x if dt.isnative else x.astype(dt.newbyteorder("="))
    if dt.kind == "b" or dt == np.float16 or (dt.kind in "iu" and dt.itemsize <= 2):
        return x.astype(np.float32)  # exact: at most 16 significant bits
    # Wider integers, long double, objects...: what the reference does.
    return np.asarray(x, dtype=np.float64)


def _empty_partial(n_frames: int) -> dict:
    return {
        "n": 0,
        "sse": 0.0,
        "max_sq": -math.inf,
        "shift": np.zeros((n_frames, 3)),
        "mean": np.zeros((n_frames, 3)),
        "m2": np.zeros((n_frames, 3)),
    }


def _combine_two(p: dict, q: dict) -> dict:
    if p["mean"].shape != q["mean"].shape:
        raise ValueError(
            f"cannot combine partials of {p['mean'].shape[0]} and {q['mean'].shape[0]} frames"
        )
    if q["n"] == 0:
        return p
    if p["n"] == 0:
        return q
    n = p["n"] + q["n"]
    # The shifts are input coordinates, so their difference is (nearly always) exact.
    delta = (q["shift"] - p["shift"]) + (q["mean"] - p["mean"])
    mean = p["mean"] + delta * (q["n"] / n)
    m2 = p["m2"] + q["m2"] + delta * delta * (p["n"] * q["n"] / n)
    # np.maximum, unlike max(), propagates a NaN from a broken decode.
    max_sq = float(np.maximum(p["max_sq"], q["max_sq"]))
    return {
        "n": n,
        "sse": p["sse"] + q["sse"],
        "max_sq": max_sq,
        "shift": p["shift"],
        "mean": mean,
        "m2": m2,
    }


def error_combine(partials: Iterable[dict]) -> dict:
    """Combine partials of disjoint vertex sets (same frames) into one partial.

    Raises
    ------
    ValueError
        No partials, or partials with different frame counts.
    """
    partials = list(partials)
    if not partials:
        raise ValueError("error_combine needs at least one partial")
    # Pairwise tree: rounding grows with log(chunks) rather than with the chunk count.
    while len(partials) > 1:
        paired = [
            _combine_two(partials[i], partials[i + 1]) for i in range(0, len(partials) - 1, 2)
        ]
        if len(partials) % 2:
            paired.append(partials[-1])
        partials = paired
    return partials[0]


def error_over_frames(partials: Iterable[dict], weights: Iterable[float] | None = None) -> dict[str, float]:
    """The report ``{"kg", "mse", "max_error"}`` of partials over disjoint sets of frames (each
    over the same vertices), their squared errors and energies weighed by ``weights`` (None: all
    1). A temporal segment weighs each frame it shares with the next by its share of the frame
    (:func:`coddyac_batch.codec.segments.frame_weights`)."""
    partials = list(partials)
    weights = [1.0] * len(partials) if weights is None else list(weights)
    sse = sum(w * float(p["sse"]) for w, p in zip(weights, partials))
    energy = sum(w * float(p["m2"].sum()) for w, p in zip(weights, partials))
    values = sum(w * 3 * p["n"] * p["mean"].shape[0] for w, p in zip(weights, partials))
    max_sq = float(np.max([p["max_sq"] for p in partials]))  # a NaN from a broken decode propagates
    if energy > 0.0:
        kg = 100.0 * math.sqrt(sse) / math.sqrt(energy)
    else:
        kg = 0.0 if sse == 0.0 else (math.nan if math.isnan(sse) else math.inf)
    return {"kg": kg, "mse": sse / values, "max_error": math.sqrt(max(max_sq, 0.0))}


def error_aggregate(partial: dict) -> dict[str, float]:
    """Turn a (combined) partial into the report ``{"kg", "mse", "max_error"}``.

    Raises
    ------
    ValueError
        The partial covers no vertices.
    """
    n = partial["n"]
    if n == 0:
        raise ValueError("no vertices: the error of an empty animation is undefined")
    n_frames = partial["mean"].shape[0]
    sse = float(partial["sse"])
    denominator = float(partial["m2"].sum())
    if denominator > 0.0:
        kg = 100.0 * math.sqrt(sse) / math.sqrt(denominator)
    elif sse == 0.0:
        kg = 0.0
    elif math.isnan(sse):
        kg = math.nan
    else:
        kg = math.inf
    max_sq = float(partial["max_sq"])
    return {
        "kg": kg,
        "mse": sse / (n_frames * n * 3),
        "max_error": math.sqrt(max_sq) if not math.isnan(max_sq) else math.nan,
    }


def error_report(
    original, decoded, *, block_vertices: int = REPORT_BLOCK_VERTICES
) -> dict[str, float]:
    """KG error, MSE and max error of a decoded animation, in one chunked pass.

    Parameters
    ----------
    original, decoded : (F, V, 3) array_like of real numbers
        Anything with ``.shape`` and ``[:, a:b]`` slicing (numpy arrays, memory maps, zarr
        arrays); each chunk is read once and converted to float64.
    block_vertices : int
        Vertices per chunk (bounds memory; the result does not depend on it beyond rounding).

    Returns
    -------
    report : dict
        ``{"kg": float, "mse": float, "max_error": float}``; see the module docstring for the
        zero-denominator convention of ``kg``.

    Raises
    ------
    ValueError
        Shapes differ or are not (F, V, 3), no frames or vertices, bad ``block_vertices``.
    """
    if not hasattr(original, "shape"):
        original = np.asarray(original)
    if not hasattr(decoded, "shape"):
        decoded = np.asarray(decoded)
    _, n_vertices = _check_pair(original, decoded, "error_report")
    chunk = int(block_vertices)
    if chunk < 1:
        raise ValueError(f"block_vertices must be at least 1, got {block_vertices!r}")
    if n_vertices == 0:
        raise ValueError("no vertices: the error of an empty animation is undefined")
    return error_aggregate(error_combine(
        error_chunk(original[:, start:start + chunk], decoded[:, start:start + chunk])
        for start in range(0, n_vertices, chunk)))


def kg_error(original, decoded, *, block_vertices: int = REPORT_BLOCK_VERTICES) -> float:
    """KG error ``100 * ||A - A'||_F / ||A - E(A)||_F`` (see :func:`error_report`)."""
    return error_report(original, decoded, block_vertices=block_vertices)["kg"]


def mse(original, decoded, *, block_vertices: int = REPORT_BLOCK_VERTICES) -> float:
    """Mean over frames, vertices and coordinates of the squared error (see ``error_report``)."""
    return error_report(original, decoded, block_vertices=block_vertices)["mse"]


def max_error(original, decoded, *, block_vertices: int = REPORT_BLOCK_VERTICES) -> float:
    """Largest Euclidean distance from a decoded vertex to its original (see ``error_report``)."""
    return error_report(original, decoded, block_vertices=block_vertices)["max_error"]
