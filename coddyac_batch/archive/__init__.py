"""The archive: a zarr v3 group, specified in docs/FORMAT.md."""

from .format import FORMAT_VERSION, READABLE_VERSIONS, STREAM_NAMES
from .store import ArchiveBuilder, ArchiveContents, ArchivePatches, read_archive, write_archive, stored_bits

__all__ = [
    "FORMAT_VERSION", "READABLE_VERSIONS", "STREAM_NAMES",
    "ArchiveBuilder", "ArchiveContents", "ArchivePatches", "read_archive", "write_archive", "stored_bits",
]
