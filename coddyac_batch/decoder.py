"""The CoDDyaC decoder: connectivity first, then the coefficients at each new vertex, then
trajectories = basis x coefficients (+ mean)."""

from __future__ import annotations

import numpy as np

from . import connectivity, entropy
from .archive import ArchiveContents
from .encoder import prediction_plan
from .errors import CorruptArchiveError
from .pca import reconstruct
from .pca.storage import decode_columns
from .predict import coding_slots, coefficients_from_residuals


def stored_basis(contents: ArchiveContents) -> tuple[np.ndarray, np.ndarray]:
    """The basis (3F, N) and mean (3F,) as float64, whichever way they are stored."""
    h = contents.header
    rows = 3 * h["frames"]
    if h["basis_codec"] == "quantized":
        basis = decode_columns(contents.streams["basis"], rows, h["basis_size"], "basis")
        mean = decode_columns(contents.streams["mean"], rows, 1, "mean")[:, 0] if h["mean"] else np.zeros(rows)
        return basis, mean
    basis = contents.basis.astype(np.float64)
    mean = contents.mean.astype(np.float64) if contents.mean is not None else np.zeros(rows)
    return basis, mean


def decode(contents: ArchiveContents) -> tuple[np.ndarray, np.ndarray]:
    """Decompress archive contents.

    Returns
    -------
    vertices : (F, V, 3) float32 in the input's vertex order
    faces : (T, 3) int64, the input's faces (orientation kept, canonical order)
    """
    h = contents.header
    where = contents.path or "archive"
    n_vertices, n = h["vertices"], h["basis_size"]
    decoded = connectivity.decode_connectivity(contents.streams["connectivity"])
    d2o = connectivity.decode_vertex_order(contents.streams["order"], decoded, n_vertices)
    try:
        slot_of_decoded, original_of_slot = coding_slots(d2o, n_vertices)
    except ValueError as exc:
        raise CorruptArchiveError(f"{where}: stream 'order': {exc}") from None
    plan = prediction_plan(h["predictor"], decoded, slot_of_decoded, n_vertices)
    residuals = entropy.decode_residual_matrix(contents.streams["residuals"], n_vertices, n)
    quantized = np.empty((n_vertices, n), dtype=np.int64)
    quantized[original_of_slot] = coefficients_from_residuals(residuals, plan)
    basis, mean = stored_basis(contents)
    vertices = reconstruct(quantized * h["step"], basis, mean)
    faces = connectivity.restore_faces(decoded, d2o)
    if len(faces) != h["triangles"]:
        raise CorruptArchiveError(f"{where}: stream 'connectivity' gives {len(faces)} triangles, "
                                  f"header says {h['triangles']}")
    return vertices, faces
