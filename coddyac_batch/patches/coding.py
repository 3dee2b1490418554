"""One patch of the chunked archive, encoder and decoder side by side (blob layout:
archive/blob.py, FORMAT.md section 5): the archive codes the whole mesh's connectivity and vertex
order once (:func:`code_connectivity`), and both sides cut the decoded mesh into the same patches
(:mod:`coddyac_batch.patches.partition`). A patch blob then holds only its residuals: its coding
order is the EdgeBreaker traversal of its own faces (:func:`patch_coding`, the same on both
sides), so that it decodes without any other patch. The corners of its faces that another patch
owns are its *ghosts*: prediction treats them like the dummy vertices that close holes,
unavailable. (The patches of older format versions: coddyac_batch/codec/readers.)"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coddyac_batch import connectivity, entropy
from coddyac_batch.archive.blob import pack_blob, unpack_blob
from coddyac_batch.archive.format import BASE_VERSION
from coddyac_batch.errors import CorruptArchiveError
from coddyac_batch.predict import (
    PredictionPlan,
    coding_slots,
    coefficients_from_residuals,
    plan_for,
    residuals_from_coefficients,
)


def owned_prediction(decoded, owned_rank: np.ndarray, n_owned: int, predictor: str):
    """The prediction plan over a patch's owned vertices in coding order, and the owned row of
    each coding slot (``owned_rank``: per decoded vertex, its row among the owned ones, -1 for
    ghosts and dummies). Raises ValueError when the decoded order does not name each owned
    vertex once."""
    slot_of_decoded, original_of_slot = coding_slots(owned_rank, n_owned)
    return plan_for(predictor, decoded, slot_of_decoded, n_owned), original_of_slot


def checked_owned_prediction(decoded, owned_rank: np.ndarray, n_owned: int, predictor: str, what: str):
    """:func:`owned_prediction` of a patch read from an archive, whose ValueError (the decoded
    order does not name each owned vertex once) means a corrupt patch."""
    try:
        return owned_prediction(decoded, owned_rank, n_owned, predictor)
    except ValueError as exc:
        raise CorruptArchiveError(f"{what}: {exc}") from None


@dataclass
class DecodedPatch:
    """A decoded patch (or piece of an old archive): owned ids (n_owned,), faces (t, 3) in global
    ids (empty where the mesh is decoded whole), quantized (n_owned, N), row i the coefficients
    of vertex ``owned[i]``."""

    owned: np.ndarray
    faces: np.ndarray
    quantized: np.ndarray


def code_connectivity(faces: np.ndarray, n_vertices: int) -> tuple[bytes, np.ndarray, np.ndarray]:
    """The whole mesh's 'connectivity' stream, its faces as the decoder restores them (the
    partition must cut these, the same on both sides), and the original id of every decoded
    vertex, which the 'order' stream codes (:func:`connectivity.encode_vertex_order`)."""
    conn = connectivity.encode_connectivity(faces, n_vertices)
    faces = compact_faces(connectivity.restore_faces(conn.decoded, conn.decoded_to_original), n_vertices)
    return conn.stream, faces, conn.decoded_to_original


def compact_faces(faces: np.ndarray, n_vertices: int) -> np.ndarray:
    """int32 faces when every id fits: a driver holds the mesh's faces, and every patch's, until
    the end of the job."""
    return faces.astype(np.int32) if n_vertices < 2 ** 31 else faces


def mesh_patches(parts, faces: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """(faces, owned ids) of every patch of a partition of ``faces``, each in increasing index.

    One stable sort by patch of the faces and one of the vertices, instead of a scan of the
    whole mesh per patch (a 1.8M-vertex mesh has 56 patches of 32768 vertices)."""
    by_face = np.argsort(parts.face_patch, kind="stable")
    by_vertex = np.argsort(parts.owner, kind="stable")
    face_bounds = np.searchsorted(parts.face_patch[by_face], np.arange(parts.n_patches + 1))
    vertex_bounds = np.searchsorted(parts.owner[by_vertex], np.arange(parts.n_patches + 1))
    return [(faces[by_face[face_bounds[p]:face_bounds[p + 1]]], by_vertex[vertex_bounds[p]:vertex_bounds[p + 1]])
            for p in range(parts.n_patches)]


@dataclass
class PatchCoding:
    """How a patch codes its coefficients: both sides build it from the patch's faces
    and owned vertices (which they derive from the archive's global connectivity).

    Attributes
    ----------
    owned : (n_owned,) int64 global ids of the owned vertices, in coding order (the rows of the
        coefficients that ``blob`` and ``residual_stream`` take)
    n_ghosts : int, corners of the patch's faces that other patches own
    plan : PredictionPlan over the owned vertices in coding order
    """

    owned: np.ndarray
    n_ghosts: int
    plan: PredictionPlan

    def residual_stream(self, quantized_owned: np.ndarray) -> bytes:
        """Coded residuals of this patch's quantized coefficients, (n_owned, N) int64 in ``owned`` order."""
        q = np.ascontiguousarray(quantized_owned, dtype=np.int64)
        return entropy.encode_residual_matrix(residuals_from_coefficients(q, self.plan))

    def blob(self, quantized_owned: np.ndarray) -> bytes:
        """The patch's bytes in the archive."""
        return pack_blob(len(self.owned), self.n_ghosts, (self.residual_stream(quantized_owned),))


def local_ids(ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``np.unique(ids, return_inverse=True)`` for non-negative ids: marked in a table over
    their range rather than sorted (a patch's ids are a dense share of the mesh's: measured 3x
    faster than the sort on 32k-vertex patches)."""
    if not ids.size:
        return ids.copy(), np.zeros(0, dtype=np.int64)
    low = int(ids.min())
    table = np.zeros(int(ids.max()) - low + 1, dtype=np.int64)
    table[ids - low] = 1
    present = np.flatnonzero(table)
    table[present] = np.arange(len(present))
    return present + low, table[ids - low]


def patch_coding(faces: np.ndarray, owned: np.ndarray, predictor: str) -> PatchCoding:
    """The coding order and predictor of one patch (FORMAT.md section 5): the
    EdgeBreaker traversal of its faces in local ids (the increasing global ids of its corners and
    owned vertices), the owned vertices in order of first decoded appearance, ghosts unavailable
    to prediction like dummies.

    Parameters
    ----------
    faces : (t, 3) int64, the faces the partition gives this patch, in global vertex ids
    owned : (n_owned,) int64, increasing global ids of the vertices this patch owns (any of them
        may be unreferenced by ``faces``: it is then an isolated vertex of the patch)
    predictor : "parallelogram", "multi-parallelogram" or "weighted-parallelogram"
    """
    owned = np.asarray(owned, dtype=np.int64)
    corners = np.asarray(faces, dtype=np.int64).ravel()
    ids, local_of = local_ids(np.concatenate([corners, owned]))
    decoded, d2o = connectivity.traverse(local_of[:corners.size].reshape(-1, 3), len(ids))
    is_owned = np.zeros(len(ids), dtype=bool)
    is_owned[local_of[corners.size:]] = True
    owned_index = np.cumsum(is_owned) - 1
    local = np.maximum(d2o, 0)
    owned_of_decoded = np.where((d2o >= 0) & is_owned[local], owned_index[local], -1)
    plan, original_of_slot = owned_prediction(decoded, owned_of_decoded, len(owned), predictor)
    return PatchCoding(owned[original_of_slot], int(len(ids) - len(owned)), plan)


def decode_patch(blob: bytes, faces: np.ndarray, owned: np.ndarray, n_basis: int, predictor: str,
                 what: str) -> DecodedPatch:
    """Inverse of :meth:`PatchCoding.blob`, given the patch's faces and owned vertices from the
    partition of the decoded mesh (the returned faces are empty: the mesh is decoded whole)."""
    f, streams = unpack_blob(blob, what, version=BASE_VERSION)
    coding = patch_coding(faces, owned, predictor)
    if f["owned"] != len(coding.owned) or f["ghosts"] != coding.n_ghosts:
        raise CorruptArchiveError(f"{what}: the patch header names {f['owned']} owned and {f['ghosts']} "
                                  f"ghost vertices, the partition of the mesh {len(coding.owned)} and "
                                  f"{coding.n_ghosts}")
    residuals = entropy.decode_residual_matrix(streams["residuals"], f["owned"], n_basis)
    quantized = coefficients_from_residuals(residuals, coding.plan)
    return DecodedPatch(coding.owned, np.zeros((0, 3), np.int64), quantized)
