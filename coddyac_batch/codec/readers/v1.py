"""Format version 1 (read only): one EdgeBreaker traversal of the whole mesh, its vertex order,
and one residual stream. The whole archive is one job."""

from __future__ import annotations

import numpy as np

from coddyac_batch import connectivity, entropy
from coddyac_batch.codec.readers.job import PatchJob, VersionReader
from coddyac_batch.errors import CorruptArchiveError
from coddyac_batch.patches import DecodedPatch
from coddyac_batch.predict import coding_slots, coefficients_from_residuals, plan_for


def decode_mesh(residuals: bytes, connectivity_stream: bytes, order: bytes, n_vertices: int, n_basis: int,
                predictor: str, what: str) -> DecodedPatch:
    """The whole mesh as one piece: every vertex owned, the faces restored."""
    decoded = connectivity.decode_connectivity(connectivity_stream, 1)
    d2o = connectivity.decode_vertex_order(order, decoded, n_vertices, format_version=1)
    try:
        slot_of_decoded, original_of_slot = coding_slots(d2o, n_vertices)
    except ValueError as exc:
        raise CorruptArchiveError(f"{what}: stream 'order': {exc}") from None
    plan = plan_for(predictor, decoded, slot_of_decoded, n_vertices)
    quantized = coefficients_from_residuals(entropy.decode_residual_matrix(residuals, n_vertices, n_basis), plan)
    return DecodedPatch(np.asarray(original_of_slot, np.int64), connectivity.restore_faces(decoded, d2o), quantized)


def stored_blobs(contents, where: str) -> list:
    return [contents.streams["residuals"]]


def jobs(contents, blobs: list, where: str):
    h, s = contents.header, contents.streams
    args = (s["connectivity"], s["order"], h["vertices"], h["basis_size"], h["predictor"], where)
    return [PatchJob(decode_mesh, blobs[0], args, h["vertices"])], None


READER = VersionReader(stored_blobs, jobs)
