"""A local archive's zarr v3 metadata read as JSON files, and its arrays' chunks as files, without
zarr: importing zarr and opening a group through it cost more than inspecting a whole small
archive (issue 26: ``coddyac inspect`` at most 0.3 s).

Only what the writer makes (FORMAT.md section 1) is read here: a group whose ``zarr.json`` is a
v3 group, arrays of a plain dtype, a regular chunk grid, the default chunk key encoding and the
codecs ``bytes`` (little-endian), optionally ``zstd``, then ``crc32c``. For anything else,
:func:`open_local_group` returns None, or a member falls back to zarr, so that what is unusual
is read (and refused, with its error messages) by zarr as before.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from coddyac_batch.common.checksum import crc32c

#: What the crc32c codec appends to a chunk.
CRC_BYTES = 4
#: The codec chains read here, by their names in zarr.json.
PLAIN_CODECS = (["bytes", "crc32c"], ["bytes", "zstd", "crc32c"])


def _json(path: Path) -> dict | None:
    try:
        value = json.loads(path.read_bytes())
    except (OSError, ValueError):
        return None
    return value if isinstance(value, dict) else None


def chunk_file_bytes(path: Path) -> bytes:
    """A chunk file's bytes (one place, where tests inject the storage's failures)."""
    return path.read_bytes()


def checked_payload(stored: bytes) -> bytes | None:
    """A stored chunk's bytes without the crc32c codec's trailing checksum, or None where it does
    not match."""
    payload, checksum = stored[:-CRC_BYTES], stored[-CRC_BYTES:]
    if len(stored) < CRC_BYTES or crc32c(payload).to_bytes(CRC_BYTES, "little") != checksum:
        return None
    return payload


class LocalArray:
    """One array's metadata from its zarr.json, looking like the zarr array where the reader uses
    one (``shape``, ``ndim``, ``dtype``, ``chunks``, ``nbytes``, ``nchunks``,
    ``nchunks_initialized``, ``[...]`` for a single-chunk array), and its chunks' file names."""

    def __init__(self, base: Path, shape: tuple, dtype: np.dtype, chunks: tuple, codecs: list[str],
                 separator: str):
        self.base, self.shape, self.dtype, self.chunks = base, shape, dtype, chunks
        self.codec_names, self.separator = codecs, separator
        self.ndim = len(shape)
        self.nbytes = int(math.prod(shape)) * dtype.itemsize

    @classmethod
    def of(cls, base: Path) -> LocalArray | None:
        """The array at ``base`` when its metadata is of the plain layout, else None."""
        meta = _json(base / "zarr.json")
        try:
            if meta is None or meta.get("zarr_format") != 3 or meta.get("node_type") != "array":
                return None
            shape = tuple(int(s) for s in meta["shape"])
            grid, keys = meta["chunk_grid"], meta["chunk_key_encoding"]
            chunks = tuple(int(s) for s in grid["configuration"]["chunk_shape"])
            codecs = [c["name"] for c in meta["codecs"]]
            endian = (meta["codecs"][0].get("configuration") or {}).get("endian", "little")
            dtype = np.dtype(meta["data_type"])
            separator = (keys.get("configuration") or {}).get("separator", "/")
        except (KeyError, TypeError, ValueError, AttributeError, IndexError):
            return None
        if (grid.get("name") != "regular" or keys.get("name") != "default" or codecs not in PLAIN_CODECS
                or endian != "little" or meta.get("storage_transformers") or dtype.kind not in "uif"
                or len(chunks) != len(shape) or any(c < 1 for c in chunks) or any(s < 0 for s in shape)):
            return None
        return cls(base, shape, dtype, chunks, codecs, separator)

    @property
    def nchunks(self) -> int:
        return int(math.prod(-(-s // c) for s, c in zip(self.shape, self.chunks)))

    @property
    def nchunks_initialized(self) -> int:
        if self.nchunks != 1:
            raise NotImplementedError("counted only for single-chunk arrays")
        return int(self.chunk_path((0,) * self.ndim).is_file())

    def chunk_key(self, index: tuple) -> str:
        return self.separator.join(["c", *map(str, index)])

    def chunk_path(self, index: tuple) -> Path:
        return self.base / self.chunk_key(index)

    def __getitem__(self, key):
        """The whole array (``[...]``) of a single-chunk array of the ``bytes``, ``crc32c`` codecs,
        its checksum checked; a missing chunk reads as zeros, the fill value, as in zarr."""
        if key is not Ellipsis or self.nchunks != 1 or self.codec_names != ["bytes", "crc32c"] \
                or self.chunks != self.shape:
            raise NotImplementedError("a local array is read whole, from one chunk of bytes and crc32c")
        try:
            stored = chunk_file_bytes(self.chunk_path((0,) * self.ndim))
        except FileNotFoundError:
            return np.zeros(self.shape, self.dtype)
        payload = checked_payload(stored)
        if payload is None:
            raise ValueError("the chunk fails its crc32c checksum")
        if len(payload) != self.nbytes:
            raise ValueError(f"the chunk holds {len(payload)} bytes, not {self.nbytes}")
        return np.frombuffer(payload, dtype=self.dtype.newbyteorder("<")).astype(self.dtype).reshape(self.shape)


class LocalGroup:
    """A local archive's group: ``attrs`` (its zarr.json's attributes) and ``group[name]``, a
    :class:`LocalArray`, or the zarr array where that array's metadata is not of the plain layout
    (zarr imported then only); a KeyError where the array is absent."""

    def __init__(self, root: Path, attributes: dict):
        self.root, self.attrs = root, attributes
        self._zarr_group = None

    def __getitem__(self, name: str):
        base = self.root / name
        if not (base / "zarr.json").is_file():
            raise KeyError(name)
        array = LocalArray.of(base)
        if array is not None:
            return array
        if self._zarr_group is None:
            import zarr
            self._zarr_group = zarr.open_group(str(self.root), mode="r")
        return self._zarr_group[name]


def open_local_group(root: Path) -> LocalGroup | None:
    """The archive group at the local directory ``root`` read as files, or None where its zarr.json
    is not a plain v3 group (zarr then opens it, and says what is wrong)."""
    meta = _json(root / "zarr.json")
    if meta is None or meta.get("zarr_format") != 3 or meta.get("node_type") != "group" \
            or not isinstance(meta.get("attributes", {}), dict):
        return None
    return LocalGroup(root, meta.get("attributes", {}))
