"""Format version 7: as version 6, and the patches fall in runs ("cells"), each with a basis, a
mean and a step of its own (the header's ``cells``): a patch's blob holds the residuals of its
cell's N coefficients a vertex. Writers write it for a sequence of triangles in one temporal
segment (``archive.format.BASE_VERSION``); version 9 reads through it too (its polygons apart),
and so does each segment of versions 8 and 10."""

from __future__ import annotations

from coddyac_batch.archive.format import header_cells
from coddyac_batch.codec.readers.job import PatchJob, VersionReader
from coddyac_batch.codec.readers.v3 import array_blobs
from coddyac_batch.codec.readers.v5 import mesh
from coddyac_batch.patches import decode_patch


def jobs(contents, blobs: list, where: str):
    h = contents.header
    faces, pieces = mesh(contents, where)
    sizes = [cell.basis_size for cell in header_cells(h) for _ in range(cell.patches)]
    return [PatchJob(decode_patch, blob, (*pieces[p], sizes[p], h["predictor"], f"{where}: patch {p}"),
                     len(pieces[p][1]))
            for p, blob in enumerate(blobs)], faces


READER = VersionReader(array_blobs, jobs)
