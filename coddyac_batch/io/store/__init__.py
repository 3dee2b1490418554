"""The trajectory store: an animation as a zarr v3 group, chunked by vertex and frame ranges.

What ``coddyac ingest`` writes, so that later stages can read any vertex range, and any frame
range of it, by reading whole chunks. The layout is specified in docs/format/store.md:

- array ``vertices``: float32 (F, V, 3), chunks (Cf, C, 3), codecs bytes (little-endian) + zstd
  level 3: chunk (j, k, 0) holds frames ``j Cf ..`` of the C vertices ``k C ..``;
- array ``faces``: int64 (T, 3), chunks (min(T, 2**20), 3), same codecs;
- group attribute ``coddyac_store``: ``{"version": 1 or 2, "frames": F, "vertices": V,
  "triangles": T, "chunk_vertices": C, ("chunk_frames": Cf, version 2 only) "source": str,
  "complete": bool}``.

Store version 1 (frozen) has every frame in one chunk (Cf = F, no ``chunk_frames`` field);
version 2 adds ``chunk_frames`` and is written only when Cf < F, so a store whose frames fit in
one chunk is byte for byte what version 1 wrote. :func:`store_chunk_frames` is the rule that
picks Cf: :data:`DEFAULT_CHUNK_FRAMES` for sequences longer than one temporal segment
(:data:`FRAME_CHUNKS_ABOVE`), else F.

``complete`` is written false when the store is created and set true only after the last chunk
(the last write of all); readers refuse a store without it. On top of that the store is built
under a hidden temporary sibling name and renamed into place when complete, so an interrupted
ingest leaves nothing at the output path, and a killed one only a hidden ``.NAME.*.tmp``
directory that opens as incomplete.

Reads go through :func:`~coddyac_batch.storage.remote.storage_call`: a failure of the storage is retried,
then raised as StorageError, never taken for an invalid store (InputError).

The parts: :mod:`.layout` (versions, header, chunk sizes, codecs), :mod:`.writer`,
:mod:`.reader`.
"""

from __future__ import annotations

from coddyac_batch.io.source import DEFAULT_CHUNK_VERTICES
from coddyac_batch.io.store.layout import (
    DEFAULT_CHUNK_FRAMES,
    STORE_ATTRIBUTE,
    STORE_VERSION,
    STORE_VERSIONS,
    store_chunk_frames,
)
from coddyac_batch.io.store.reader import StoreSource
from coddyac_batch.io.store.writer import StoreWriter, write_store

__all__ = [
    "DEFAULT_CHUNK_FRAMES",
    "DEFAULT_CHUNK_VERTICES",
    "STORE_ATTRIBUTE",
    "STORE_VERSION",
    "STORE_VERSIONS",
    "StoreSource",
    "StoreWriter",
    "store_chunk_frames",
    "write_store",
]
