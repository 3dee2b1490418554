"""Standalone patches: each patch codes its own connectivity and names its vertices by their
global ids, so that no side ever holds the whole mesh (format version 11; versions 3 and 4
coded their patches the same way, and their reader decodes through :func:`decode_patch`).

A patch's blob holds four streams (FORMAT.md section 5): the EdgeBreaker connectivity of its
faces, the *global* id of every decoded vertex (the vertex-order stream), a flag per local
vertex saying whether another patch owns it (a *ghost*: coded in the context "on the border of
this patch's faces", where ghosts are), and the residuals of its owned vertices. A patch's local
vertices are its distinct ids in order of first decoded appearance; its owned vertices in that
order are the rows of its coefficients, and their prediction is that of every other version
(ghosts unavailable, like the dummy vertices that close holes).

The encoder codes the mesh part of a patch (:func:`encode_patch_mesh`) once, before any
trajectory is read, and rebuilds the coding order from those bytes exactly as the decoder does
(:func:`patch_view`), so the two cannot disagree.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coddyac_batch import connectivity, entropy
from coddyac_batch.archive.blob import pack_blob, unpack_blob
from coddyac_batch.common.varint import get_varint
from coddyac_batch.errors import CorruptArchiveError
from coddyac_batch.patches.coding import DecodedPatch, PatchCoding, checked_owned_prediction, local_ids
from coddyac_batch.predict import coefficients_from_residuals

#: Contexts of the ghost-flag stream: interior vertex, border vertex.
FLAG_CONTEXTS = 2
#: The mesh streams of a standalone patch, in blob order (the residuals follow).
MESH_STREAMS = ("connectivity", "order", "ghost_flags")


@dataclass
class LocalView:
    """What the connectivity and the global ids of a patch give.

    ids : (n_local,) int64 global id of each local vertex (order of first appearance)
    local_of_decoded : (V',) int64 local vertex of each decoded vertex, -1 at dummies
    faces : (t, 3) int64 faces in local ids
    border : (n_local,) bool, vertex on an edge that only one of the patch's faces has
    """

    ids: np.ndarray
    local_of_decoded: np.ndarray
    faces: np.ndarray
    border: np.ndarray


def local_view(decoded, global_of_decoded: np.ndarray) -> LocalView:
    """The local vertices of a patch from its decoded connectivity and the global id of every
    decoded vertex (-1 at dummies)."""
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
    return LocalView(ids, local_of_decoded, faces, _border_vertices(faces, len(ids)))


def owned_rank(local_of_decoded: np.ndarray, ghost: np.ndarray) -> np.ndarray:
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
class PatchMesh:
    """The mesh part of a standalone patch: its three mesh streams and its vertex counts."""

    streams: tuple
    n_owned: int
    n_ghosts: int

    @property
    def nbytes(self) -> int:
        return sum(map(len, self.streams))

    def pack(self) -> bytes:
        """The mesh part as a blob of its own (the scratch between the mesh pass and the coding)."""
        return pack_blob(self.n_owned, self.n_ghosts, self.streams)

    @classmethod
    def unpack(cls, data: bytes) -> PatchMesh:
        pos, counts = 0, []
        for _ in range(2 + len(MESH_STREAMS)):
            value, pos = get_varint(data, pos, "patch mesh scratch")
            counts.append(value)
        streams, at = [], pos
        for length in counts[2:]:
            streams.append(bytes(data[at:at + length]))
            at += length
        return cls(tuple(streams), counts[0], counts[1])


def encode_patch_mesh(faces: np.ndarray, owned: np.ndarray, n_vertices: int) -> PatchMesh:
    """Code the mesh part of one patch.

    Parameters
    ----------
    faces : (t, 3) int, the patch's faces in global vertex ids
    owned : (n_owned,) int, increasing global ids of the vertices the patch owns (any of them may
        be unreferenced by ``faces``: it is then an isolated vertex of the patch)
    n_vertices : V, the mesh's vertex count
    """
    owned = np.asarray(owned, dtype=np.int64)
    corners = np.asarray(faces, dtype=np.int64).ravel()
    ids, local_of = local_ids(np.concatenate([corners, owned]))
    conn = connectivity.encode_connectivity(local_of[:corners.size].reshape(-1, 3), len(ids))
    d2o = conn.decoded_to_original
    global_of_decoded = np.where(d2o >= 0, ids[np.maximum(d2o, 0)], -1)
    order = connectivity.encode_vertex_order(global_of_decoded, n_vertices)
    view = local_view(conn.decoded, global_of_decoded)
    ghost = ~np.isin(view.ids, owned, assume_unique=True)
    flags = entropy.encode_ints(ghost.astype(np.int64), view.border.astype(np.int32), FLAG_CONTEXTS)
    return PatchMesh((conn.stream, order, flags), len(owned), int(ghost.sum()))


@dataclass
class PatchView:
    """A standalone patch's mesh as the decoder rebuilds it: its owned ids (local order), its
    faces in global ids and its coding (the prediction plan over its owned vertices)."""

    owned: np.ndarray
    faces: np.ndarray
    coding: PatchCoding


def patch_view(mesh: PatchMesh, n_vertices: int, predictor: str, what: str, version: int) -> PatchView:
    """Decode the mesh part of a patch (checked: a corrupt one raises CorruptArchiveError)."""
    conn_stream, order_stream, flag_stream = mesh.streams
    if mesh.n_owned + mesh.n_ghosts > n_vertices:
        raise CorruptArchiveError(f"{what}: more vertices than the mesh has")
    decoded = connectivity.decode_connectivity(conn_stream, version)
    global_of_decoded = connectivity.decode_vertex_order(order_stream, decoded, n_vertices, complete=False,
                                                         format_version=version)
    view = local_view(decoded, global_of_decoded)
    n_local = mesh.n_owned + mesh.n_ghosts
    if len(view.ids) != n_local:
        raise CorruptArchiveError(f"{what}: the vertex order names {len(view.ids)} vertices, "
                                  f"the patch header {n_local}")
    flags = entropy.decode_ints(flag_stream, view.border.astype(np.int32), FLAG_CONTEXTS)
    ghost = flags == 1
    if np.any((flags != 0) & ~ghost) or int(ghost.sum()) != mesh.n_ghosts:
        raise CorruptArchiveError(f"{what}: ghost flags do not match the patch header")
    plan, _ = checked_owned_prediction(decoded, owned_rank(view.local_of_decoded, ghost), mesh.n_owned, predictor,
                                       what)
    owned = view.ids[~ghost]
    return PatchView(owned, view.ids[view.faces], PatchCoding(owned, mesh.n_ghosts, plan))


def patch_blob(mesh: PatchMesh, coding: PatchCoding, quantized_owned: np.ndarray) -> bytes:
    """A standalone patch's blob: its mesh streams, then the residuals of its quantized
    coefficients (rows in ``coding.owned`` order)."""
    return pack_blob(mesh.n_owned, mesh.n_ghosts, (*mesh.streams, coding.residual_stream(quantized_owned)))


def decode_patch(blob: bytes, n_vertices: int, n_basis: int, predictor: str, what: str,
                 format_version: int) -> DecodedPatch:
    """One standalone patch blob of an archive of ``format_version`` (3, 4 or 11; stream
    features newer than it are refused)."""
    f, streams = unpack_blob(blob, what, version=format_version)
    mesh = PatchMesh(tuple(streams[name] for name in MESH_STREAMS), f["owned"], f["ghosts"])
    view = patch_view(mesh, n_vertices, predictor, what, format_version)
    residuals = entropy.decode_residual_matrix(streams["residuals"], f["owned"], n_basis)
    return DecodedPatch(view.owned, view.faces, coefficients_from_residuals(residuals, view.coding.plan))
