"""Format versions 3 and 4 (read only): each patch a row of the 'patches' array. The vertex-order
stream of a patch gives the *global* id of every decoded vertex, so one stream says both which
vertices the patch holds and in which order. A patch's *local* vertices are its distinct ids in
order of first appearance; a flag per local vertex, coded in the context "on the border of this
patch's faces", says whether it is a ghost (a corner another patch owns). Version 4 differs only
inside the vertex-order stream (mode RECENT)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coddyac_batch import connectivity, entropy
from coddyac_batch.archive.blob import unpack_blob
from coddyac_batch.codec.readers._prediction import owned_prediction
from coddyac_batch.codec.readers.job import PatchJob, VersionReader
from coddyac_batch.errors import CorruptArchiveError
from coddyac_batch.patches import DecodedPatch
from coddyac_batch.predict import coefficients_from_residuals

#: Contexts of the ghost-flag stream: interior vertex, border vertex.
FLAG_CONTEXTS = 2


@dataclass
class _LocalView:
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


def decode_patch(blob: bytes, n_vertices: int, n_basis: int, predictor: str, what: str,
                 format_version: int) -> DecodedPatch:
    """One patch blob of an archive of ``format_version`` 3 or 4 (stream features newer than it
    are refused)."""
    f, streams = unpack_blob(blob, what, version=format_version)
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
    plan, _ = owned_prediction(decoded, _owned_rank(view.local_of_decoded, ghost), f["owned"], predictor, what)
    residuals = entropy.decode_residual_matrix(streams["residuals"], f["owned"], n_basis)
    return DecodedPatch(view.ids[~ghost], view.ids[view.faces], coefficients_from_residuals(residuals, plan))


def array_blobs(contents, where: str) -> list:
    """Each patch's blob, from the 'patches' array: (ArchivePatches, p), or the bytes of an
    archive in memory (feature "patch_rows")."""
    patches = contents.patches
    if isinstance(patches, list):
        return patches
    return [(patches, p) for p in range(len(patches))]


def jobs(contents, blobs: list, where: str):
    h = contents.header
    fields = (h["vertices"], h["basis_size"], h["predictor"])
    return [PatchJob(decode_patch, blob, (*fields, f"{where}: patch {p}", h["format_version"]))
            for p, blob in enumerate(blobs)], None


READER = VersionReader(array_blobs, jobs)
