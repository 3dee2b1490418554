"""Format versions 5 and 6 (6 adds the predictor
"weighted-parallelogram"): the whole mesh's connectivity and vertex order are coded
once; both sides cut the decoded mesh into the same patches (:mod:`coddyac_batch.patches.partition`),
and each patch blob holds only its residuals (:func:`coddyac_batch.patches.decode_patch`)."""

from __future__ import annotations

from .. import connectivity
from ..errors import CorruptArchiveError
from ..patches import compact_faces, decode_patch, mesh_patches, partition
from .job import PatchJob, VersionReader
from .v3 import array_sources


def mesh(contents, where: str):
    """The mesh's faces (compact ids), and every patch's (faces, owned ids) from their partition."""
    h = contents.header
    version = h["format_version"]
    decoded = connectivity.decode_connectivity(contents.streams["connectivity"], version)
    order = connectivity.decode_vertex_order(contents.streams["order"], decoded, h["vertices"],
                                             format_version=version)
    faces = connectivity.restore_faces(decoded, order)
    if len(faces) != h["triangles"]:
        raise CorruptArchiveError(f"{where}: the connectivity gives {len(faces)} triangles, "
                                  f"header says {h['triangles']}")
    parts = partition(h["vertices"], faces, h["chunk_vertices"])
    if parts.n_patches != h["patches"]:
        raise CorruptArchiveError(f"{where}: the mesh cuts into {parts.n_patches} patches of at most "
                                  f"{h['chunk_vertices']} vertices, the header says {h['patches']}")
    faces = compact_faces(faces, h["vertices"])
    return faces, mesh_patches(parts, faces)


def jobs(contents, blobs: list, where: str):
    h = contents.header
    faces, pieces = mesh(contents, where)
    return [PatchJob(decode_patch, blob, (*pieces[p], h["basis_size"], h["predictor"], f"{where}: patch {p}"),
                     len(pieces[p][1]))
            for p, blob in enumerate(blobs)], faces


READER = VersionReader(array_sources, jobs)
