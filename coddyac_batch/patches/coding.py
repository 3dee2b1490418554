"""One patch of the chunked archive: which of the mesh's vertices it owns, the order it codes
them in and how it predicts them (encoder and decoder side by side; blob layout: archive/blob.py,
FORMAT.md section 5).

Version 5 (written): the archive codes the whole mesh's connectivity and vertex order once, and
both sides cut the decoded mesh into the same patches (:mod:`coddyac_batch.patches.partition`). A patch
blob then holds only its residuals: its coding order is the EdgeBreaker traversal of its own faces
(:func:`patch_coding`, the same on both sides), so that it decodes without any other patch. The
corners of its faces that another patch owns are its *ghosts*: prediction treats them like the
dummy vertices that close holes, unavailable.

Versions 3 and 4 (read only): the vertex-order stream of each patch gives the *global* id of
every decoded vertex, so one stream says both which vertices the patch holds and in which order.
A patch's *local* vertices are its distinct ids in order of first appearance; a flag per local
vertex, coded in the context "on the border of this patch's faces", says whether it is a ghost.

Version 2 (read only): owned ids and ghost ids as increasing id lists, local ids = owned then
ghosts, each in increasing global id.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import connectivity, entropy
from ..errors import CorruptArchiveError
from ..predict import (PredictionPlan, coding_slots, coefficients_from_residuals, plan_for,
                      residuals_from_coefficients)
from ..archive.blob import pack_blob, unpack_blob

#: Contexts of the ghost-flag stream: interior vertex, border vertex.
FLAG_CONTEXTS = 2


def _prediction(decoded, owned_rank: np.ndarray, n_owned: int, predictor: str):
    """Coding slots and predictor over the owned vertices (``owned_rank``: per decoded vertex, its
    row among the owned ones, -1 for ghosts and dummies)."""
    slot_of_decoded, original_of_slot = coding_slots(owned_rank, n_owned)
    return plan_for(predictor, decoded, slot_of_decoded, n_owned), original_of_slot


@dataclass
class _LocalView:
    """What both sides derive from the connectivity and the global ids of a version-3 or -4 patch.

    ids : (n_local,) int64 global id of each local vertex (order of first appearance)
    local_of_decoded : (V',) int64 local vertex of each decoded vertex, -1 at dummies
    faces : (t, 3) int64 faces in local ids
    border : (n_local,) bool, vertex on an edge that only one of the patch's faces has
    """

    ids: np.ndarray
    local_of_decoded: np.ndarray
    faces: np.ndarray
    border: np.ndarray


def _local_view(decoded, global_of_decoded: np.ndarray) -> _LocalView:
    real = np.flatnonzero(global_of_decoded >= 0)
    ids_in_order = global_of_decoded[real]
    distinct, first, inverse = np.unique(ids_in_order, return_index=True, return_inverse=True)
    # Local numbering by first appearance: rank of each distinct id's first decoded position.
    rank = np.empty(len(distinct), dtype=np.int64)
    rank[np.argsort(first, kind="stable")] = np.arange(len(distinct))
    local_of_decoded = np.full(len(global_of_decoded), -1, dtype=np.int64)
    local_of_decoded[real] = rank[inverse]
    ids = np.empty(len(distinct), dtype=np.int64)
    ids[rank] = distinct
    faces = connectivity.restore_faces(decoded, local_of_decoded)
    return _LocalView(ids, local_of_decoded, faces, _border_vertices(faces, len(ids)))


def _owned_rank(local_of_decoded: np.ndarray, ghost: np.ndarray) -> np.ndarray:
    """Row of each decoded vertex among the owned ones (local order), -1 for ghosts and dummies."""
    rank = np.where(ghost, -1, np.cumsum(~ghost) - 1)
    return np.where(local_of_decoded >= 0, rank[np.maximum(local_of_decoded, 0)], -1)


def _border_vertices(faces: np.ndarray, n: int) -> np.ndarray:
    """Vertices of edges used by exactly one face (orientation ignored)."""
    border = np.zeros(n, dtype=bool)
    if len(faces) == 0:
        return border
    edges = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    keys = edges[:, 0] * n + edges[:, 1]
    unique, counts = np.unique(keys, return_counts=True)
    single = unique[counts == 1]
    border[single // n] = True
    border[single % n] = True
    return border


@dataclass
class DecodedPatch:
    """A decoded patch: owned ids (n_owned,), faces (t, 3) in global ids, quantized (n_owned, N)."""

    owned: np.ndarray
    faces: np.ndarray
    quantized: np.ndarray


def code_mesh(faces: np.ndarray, n_vertices: int) -> tuple[dict, np.ndarray]:
    """The whole mesh's 'connectivity' and 'order' streams (version 5), and its faces as the
    decoder restores them: the partition must cut these, the same on both sides."""
    conn = connectivity.encode_connectivity(faces, n_vertices)
    stream, decoded_to_original = conn.stream, conn.decoded_to_original
    faces = connectivity.restore_faces(conn.decoded, decoded_to_original)
    faces = compact_faces(faces, n_vertices)
    del conn  # the decoded view is used up before the order is coded: a large mesh's peak
    order = connectivity.encode_vertex_order(decoded_to_original, n_vertices)
    return {"connectivity": stream, "order": order}, faces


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
    """How a version-5 patch codes its coefficients: both sides build it from the patch's faces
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


def patch_coding(faces: np.ndarray, owned: np.ndarray, predictor: str) -> PatchCoding:
    """The coding order and predictor of one version-5 patch (FORMAT.md section 5): the
    EdgeBreaker traversal of its faces in local ids (the increasing global ids of its corners and
    owned vertices), the owned vertices in order of first decoded appearance, ghosts unavailable
    to prediction like dummies.

    Parameters
    ----------
    faces : (t, 3) int64, the faces the partition gives this patch, in global vertex ids
    owned : (n_owned,) int64, increasing global ids of the vertices this patch owns (any of them
        may be unreferenced by ``faces``: it is then an isolated vertex of the patch)
    predictor : "parallelogram" or "multi-parallelogram"
    """
    owned = np.asarray(owned, dtype=np.int64)
    local_ids = np.union1d(np.unique(faces), owned)
    local_faces = np.searchsorted(local_ids, faces) if len(faces) else np.zeros((0, 3), np.int64)
    decoded, d2o = connectivity.traverse(local_faces, len(local_ids))
    is_owned = np.isin(local_ids, owned, assume_unique=True)
    owned_index = np.cumsum(is_owned) - 1
    local = np.maximum(d2o, 0)
    owned_of_decoded = np.where((d2o >= 0) & is_owned[local], owned_index[local], -1)
    plan, original_of_slot = _prediction(decoded, owned_of_decoded, len(owned), predictor)
    return PatchCoding(owned[original_of_slot], int(len(local_ids) - len(owned)), plan)


def decode_patch_v5(blob: bytes, faces: np.ndarray, owned: np.ndarray, n_basis: int, predictor: str,
                    what: str) -> DecodedPatch:
    """Inverse of :meth:`PatchCoding.blob`, given the patch's faces and owned vertices from the
    partition of the decoded mesh (the returned faces are empty: the mesh is decoded whole)."""
    f, streams = unpack_blob(blob, what, version=5)
    coding = patch_coding(faces, owned, predictor)
    if f["owned"] != len(coding.owned) or f["ghosts"] != coding.n_ghosts:
        raise CorruptArchiveError(f"{what}: the patch header names {f['owned']} owned and {f['ghosts']} "
                                  f"ghost vertices, the partition of the mesh {len(coding.owned)} and "
                                  f"{coding.n_ghosts}")
    residuals = entropy.decode_residual_matrix(streams["residuals"], f["owned"], n_basis)
    quantized = coefficients_from_residuals(residuals, coding.plan)
    return DecodedPatch(coding.owned, np.zeros((0, 3), np.int64), quantized)


def decode_patch(blob: bytes, n_vertices: int, n_basis: int, predictor: str, what: str,
                 format_version: int | None = None) -> DecodedPatch:
    """A patch blob of format versions 3 and 4 (their writer is gone; the golden fixtures keep them).

    Parameters
    ----------
    blob : bytes of one patch
    n_vertices : V of the whole mesh (bounds every id)
    n_basis : N
    predictor : from the header
    what : name of the patch in error messages
    format_version : the archive's (3 or 4): stream features newer than it are refused
    """
    f, streams = unpack_blob(blob, what, version=3)
    if f["owned"] + f["ghosts"] > n_vertices:
        raise CorruptArchiveError(f"{what}: more vertices than the mesh has")
    decoded = connectivity.decode_connectivity(streams["connectivity"], format_version)
    global_of_decoded = connectivity.decode_vertex_order(streams["order"], decoded, n_vertices, complete=False,
                                                         format_version=format_version)
    view = _local_view(decoded, global_of_decoded)
    n_local = f["owned"] + f["ghosts"]
    if len(view.ids) != n_local:
        raise CorruptArchiveError(f"{what}: the vertex order names {len(view.ids)} vertices, "
                                  f"the patch header {n_local}")
    flags = entropy.decode_ints(streams["ghost_flags"], view.border.astype(np.int32), FLAG_CONTEXTS)
    ghost = flags == 1
    if np.any((flags != 0) & ~ghost) or int(ghost.sum()) != f["ghosts"]:
        raise CorruptArchiveError(f"{what}: ghost flags do not match the patch header")
    try:
        plan, _ = _prediction(decoded, _owned_rank(view.local_of_decoded, ghost), f["owned"], predictor)
    except ValueError as exc:
        raise CorruptArchiveError(f"{what}: {exc}") from None
    residuals = entropy.decode_residual_matrix(streams["residuals"], f["owned"], n_basis)
    quantized = coefficients_from_residuals(residuals, plan)
    return DecodedPatch(view.ids[~ghost], view.ids[view.faces], quantized)


def _ids_from_stream(data: bytes, count: int, limit: int, what: str) -> np.ndarray:
    """Version 2: increasing global ids coded as gaps minus one."""
    if count > entropy.INTS_PER_BYTE * len(data):  # before building a context per id
        raise CorruptArchiveError(f"{what}: {len(data)} bytes cannot hold {count} ids")
    gaps = entropy.decode_ints(data, np.zeros(count, np.int32), 1)
    if count and gaps.min() < 0:
        raise CorruptArchiveError(f"{what}: vertex ids not increasing")
    ids = np.cumsum(gaps + 1) - 1
    if count and ids[-1] >= limit:
        raise CorruptArchiveError(f"{what}: vertex id {ids[-1]} out of range (mesh has {limit})")
    return ids


def decode_patch_v2(blob: bytes, n_vertices: int, n_basis: int, predictor: str, what: str,
                    format_version: int | None = 2) -> DecodedPatch:
    """A version-2 patch blob (owned and ghost id lists, order over local ids); its streams may
    use only the features of ``format_version`` 2."""
    f, streams = unpack_blob(blob, what, version=2)
    if f["owned"] > n_vertices or f["ghosts"] > n_vertices:
        raise CorruptArchiveError(f"{what}: more vertices than the mesh has")
    owned = _ids_from_stream(streams["owned"], f["owned"], n_vertices, f"{what} owned ids")
    ghosts = _ids_from_stream(streams["ghosts"], f["ghosts"], n_vertices, f"{what} ghost ids")
    if np.intersect1d(owned, ghosts).size:
        raise CorruptArchiveError(f"{what}: a vertex is both owned and a ghost")
    n_owned, n_local = len(owned), len(owned) + len(ghosts)
    decoded = connectivity.decode_connectivity(streams["connectivity"], format_version)
    d2o = connectivity.decode_vertex_order(streams["order"], decoded, n_local, format_version=format_version)
    try:
        plan, original_of_slot = _prediction(decoded, np.where(d2o < n_owned, d2o, -1), n_owned, predictor)
    except ValueError as exc:
        raise CorruptArchiveError(f"{what}: {exc}") from None
    residuals = entropy.decode_residual_matrix(streams["residuals"], n_owned, n_basis)
    quantized = np.empty((n_owned, n_basis), dtype=np.int64)
    quantized[original_of_slot] = coefficients_from_residuals(residuals, plan)
    local_ids = np.concatenate([owned, ghosts])
    faces = local_ids[connectivity.restore_faces(decoded, d2o)]
    return DecodedPatch(owned, faces, quantized)
