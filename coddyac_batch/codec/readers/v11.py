"""Format version 11: version 7's cells, without the whole mesh: every patch blob codes its own
connectivity, the global ids of its vertices and which of them are ghosts, as versions 3 and 4
did (:mod:`coddyac_batch.patches.standalone`), so that a patch decodes without any other and no
side holds the whole mesh. Writers write it for meshes too large to code whole
(``Settings.patch_meshes_from``)."""

from __future__ import annotations

from coddyac_batch.archive.format import header_cells
from coddyac_batch.codec.readers.job import PatchJob, VersionReader
from coddyac_batch.codec.readers.v3 import array_blobs
from coddyac_batch.patches.standalone import decode_patch


def jobs(contents, blobs: list, where: str):
    h = contents.header
    sizes = [cell.basis_size for cell in header_cells(h) for _ in range(cell.patches)]
    return [PatchJob(decode_patch, blob, (h["vertices"], sizes[p], h["predictor"], f"{where}: patch {p}",
                                          h["format_version"]))
            for p, blob in enumerate(blobs)], None


READER = VersionReader(array_blobs, jobs)
