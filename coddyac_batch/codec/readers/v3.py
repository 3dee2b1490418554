"""Format versions 3 and 4 (read only): each patch a row of the 'patches' array. The vertex-order
stream of a patch gives the *global* id of every decoded vertex, so one stream says both which
vertices the patch holds and in which order. A patch's *local* vertices are its distinct ids in
order of first appearance; a flag per local vertex, coded in the context "on the border of this
patch's faces", says whether it is a ghost (a corner another patch owns). Version 4 differs only
inside the vertex-order stream (mode RECENT). Version 11 codes its patches the same way again:
both decode through :func:`coddyac_batch.patches.standalone.decode_patch`."""

from __future__ import annotations

from coddyac_batch.codec.readers.job import PatchJob, VersionReader
from coddyac_batch.patches.standalone import decode_patch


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
