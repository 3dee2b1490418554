"""Writing archives (zarr v3 groups, on local disk or at an fsspec URL).

An archive is built by an :class:`ArchiveBuilder`: the patch blobs first (each written by the task
that coded it, through a picklable :class:`PatchWriter`), then the global streams and arrays, and
the root group's ``zarr.json`` with the header last, so a partial archive never opens as
complete. :func:`write_archive` builds a local one in a hidden temporary sibling directory and
renames it into place (:mod:`coddyac_batch.storage.atomic`). Every array carries a CRC32C codec; the
header attribute carries a CRC32C of its own canonical JSON.

Every write goes through :func:`~coddyac_batch.storage.remote.storage_call`: a failure of the
storage is retried, then raised as StorageError.
"""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
import zarr
from zarr.codecs import Crc32cCodec, ZstdCodec

from coddyac_batch.archive.chunks import zarr_location
from coddyac_batch.archive.contents import ArchiveContents
from coddyac_batch.archive.description import compact_description
from coddyac_batch.archive.format import (
    DESCRIPTION_KEY,
    HEADER_KEY,
    PATCH_CHUNK_BYTES,
    PATCH_ROW_BYTES,
    PATCH_ZSTD_LEVEL,
    STREAM_NAMES,
    contents_version,
    layout,
)
from coddyac_batch.archive.header import header_checksum
from coddyac_batch.errors import FormatError, OutputExistsError, StorageError
from coddyac_batch.storage.atomic import atomic_directory
from coddyac_batch.storage.remote import is_url, storage_call

#: Metadata is written without indentation: it counts in the archive's rate.
_COMPACT = {"json_indent": None}


def _array(group, name: str, data: np.ndarray):
    # overwrite: a retried write replaces what the failed try left.
    arr = group.create_array(name, shape=data.shape, dtype=data.dtype, chunks=data.shape,
                             compressors=[Crc32cCodec()], filters=None, fill_value=0, overwrite=True)
    arr[...] = data
    return arr


class PatchWriter:
    """Writes patch blobs into the 'patches' array of an archive being built. Picklable (a
    location and options), so the task that coded a patch writes it wherever it runs."""

    def __init__(self, root, storage_options: dict | None = None, first: int = 0):
        self.root = str(root)
        self.storage_options = storage_options
        self.first = first

    def at(self, first: int) -> PatchWriter:
        """A writer whose patch p is row ``first + p`` (segments: a segment's run of rows)."""
        return PatchWriter(self.root, self.storage_options, first)

    def __call__(self, p: int, blob: bytes) -> int:
        """Write ``blob`` as patch ``p``; returns its length (what the patch index lists)."""
        p = self.first + p
        if len(blob) > PATCH_ROW_BYTES:
            raise FormatError(f"patch {p}: {len(blob)} bytes is more than an archive holds per patch "
                              f"({PATCH_ROW_BYTES}); use smaller patches (--chunk-vertices)")
        path, options = zarr_location(self.root, self.storage_options)

        def write():
            # zarr skips a chunk equal to the fill value (a blob of zero bytes), which the
            # reader's completeness check would take for a missing patch.
            with zarr.config.set({"array.write_empty_chunks": True}):
                arr = zarr.open_array(f"{path}/patches", mode="r+", storage_options=options)
                if len(blob):
                    arr[p, :len(blob)] = np.frombuffer(blob, dtype=np.uint8)

        storage_call(write, self.root, f"writing patch {p}")
        return len(blob)


