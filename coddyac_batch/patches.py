"""One patch of the chunked archive: its vertices, connectivity and coefficients, coded on their
own (encoder and decoder side by side; the blob layout is archive/blob.py, FORMAT.md section 5).

A patch's *local* vertices are the vertices it owns (increasing global id), then its ghosts
(increasing global id): corners of its faces owned by other patches. Ghosts take part in the
patch's connectivity but carry no coefficients here, so prediction treats them like the dummy
vertices that close holes: unavailable.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import connectivity, entropy
from .errors import CorruptArchiveError
from .predict import (PredictionPlan, coding_slots, coefficients_from_residuals, plan_for,
                      residuals_from_coefficients)
from .archive.blob import BLOB_STREAMS, pack_blob, unpack_blob

def _ids_stream(ids: np.ndarray) -> bytes:
    """Increasing global ids as gaps minus one (0 for consecutive ids)."""
    gaps = np.diff(np.concatenate([[-1], ids])) - 1
    return entropy.encode_ints(gaps, np.zeros(len(gaps), np.int32), 1)


def _ids_from_stream(data: bytes, count: int, limit: int, what: str) -> np.ndarray:
    gaps = entropy.decode_ints(data, np.zeros(count, np.int32), 1)
    if count and gaps.min() < 0:
        raise CorruptArchiveError(f"{what}: vertex ids not increasing")
    ids = np.cumsum(gaps + 1) - 1
    if count and ids[-1] >= limit:
        raise CorruptArchiveError(f"{what}: vertex id {ids[-1]} out of range (mesh has {limit})")
    return ids


def _prediction(decoded, d2o: np.ndarray, n_owned: int, predictor: str):
    """Coding slots and predictor over the owned vertices; ghosts count as unavailable."""
    owned_only = np.where(d2o < n_owned, d2o, -1)
    slot_of_decoded, original_of_slot = coding_slots(owned_only, n_owned)
    return plan_for(predictor, decoded, slot_of_decoded, n_owned), original_of_slot


@dataclass
class PatchGeometry:
    """What the encoder knows of a patch before N and q are chosen.

    Attributes
    ----------
    owned : (n_owned,) int64 global ids, increasing
    ghosts : (n_ghost,) int64 global ids, increasing
    fixed_streams : tuple of bytes -- owned ids, ghost ids, connectivity, order
    plan : PredictionPlan over the owned vertices in coding order
    original_of_slot : (n_owned,) int64 -- local (= owned rank) vertex of each coding slot
    """

    owned: np.ndarray
    ghosts: np.ndarray
    fixed_streams: tuple
    plan: PredictionPlan
    original_of_slot: np.ndarray

    def residual_stream(self, quantized_owned: np.ndarray) -> bytes:
        """Coded residuals of this patch's quantized coefficients, (n_owned, N) int64 in owned order."""
        q = np.ascontiguousarray(quantized_owned[self.original_of_slot])
        return entropy.encode_residual_matrix(residuals_from_coefficients(q, self.plan))

    def blob(self, quantized_owned: np.ndarray) -> bytes:
        """The patch's bytes in the archive."""
        streams = self.fixed_streams + (self.residual_stream(quantized_owned),)
        return pack_blob(len(self.owned), len(self.ghosts), streams)


def patch_geometry(faces: np.ndarray, owned: np.ndarray, predictor: str) -> PatchGeometry:
    """Connectivity and prediction plan of one patch.

    Parameters
    ----------
    faces : (t, 3) int64, the faces coded in this patch, in global vertex ids
    owned : (n_owned,) int64, increasing global ids of the vertices this patch owns
    predictor : "parallelogram" or "multi-parallelogram"
    """
    owned = np.asarray(owned, dtype=np.int64)
    referenced = np.unique(faces)
    ghosts = np.setdiff1d(referenced, owned, assume_unique=True)
    local_ids = np.concatenate([owned, ghosts])
    order = np.argsort(local_ids, kind="stable")
    local_faces = order[np.searchsorted(local_ids[order], faces)] if len(faces) else faces.reshape(0, 3)
    n_local = len(local_ids)
    conn = connectivity.encode_connectivity(local_faces, n_local)
    order_stream = connectivity.encode_vertex_order(conn.decoded_to_original, n_local)
    plan, original_of_slot = _prediction(conn.decoded, conn.decoded_to_original, len(owned), predictor)
    streams = (_ids_stream(owned), _ids_stream(ghosts), conn.stream, order_stream)
    return PatchGeometry(owned, ghosts, streams, plan, original_of_slot)


@dataclass
class DecodedPatch:
    """A decoded patch: owned ids (n_owned,), faces (t, 3) in global ids, quantized (n_owned, N)."""

    owned: np.ndarray
    faces: np.ndarray
    quantized: np.ndarray


def decode_patch(blob: bytes, n_vertices: int, n_basis: int, predictor: str, what: str) -> DecodedPatch:
    """Inverse of :meth:`PatchGeometry.blob`.

    Parameters
    ----------
    blob : bytes of one patch
    n_vertices : V of the whole mesh (bounds every id)
    n_basis : N
    predictor : from the header
    what : name of the patch in error messages
    """
    f, streams = unpack_blob(blob, what)
    owned_s, ghost_s, conn_s, order_s, res_s = (streams[name] for name in BLOB_STREAMS)
    if f["owned"] > n_vertices or f["ghosts"] > n_vertices:
        raise CorruptArchiveError(f"{what}: more vertices than the mesh has")
    owned = _ids_from_stream(owned_s, f["owned"], n_vertices, f"{what} owned ids")
    ghosts = _ids_from_stream(ghost_s, f["ghosts"], n_vertices, f"{what} ghost ids")
    if np.intersect1d(owned, ghosts).size:
        raise CorruptArchiveError(f"{what}: a vertex is both owned and a ghost")
    n_owned, n_local = len(owned), len(owned) + len(ghosts)
    decoded = connectivity.decode_connectivity(conn_s)
    d2o = connectivity.decode_vertex_order(order_s, decoded, n_local)
    try:
        plan, original_of_slot = _prediction(decoded, d2o, n_owned, predictor)
    except ValueError as exc:
        raise CorruptArchiveError(f"{what}: {exc}") from None
    residuals = entropy.decode_residual_matrix(res_s, n_owned, n_basis)
    quantized = np.empty((n_owned, n_basis), dtype=np.int64)
    quantized[original_of_slot] = coefficients_from_residuals(residuals, plan)
    local_ids = np.concatenate([owned, ghosts])
    faces = local_ids[connectivity.restore_faces(decoded, d2o)]
    return DecodedPatch(owned, faces, quantized)
