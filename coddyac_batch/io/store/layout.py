"""The layout of a trajectory store (docs/format/store.md): its versions, header attribute, chunk
sizes and codecs, which the writer and the reader share.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

#: Name of the group attribute holding the store header.
STORE_ATTRIBUTE = "coddyac_store"
#: The newest store layout (docs/format/store.md): version 2, chunked by frames too. Written
#: only when a chunk holds fewer than every frame; otherwise the writer writes version 1.
STORE_VERSION = 2
#: The store versions the reader reads.
STORE_VERSIONS = (1, 2)
#: A store of more frames than this is chunked by frames too: the codec's default temporal segment
#: length (``codec.segments.DEFAULT_SEGMENT_FRAMES``; a test holds the two equal), so that a long
#: sequence's segments each read few frame chunks.
FRAME_CHUNKS_ABOVE = 1024
#: Frames per chunk of a sequence longer than :data:`FRAME_CHUNKS_ABOVE` (one temporal
#: segment): a segment's read then decodes about ``S / 256 + 1`` frame chunks of its vertices, and
#: a chunk of 8192 vertices is 24 MiB before compression.
DEFAULT_CHUNK_FRAMES = 256
#: Rows of ``faces`` per chunk.
FACE_CHUNK_ROWS = 1 << 20
ZSTD_LEVEL = 3
INT_FIELDS = ("frames", "vertices", "triangles", "chunk_vertices")


def store_chunk_frames(n_frames: int, chunk_frames: int | None = None) -> int:
    """Frames per chunk ``Cf`` of a store of ``n_frames`` frames (the rule every writer follows).

    Parameters
    ----------
    n_frames : int
        ``F >= 1``.
    chunk_frames : int, optional
        The frames per chunk asked for (capped at ``F``). None: :data:`DEFAULT_CHUNK_FRAMES`
        when ``F > FRAME_CHUNKS_ABOVE`` (a sequence cut into temporal segments), else ``F``.

    Returns
    -------
    int
        ``1 <= Cf <= F``. ``Cf == F`` means every frame in one chunk: a store version 1;
        ``Cf < F`` a store version 2.

    Raises
    ------
    ValueError
        ``n_frames`` or ``chunk_frames`` is not a positive integer.
    """
    f = _positive("n_frames", n_frames)
    if chunk_frames is None:
        return DEFAULT_CHUNK_FRAMES if f > FRAME_CHUNKS_ABOVE else f
    return min(_positive("chunk_frames", chunk_frames), f)


def _positive(name: str, value) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value <= 0:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


def store_codecs():
    from zarr.codecs import ZstdCodec

    return [ZstdCodec(level=ZSTD_LEVEL, checksum=False)]


def store_header(n_frames, n_vertices, n_triangles, chunk_vertices, chunk_frames, source,
            complete) -> dict:
    # Version 1 exactly as it always was (no chunk_frames field) when a chunk holds every frame.
    header = {
        "version": 1 if chunk_frames >= n_frames else 2,
        "frames": int(n_frames),
        "vertices": int(n_vertices),
        "triangles": int(n_triangles),
        "chunk_vertices": int(chunk_vertices),
    }
    if chunk_frames < n_frames:
        header["chunk_frames"] = int(chunk_frames)
    header["source"] = str(source)
    header["complete"] = bool(complete)
    return header


def is_store(path: Path) -> bool:
    try:
        doc = json.loads((path / "zarr.json").read_text())
    except (OSError, ValueError):
        return False
    return isinstance(doc, dict) and STORE_ATTRIBUTE in (doc.get("attributes") or {})
