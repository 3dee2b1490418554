"""Layout of one patch blob (FORMAT.md section 5): a varint header, then the patch's streams back
to back. Version 2 named owned and ghost vertices by id lists; versions 3 and 4 name every vertex by its
global id in the vertex-order stream and flag the ghosts; in version 5 the partition of the decoded
mesh names them, and a blob holds only its residuals."""

from __future__ import annotations

from coddyac_batch.archive.format import LAYOUTS
from coddyac_batch.common.varint import get_varint, put_varint
from coddyac_batch.errors import CorruptArchiveError

#: The two counts that open every blob header (then one length per stream).
BLOB_COUNTS = ("owned", "ghosts")


def pack_blob(n_owned: int, n_ghosts: int, streams) -> bytes:
    """Header and streams (in the order of the current version's ``blob_streams``) of one patch."""
    out = bytearray()
    for value in (n_owned, n_ghosts, *map(len, streams)):
        put_varint(out, value)
    return bytes(out) + b"".join(streams)


#: A blob header is a few varints (10 bytes at most each): this many bytes always hold it.
BLOB_HEADER_MAX = 10 * (len(BLOB_COUNTS) + max(len(layout.blob_streams) for layout in LAYOUTS.values()))


def blob_fields(head: bytes, what: str, version: int) -> dict:
    """The header fields of a blob (the counts, '<stream>_bytes', 'header_bytes') from its first
    bytes (``BLOB_HEADER_MAX`` of them always suffice)."""
    pos, fields = 0, {}
    for name in BLOB_COUNTS + tuple(f"{s}_bytes" for s in LAYOUTS[version].blob_streams):
        fields[name], pos = get_varint(head, pos, what)
    fields["header_bytes"] = pos
    return fields


def unpack_blob(blob: bytes, what: str, version: int) -> tuple[dict, dict]:
    """(header fields, as :func:`blob_fields`; streams by name)."""
    fields = blob_fields(blob, what, version)
    names = LAYOUTS[version].blob_streams
    pos = fields["header_bytes"]
    if pos + sum(fields[f"{s}_bytes"] for s in names) != len(blob):
        raise CorruptArchiveError(f"{what}: stream lengths do not add up to the patch's {len(blob)} bytes")
    streams = {}
    for name in names:
        streams[name] = blob[pos:pos + fields[f"{name}_bytes"]]
        pos += fields[f"{name}_bytes"]
    return fields, streams


def patch_index(lengths) -> bytes:
    """The 'patch_index' stream: the byte length of every patch blob, as varints."""
    out = bytearray()
    for length in lengths:
        put_varint(out, length)
    return bytes(out)


def patch_lengths(index: bytes, n_patches: int, what: str) -> list[int]:
    """The blob lengths a 'patch_index' stream lists (exactly ``n_patches`` of them)."""
    lengths, pos = [], 0
    for _ in range(n_patches):
        length, pos = get_varint(index, pos, f"{what}: stream 'patch_index'")
        lengths.append(length)
    if pos != len(index):
        raise CorruptArchiveError(f"{what}: stream 'patch_index' does not match the patches")
    return lengths


def patch_spans(index: bytes, n_patches: int, total: int, what: str) -> list[tuple[int, int]]:
    """(offset, length) of every blob within a version-2 'patches' stream of ``total`` bytes."""
    spans, offset = [], 0
    for length in patch_lengths(index, n_patches, what):
        spans.append((offset, length))
        offset += length
    if offset != total:
        raise CorruptArchiveError(f"{what}: stream 'patch_index' does not match the patches")
    return spans
