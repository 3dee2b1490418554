"""The archive's arrays on the storage: where zarr opens them, and the chunks of the 'patches'
array read on demand (:class:`ArchivePatches`), as files where they are local."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from coddyac_batch.archive import local
from coddyac_batch.archive.local import LocalArray
from coddyac_batch.errors import CorruptArchiveError, IncompleteArchiveError
from coddyac_batch.storage.remote import filesystem, is_url, sizes, storage_call, url_options


def zarr_location(root, storage_options):
    """What zarr opens for ``root`` (a local path or an fsspec URL) and the options it needs."""
    return str(root), url_options(root, storage_options)


def corruption(message: str):
    """What a failed read that is not the storage's failure means: the bytes are bad."""
    return lambda exc: CorruptArchiveError(f"{message} ({exc})")


class ArchivePatches:
    """The patch blobs of an archive's 'patches' array (feature "patch_rows"), read one at a
    time on demand. Picklable (a location, options and the lengths), so a decoding task reads
    its own patch."""

    def __init__(self, root, storage_options, lengths: list[int], first: int = 0):
        self.root = str(root)
        self.storage_options = storage_options
        self.lengths = lengths
        self.first = first  # the row of blob 0 (segments: a segment's patches are a run of rows)
        self._array = None  # opened on the first read, in the process that reads
        self._direct = None

    def rows(self, first: int, count: int) -> ArchivePatches:
        """The blobs ``first .. first + count - 1`` of these, as blobs 0 .. count - 1."""
        return ArchivePatches(self.root, self.storage_options, self.lengths[first:first + count], self.first + first)

    def __getstate__(self) -> dict:
        return dict(self.__dict__, _array=None, _direct=None)

    def __len__(self) -> int:
        return len(self.lengths)

    def _patches(self):
        # Opening parses the array's metadata: once, not once a patch (archives of many cells
        # have a patch a cell).
        if self._array is None:
            local = None if is_url(self.root) else LocalArray.of(Path(self.root) / "patches")
            direct = None if local is None else _DirectChunks.of(local)
            if direct is not None:  # the writer's layout, read as files: zarr is not imported
                self._array, self._direct = local, direct
            else:
                import zarr

                path, options = zarr_location(self.root, self.storage_options)
                self._array = zarr.open_array(f"{path}/patches", mode="r", storage_options=options)
                self._direct = None
        return self._array

    def read(self, p: int, limit: int | None = None) -> bytes:
        """Patch ``p``'s blob (only its first ``limit`` bytes when given)."""
        length = self.lengths[p] if limit is None else min(limit, self.lengths[p])
        if length == 0:
            return b""
        row = self.first + p

        def read():
            array = self._patches()
            if self._direct is not None:
                return self._direct.read(row, length, f"{self.root}: patch {row}")
            return array[row, :length].tobytes()

        return storage_call(read, self.root, f"patch {row}", corruption(f"{self.root}: patch {row} is corrupt"))

    def __getitem__(self, p: int) -> bytes:
        return self.read(p)


class _DirectChunks:
    """The rows of a local 'patches' array of the documented codecs (bytes, zstd, crc32c; FORMAT.md
    section 1) read as files: zarr-python 3.1 spends about 0.4 ms of scheduling on each chunk it
    reads (zarr-python PR 3885), more than decoding a whole small patch, and an archive of
    cells reads a chunk a cell. Arrays of any other codecs are read through zarr."""

    def __init__(self, array: LocalArray):
        self.array, self.width = array, array.chunks[1]

    @classmethod
    def of(cls, array: LocalArray) -> _DirectChunks | None:
        if array.dtype != np.uint8 or array.codec_names != ["bytes", "zstd", "crc32c"] or array.ndim != 2:
            return None
        return cls(array)

    def read(self, p: int, length: int, what: str) -> bytes:
        # zstandard, not numcodecs: the same frames, and an import of 0.01 s instead of 0.05-0.1
        # (numcodecs looks its codecs' entry points up), which inspect would pay. A decompressor
        # a call: one is not safe to share between the threads that read patches side by side.
        import zstandard

        zstd = zstandard.ZstdDecompressor()
        parts = []
        for j in range(-(-length // self.width)):
            try:
                stored = local.chunk_file_bytes(self.array.chunk_path((p, j)))
            except FileNotFoundError:
                raise IncompleteArchiveError(f"{what} is missing (array 'patches' chunk {p}/{j})") from None
            payload = local.checked_payload(stored)
            if payload is None:
                raise CorruptArchiveError(f"{what} is corrupt (chunk {p}/{j} fails its checksum)")
            declared = _zstd_content_size(payload)
            if declared != self.width:  # checked before decoding: a frame may claim any size
                raise CorruptArchiveError(f"{what} is corrupt (chunk {p}/{j} declares {declared} bytes, "
                                          f"not {self.width})")
            try:
                parts.append(zstd.decompress(payload, max_output_size=self.width))
            except zstandard.ZstdError as exc:
                raise CorruptArchiveError(f"{what} is corrupt (chunk {p}/{j}: {exc})") from None
        return b"".join(parts)[:length]


def _zstd_content_size(frame: bytes) -> int | None:
    """The content size a zstd frame's header declares (RFC 8878, 3.1.1.1), None where the frame
    is not one or declares none."""
    if len(frame) < 6 or frame[:4] != b"\x28\xb5\x2f\xfd":
        return None
    descriptor = frame[4]
    size_flag, single_segment, dictionary_flag = descriptor >> 6, (descriptor >> 5) & 1, descriptor & 3
    at = 5 + (0 if single_segment else 1) + (0, 1, 2, 4)[dictionary_flag]
    width = (1 if single_segment else 0, 2, 4, 8)[size_flag]
    if width == 0 or len(frame) < at + width:
        return None
    size = int.from_bytes(frame[at:at + width], "little")
    return size + 256 if width == 2 else size


def chunk_bytes(root, name: str, key: str, storage_options: dict | None) -> int:
    """Size on the storage of the chunk ``key`` (e.g. 'streams/c/0') of array ``name``."""
    if is_url(root):
        fs, path = filesystem(str(root), storage_options)
        return storage_call(lambda: int(fs.size(f"{path.rstrip('/')}/{key}")), root, f"array '{name}'")
    return storage_call(lambda: (Path(root) / key).stat().st_size, root, f"array '{name}'")


def chunk_keys(root, storage_options) -> set[str]:
    """Keys 'p/j' of the chunks of the 'patches' array that exist."""
    if is_url(root):
        return {name[len("patches/c/"):] for name in sizes(str(root), storage_options)
                if name.startswith("patches/c/")}
    base = Path(root) / "patches" / "c"

    def listing():
        if not base.is_dir():
            return set()
        return {f.relative_to(base).as_posix() for f in base.glob("*/*") if f.is_file()}

    return storage_call(listing, root, "listing array 'patches'")
