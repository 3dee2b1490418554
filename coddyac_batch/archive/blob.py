"""Layout of one patch blob (format version 2, FORMAT.md section 5): a varint header, then the
patch's streams back to back."""

from __future__ import annotations

from ..errors import CorruptArchiveError
from ..varint import get_varint, put_varint

#: Varint header fields of a patch blob, in order: two counts, then one length per stream.
BLOB_FIELDS = ("owned", "ghosts", "owned_bytes", "ghost_bytes", "connectivity_bytes", "order_bytes",
               "residual_bytes")
#: The streams of a blob, in order.
BLOB_STREAMS = ("owned", "ghosts", "connectivity", "order", "residuals")


def pack_blob(n_owned: int, n_ghosts: int, streams) -> bytes:
    """Header and streams (in BLOB_STREAMS order) of one patch."""
    out = bytearray()
    for value in (n_owned, n_ghosts, *map(len, streams)):
        put_varint(out, value)
    return bytes(out) + b"".join(streams)


def unpack_blob(blob: bytes, what: str) -> tuple[dict, dict]:
    """(header fields incl. 'header_bytes', streams by name) of one patch blob."""
    pos = 0
    fields = {}
    for name in BLOB_FIELDS:
        fields[name], pos = get_varint(blob, pos, what)
    fields["header_bytes"] = pos
    if pos + sum(fields[n] for n in BLOB_FIELDS[2:]) != len(blob):
        raise CorruptArchiveError(f"{what}: stream lengths do not add up to the patch's {len(blob)} bytes")
    streams = {}
    for name, field in zip(BLOB_STREAMS, BLOB_FIELDS[2:]):
        streams[name] = blob[pos:pos + fields[field]]
        pos += fields[field]
    return fields, streams


def patch_index(blobs) -> bytes:
    """The 'patch_index' stream: the byte length of every patch blob, as varints."""
    out = bytearray()
    for blob in blobs:
        put_varint(out, len(blob))
    return bytes(out)


def patch_spans(index: bytes, n_patches: int, total: int, what: str) -> list[tuple[int, int]]:
    """(offset, length) of every blob within the 'patches' stream of ``total`` bytes."""
    spans, pos, offset = [], 0, 0
    for _ in range(n_patches):
        length, pos = get_varint(index, pos, f"{what}: stream 'patch_index'")
        spans.append((offset, length))
        offset += length
    if pos != len(index) or offset != total:
        raise CorruptArchiveError(f"{what}: stream 'patch_index' does not match the patches")
    return spans
