"""The archive: a zarr v3 group, specified in docs/FORMAT.md. Its versions are one table
(:mod:`coddyac_batch.archive.format`); :mod:`~coddyac_batch.archive.writer` builds an archive,
:mod:`~coddyac_batch.archive.reader` reads and checks one (its header:
:mod:`~coddyac_batch.archive.header`), and :mod:`~coddyac_batch.archive.chunks` reads its
patch rows on demand."""

from coddyac_batch.archive.chunks import ArchivePatches
from coddyac_batch.archive.contents import ArchiveContents
from coddyac_batch.archive.format import BASE_VERSION, READABLE_VERSIONS, STREAM_NAMES
from coddyac_batch.archive.reader import read_archive, stored_bits
from coddyac_batch.archive.writer import ArchiveBuilder, write_archive

__all__ = [
    "BASE_VERSION", "READABLE_VERSIONS", "STREAM_NAMES",
    "ArchiveBuilder", "ArchiveContents", "ArchivePatches", "read_archive", "write_archive", "stored_bits",
]
