"""What every version's reader gives the decoder: one :class:`PatchJob` per independently coded
piece of the archive (each decodes to a :class:`coddyac_batch.patches.DecodedPatch`), listed by
the version's :class:`VersionReader`."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass


@dataclass(frozen=True)
class PatchJob:
    """One piece of an archive that a worker decodes on its own (a module-level ``decode`` and
    picklable fields, so that a distributed scheduler can ship it).

    decode : ``decode(blob, *args) -> DecodedPatch``, a module-level function
    stored : the blob's bytes, or (ArchivePatches, p) for the worker to read row p itself
    args : what ``decode`` takes after the blob
    vertices : how many vertices the piece owns, when known before decoding (a scheduler's log)
    """

    decode: Callable
    stored: object
    args: tuple
    vertices: int | None = None

    def blob(self) -> bytes:
        return read_blob(self.stored)

    def run(self):
        """The decoded piece (a :class:`coddyac_batch.patches.DecodedPatch`)."""
        return self.decode(self.blob(), *self.args)


def read_blob(stored) -> bytes:
    """The blob of a :attr:`PatchJob.stored`."""
    if isinstance(stored, bytes):
        return stored
    patches, p = stored
    return patches.read(p)


def stored_bytes(stored) -> int:
    """The length of a :attr:`PatchJob.stored`'s blob, without reading it."""
    if isinstance(stored, bytes):
        return len(stored)
    patches, p = stored
    return patches.lengths[p]


@dataclass(frozen=True)
class VersionReader:
    """How the decoder reads archives of one format version.

    blobs : ``blobs(contents, where) -> list``: the blob of every piece (a
        :attr:`PatchJob.stored`), found without decoding anything, so that the header's counts
        can be checked against the bytes before anything is allocated for them
    jobs : ``jobs(contents, blobs, where) -> (list of PatchJob, faces or None)``: the pieces
        to decode, and the mesh's faces where the archive codes the mesh whole (None: each piece
        gives its own faces)
    """

    blobs: Callable
    jobs: Callable
