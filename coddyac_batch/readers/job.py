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
    source : the blob's bytes, or (ArchivePatches, p) for the worker to read row p itself
    args : what ``decode`` takes after the blob
    vertices : how many vertices the piece owns, when known before decoding (a scheduler's log)
    """

    decode: Callable
    source: object
    args: tuple
    vertices: int | None = None

    def blob(self) -> bytes:
        return read_source(self.source)

    def run(self):
        """The decoded piece (a :class:`coddyac_batch.patches.DecodedPatch`)."""
        return self.decode(self.blob(), *self.args)


def read_source(source) -> bytes:
    """The blob of a :attr:`PatchJob.source`."""
    if isinstance(source, bytes):
        return source
    patches, p = source
    return patches.read(p)


def stored_bytes(source) -> int:
    """The length of a :attr:`PatchJob.source`'s blob, without reading it."""
    if isinstance(source, bytes):
        return len(source)
    patches, p = source
    return patches.lengths[p]


@dataclass(frozen=True)
class VersionReader:
    """How the decoder reads archives of one format version.

    sources : ``sources(contents, where) -> list``: the blob of every piece (a
        :attr:`PatchJob.source`), found without decoding anything, so that the header's counts
        can be checked against the bytes before anything is allocated for them
    jobs : ``jobs(contents, sources, where) -> (list of PatchJob, faces or None)``: the pieces
        to decode, and the mesh's faces where the archive codes the mesh whole (None: each piece
        gives its own faces)
    """

    sources: Callable
    jobs: Callable