class ArchiveBuilder:
    """An archive under construction at ``root`` (an empty local directory or a URL prefix):
    :meth:`start` once the patch count is known, the patches through the writer it returns,
    then :meth:`finish`, which writes the header last."""

    def __init__(self, root, storage_options: dict | None = None):
        self.root = str(root)
        self.storage_options = storage_options

    def start(self, n_patches: int) -> PatchWriter:
        """Create the 'patches' array (kept as it is when a resumed job already made it)."""
        path, options = zarr_location(self.root, self.storage_options)
        _remove_partial_writes(self.root)
        try:
            arr = storage_call(functools.partial(zarr.open_array, f"{path}/patches", mode="r",
                                                 storage_options=options), self.root, "array 'patches'")
        except StorageError:  # not a sign that it is absent: recreating it would lose the patches
            raise
        except Exception:  # absent (the usual case) or unreadable: made afresh below
            arr = None
        # At least as many rows: a segmented archive makes room for what its segments could
        # need, and the header it finishes with cuts the array to the rows they used.
        if arr is not None and arr.shape[0] >= n_patches and arr.shape[1:] == (PATCH_ROW_BYTES,) \
                and arr.chunks == (1, PATCH_CHUNK_BYTES):
            return PatchWriter(self.root, self.storage_options)
        with zarr.config.set(_COMPACT):
            create = functools.partial(
                zarr.create_array, f"{path}/patches", shape=(n_patches, PATCH_ROW_BYTES), dtype=np.uint8,
                chunks=(1, PATCH_CHUNK_BYTES), fill_value=0, filters=None,
                compressors=[ZstdCodec(level=PATCH_ZSTD_LEVEL), Crc32cCodec()],
                storage_options=options, overwrite=True)
            storage_call(create, self.root, "creating array 'patches'")
        return PatchWriter(self.root, self.storage_options)

    def finish(self, contents: ArchiveContents) -> None:
        """The global streams and arrays, then the group with its header (all of it written
        again when the storage fails: every write replaces what it finds)."""
        storage_call(functools.partial(self._write_globals, contents), self.root,
                     "writing the streams and the header")

    def _write_globals(self, contents: ArchiveContents) -> None:
        path, options = zarr_location(self.root, self.storage_options)
        with zarr.config.set(_COMPACT):
            group = zarr.open_group(path, mode="a", storage_options=options)
            # The fixed names in their order, then the segments' in theirs.
            names = [name for name in STREAM_NAMES if name in contents.streams] + \
                [name for name in contents.streams if name not in STREAM_NAMES]
            blob = b"".join(contents.streams[name] for name in names)
            offsets, start = {}, 0
            for name in names:
                offsets[name] = [start, len(contents.streams[name])]
                start += len(contents.streams[name])
            _array(group, "streams", np.frombuffer(blob, dtype=np.uint8))
            if contents.basis is not None:
                _array(group, "basis", np.ascontiguousarray(contents.basis))
            if contents.mean is not None:
                _array(group, "mean", np.ascontiguousarray(contents.mean, dtype=np.float32))
            version = contents_version(contents.header, contents.streams)
            if layout(version).has("segments"):
                # Cut to the rows the segments used (it was made with room for their most).
                patches = group["patches"]
                if patches.shape[0] != contents.header["patches"]:
                    patches.resize((contents.header["patches"], PATCH_ROW_BYTES))
            header = dict(contents.header, format_version=version, streams=offsets)
            group.attrs[HEADER_KEY] = dict(header, checksum=header_checksum(header))
            if contents.description:
                group.attrs[DESCRIPTION_KEY] = compact_description(contents.description)


def _remove_partial_writes(root) -> None:
    """Delete what a killed job's chunk writes left: zarr writes a local chunk to a temporary
    'NAME.<hex>.partial' and renames it, so a job killed in between leaves that file behind, and
    the archive a resumed job completes would carry it."""
    if is_url(root) or not Path(root).is_dir():
        return

    def remove():
        for leftover in Path(root).rglob("*.partial"):
            leftover.unlink(missing_ok=True)

    storage_call(remove, root, "removing a killed job's partial writes")


def write_archive(path, contents: ArchiveContents, overwrite: bool = False) -> Path:
    """Write ``contents`` (with its patch blobs in memory) as an archive directory at ``path``.

    Raises
    ------
    OutputExistsError
        When ``path`` exists and ``overwrite`` is false.
    """
    target = Path(path)
    if target.exists() and not overwrite:
        raise OutputExistsError(f"{target}: output exists (use --overwrite to replace it)")
    with atomic_directory(target, overwrite=overwrite) as tmp:
        build(tmp, contents)
    return target


def build(root, contents: ArchiveContents, storage_options: dict | None = None) -> None:
    """Write a whole archive whose blobs are in memory at ``root`` (empty directory or URL)."""
    builder = ArchiveBuilder(root, storage_options)
    writer = builder.start(len(contents.patches))
    for p, blob in enumerate(contents.patches):
        writer(p, blob)
    builder.finish(contents)
