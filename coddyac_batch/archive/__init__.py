"""The archive: a zarr v3 group, specified in docs/FORMAT.md."""

from coddyac_batch.archive.format import FORMAT_VERSION, READABLE_VERSIONS, STREAM_NAMES
from coddyac_batch.archive.store import (
    ArchiveBuilder,
    ArchiveContents,
    ArchivePatches,
    read_archive,
    stored_bits,
    write_archive,
)

__all__ = [
    "FORMAT_VERSION", "READABLE_VERSIONS", "STREAM_NAMES",
    "ArchiveBuilder", "ArchiveContents", "ArchivePatches", "read_archive", "write_archive", "stored_bits",
]
