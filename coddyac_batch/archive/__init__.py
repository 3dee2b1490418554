"""The archive: a zarr v3 group, specified in docs/FORMAT.md. Its versions are one table
(:mod:`coddyac_batch.archive.format`); :mod:`~coddyac_batch.archive.writer` builds an archive,
:mod:`~coddyac_batch.archive.reader` reads and checks one (its header:
:mod:`~coddyac_batch.archive.header`), and :mod:`~coddyac_batch.archive.chunks` reads its
patch rows on demand."""

from coddyac_batch.archive.format import BASE_VERSION, READABLE_VERSIONS, STREAM_NAMES

#: Public name -> the module defining it, imported on first use: the layout and header modules
#: are light (the command line's start needs the segment layout of archive.header), the writer
#: and reader bring zarr.
_LAZY = {
    "ArchivePatches": "chunks",
    "ArchiveContents": "contents",
    "read_archive": "reader",
    "stored_bits": "reader",
    "ArchiveBuilder": "writer",
    "write_archive": "writer",
}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f"{__name__}.{_LAZY[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "BASE_VERSION", "READABLE_VERSIONS", "STREAM_NAMES",
    "ArchiveBuilder", "ArchiveContents", "ArchivePatches", "read_archive", "write_archive", "stored_bits",
]
