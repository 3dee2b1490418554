"""Format version 2 (read only): independently coded patches, their blobs back to back in the
'patches' stream. A blob lists the ids of the vertices its patch owns and of its ghosts (the
corners of its faces that other patches own), each increasing; its local ids are the owned ones,
then the ghosts; its connectivity and vertex order are over those local ids."""

from __future__ import annotations

import numpy as np

from coddyac_batch import connectivity, entropy
from coddyac_batch.archive.blob import patch_spans, unpack_blob
from coddyac_batch.codec.readers.job import PatchJob, VersionReader
from coddyac_batch.errors import CorruptArchiveError
from coddyac_batch.patches import DecodedPatch
from coddyac_batch.patches.coding import checked_owned_prediction
from coddyac_batch.predict import coefficients_from_residuals


def _ids_from_stream(data: bytes, count: int, limit: int, what: str) -> np.ndarray:
    """Increasing global ids coded as gaps minus one."""
    if count > entropy.INTS_PER_BYTE * len(data):  # before building a context per id
        raise CorruptArchiveError(f"{what}: {len(data)} bytes cannot hold {count} ids")
    gaps = entropy.decode_ints(data, np.zeros(count, np.int32), 1)
    if count and gaps.min() < 0:
        raise CorruptArchiveError(f"{what}: vertex ids not increasing")
    ids = np.cumsum(gaps + 1) - 1
    if count and ids[-1] >= limit:
        raise CorruptArchiveError(f"{what}: vertex id {ids[-1]} out of range (mesh has {limit})")
    return ids


def decode_patch(blob: bytes, n_vertices: int, n_basis: int, predictor: str, what: str) -> DecodedPatch:
    """One version-2 patch blob; its streams may use only the features of format version 2."""
    f, streams = unpack_blob(blob, what, version=2)
    if f["owned"] > n_vertices or f["ghosts"] > n_vertices:
        raise CorruptArchiveError(f"{what}: more vertices than the mesh has")
    owned = _ids_from_stream(streams["owned"], f["owned"], n_vertices, f"{what} owned ids")
    ghosts = _ids_from_stream(streams["ghosts"], f["ghosts"], n_vertices, f"{what} ghost ids")
    if np.intersect1d(owned, ghosts).size:
        raise CorruptArchiveError(f"{what}: a vertex is both owned and a ghost")
    n_owned, n_local = len(owned), len(owned) + len(ghosts)
    decoded = connectivity.decode_connectivity(streams["connectivity"], 2)
    d2o = connectivity.decode_vertex_order(streams["order"], decoded, n_local, format_version=2)
    plan, original_of_slot = checked_owned_prediction(decoded, np.where(d2o < n_owned, d2o, -1), n_owned, predictor,
                                                      what)
    residuals = entropy.decode_residual_matrix(streams["residuals"], n_owned, n_basis)
    local_ids = np.concatenate([owned, ghosts])
    faces = local_ids[connectivity.restore_faces(decoded, d2o)]
    return DecodedPatch(owned[original_of_slot], faces, coefficients_from_residuals(residuals, plan))


def stored_blobs(contents, where: str) -> list:
    """Each patch's bytes, cut from the 'patches' stream by the 'patch_index'."""
    blob = contents.streams["patches"]
    spans = patch_spans(contents.streams["patch_index"], contents.header["patches"], len(blob), where)
    return [blob[o:o + length] for o, length in spans]


def jobs(contents, blobs: list, where: str):
    h = contents.header
    fields = (h["vertices"], h["basis_size"], h["predictor"])
    return [PatchJob(decode_patch, blob, (*fields, f"{where}: patch {p}")) for p, blob in enumerate(blobs)], None


READER = VersionReader(stored_blobs, jobs)
