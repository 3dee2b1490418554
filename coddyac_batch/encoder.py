"""The CoDDyaC encoder (paper section 3, steps 1 to 6), in memory over vertex chunks.

1. trajectories as columns of a 3F x V matrix (never formed whole: chunks of vertices);
2. PCA: the 3F x 3F Gram matrix accumulated chunk by chunk, eigen-decomposed;
3. each vertex's coefficients in the first N eigenvectors;
4. EdgeBreaker traversal of the connectivity; each new vertex predicted from decoded ones;
5. residuals quantized (on the integer lattice, so decoded values replace the originals) and
   arithmetic coded;
6. the basis stored.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import metrics
from .archive import FORMAT_VERSION, ArchiveContents
from .archive.blob import patch_index
from .errors import InputError
from .pca import eigenbasis, gram_chunk, gram_combine, gram_finalize, project, reconstruct
from .pca.gram import centered_energy
from .pca.storage import column_steps, encode_columns
from .partition import partition
from .patches import patch_geometry
from .ratecontrol import choose_basis_and_step, quantization_error
from .settings import PROFILES, Settings

#: Largest |quantized coefficient| allowed, far inside int64 so predictor sums never overflow.
MAX_QUANTIZED = 2 ** 40
#: Most basis vectors considered when choosing N.
MAX_BASIS = 256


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


def _chunks(n: int, size: int):
    for start in range(0, n, size):
        yield start, min(n, start + size)


def _project_all(vertices, basis, mean, chunk):
    return np.concatenate([project(vertices[:, a:b], basis, mean) for a, b in _chunks(vertices.shape[1], chunk)])


def _quantize(coefficients: np.ndarray, step: float) -> np.ndarray:
    q = np.round(coefficients / step)
    if q.size and np.abs(q).max() > MAX_QUANTIZED:
        raise InputError(f"step {step:g} is too small for coefficients of magnitude "
                         f"{np.abs(coefficients).max():g} (more than 2^40 steps)")
    return q.astype(np.int64)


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
    weights = np.concatenate([energies, [float(n_vertices)] if mean is not None else []])
    steps = column_steps(rows, weights, max(budget, 1e-300))
    stream, stored = encode_columns(basis, steps[:basis.shape[1]])
    streams = {"basis": stream}
    stored_mean = zero
    if mean is not None:
        streams["mean"], m = encode_columns(mean[:, None], steps[-1:])
        stored_mean = m[:, 0]
    return StoredBasis(stored, stored_mean, {}, streams)


def encode(vertices: np.ndarray, faces: np.ndarray, settings: Settings = Settings()) -> EncodeResult:
    """Compress one animation.

    Parameters
    ----------
    vertices : (F, V, 3) float32, validated
    faces : (T, 3) int64, validated
    settings : Settings

    Returns
    -------
    EncodeResult
    """
    profile = PROFILES[settings.profile]
    frames, n_vertices, _ = vertices.shape
    rows = 3 * frames
    if settings.basis_size is not None and settings.basis_size > rows:
        raise InputError(f"--basis {settings.basis_size} exceeds 3 x frames = {rows}")
    parts = partition(vertices[0], faces, settings.patch_vertices)
    geometries = [patch_geometry(faces[parts.patch_faces(faces, p)], parts.owned(p), profile.predictor)
                  for p in range(parts.n_patches)]

    chunk = settings.chunk_vertices
    part = gram_combine(gram_chunk(vertices[:, a:b]) for a, b in _chunks(n_vertices, chunk))
    gram, mean64 = gram_finalize(part, center=profile.subtract_mean)
    eig = eigenbasis(gram)
    mean = mean64 if profile.subtract_mean else None
    denominator = centered_energy(part)
    budget = (settings.target_kg / 100.0) ** 2 * max(denominator, 0.0)
    if budget <= 0:
        # A sequence that never leaves its centroids: any error is infinite KG; aim for tiny.
        budget = 1e-12 * max(float(np.trace(part.gram)), 1e-30)

    n_max = settings.basis_size or min(rows, MAX_BASIS, max(n_vertices, 1))
    full = _project_all(vertices, eig.basis(n_max), mean64, chunk)
    # Rounding the basis costs bits per basis value (3F per vector), rounding coefficients per
    # vertex (V per vector): at the rate optimum their errors stand in the ratio 3F : V.
    basis_share = rows / (rows + n_vertices) if profile.basis_codec == "quantized" else 0.0

    def basis_budget(n: int, step: float) -> float:
        return quantization_error(full[:, :n], step) * rows / n_vertices

    def stored_for(n: int, step: float) -> StoredBasis:
        return store_basis(profile.basis_codec, eig.basis(n), mean, eig.values[:n], n_vertices,
                           basis_budget(n, step))

    def measure_bits(n: int, step: float) -> int:
        q = _quantize(full[:, :n], step)
        coded = sum(len(g.residual_stream(q[g.owned])) for g in geometries)
        return 8 * coded + stored_for(n, step).bits

    n, step = choose_basis_and_step(eig.values, full, budget, measure_bits,
                                    basis_size=settings.basis_size, step=settings.step,
                                    coefficient_share=1.0 - basis_share)
    auto_step = settings.step is None
    for _ in range(8):
        stored = stored_for(n, step)
        coeffs = _project_all(vertices, stored.basis, stored.mean, chunk)
        quantized = _quantize(coeffs, step)
        decoded = reconstruct(quantized * step, stored.basis, stored.mean)
        error = metrics.error_report(vertices, decoded)
        # Rounding the basis makes the error model only nearly exact: tighten the step until the
        # target holds (unless the user fixed it, or a fixed N alone misses the target).
        if not auto_step or error["kg"] <= settings.target_kg or eig.truncation_error(n) >= budget:
            break
        step *= 0.97 * min(1.0, settings.target_kg / max(error["kg"], 1e-300))
    blobs = [g.blob(quantized[g.owned]) for g in geometries]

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
        "mean": mean is not None,
        "chunk_vertices": int(settings.patch_vertices),
        "patches": int(parts.n_patches),
        "error": {k: float(v) for k, v in error.items()},
    }
    streams = {"patch_index": patch_index(blobs), "patches": b"".join(blobs), **stored.streams}
    contents = ArchiveContents(header=header, streams=streams, basis=stored.arrays.get("basis"),
                               mean=stored.arrays.get("mean"))
    return EncodeResult(contents, error)
