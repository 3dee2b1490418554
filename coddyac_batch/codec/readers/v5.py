"""Format versions 5 and 6 (6 adds the predictor
"weighted-parallelogram"): the whole mesh's connectivity and vertex order are coded
once; both sides cut the decoded mesh into the same patches (:mod:`coddyac_batch.patches.partition`),
and each patch blob holds only its residuals (:func:`coddyac_batch.patches.decode_patch`)."""

from __future__ import annotations

import numpy as np

from coddyac_batch import connectivity
from coddyac_batch.codec.readers.job import PatchJob, VersionReader
from coddyac_batch.codec.readers.v3 import array_blobs
from coddyac_batch.errors import CorruptArchiveError
from coddyac_batch.patches import compact_faces, decode_patch, mesh_patches, partition


def restored_faces(contents, where: str):
    """The whole mesh's faces, decoded from its streams (once for every view sharing them)."""
    if "faces" not in contents.derived:
        h = contents.header
        version = h["format_version"]
        decoded = connectivity.decode_connectivity(contents.streams["connectivity"], version)
        order = connectivity.decode_vertex_order(contents.streams["order"], decoded, h["vertices"],
                                                 format_version=version)
        faces = connectivity.restore_faces(decoded, order)
        if len(faces) != h["triangles"]:
            raise CorruptArchiveError(f"{where}: the connectivity gives {len(faces)} triangles, "
                                      f"header says {h['triangles']}")
        contents.derived["faces"] = compact_faces(faces, h["vertices"])
    return contents.derived["faces"]


def mesh(contents, where: str):
    """The mesh's faces (compact ids), and every patch's (faces, owned ids) from their partition
    (kept for the views that share the mesh: the segments of version 8 cut it alike)."""
    h = contents.header
    key = ("patches", h["chunk_vertices"])
    if key not in contents.derived:
        faces = restored_faces(contents, where)
        parts = partition(h["vertices"], faces.astype(np.int64), h["chunk_vertices"])
        if parts.n_patches != h["patches"]:
            raise CorruptArchiveError(f"{where}: the mesh cuts into {parts.n_patches} patches of at most "
                                      f"{h['chunk_vertices']} vertices, the header says {h['patches']}")
        contents.derived[key] = faces, mesh_patches(parts, faces)
    return contents.derived[key]


def jobs(contents, blobs: list, where: str):
    h = contents.header
    faces, pieces = mesh(contents, where)
    return [PatchJob(decode_patch, blob, (*pieces[p], h["basis_size"], h["predictor"], f"{where}: patch {p}"),
                     len(pieces[p][1]))
            for p, blob in enumerate(blobs)], faces


READER = VersionReader(array_blobs, jobs)
