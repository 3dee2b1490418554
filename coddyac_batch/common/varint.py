"""LEB128 varints, the one header integer encoding every stream of the format uses."""

from __future__ import annotations

from coddyac_batch.errors import CorruptArchiveError

#: Largest value a header varint may hold (at most 6 bytes).
MAX_VARINT = 2 ** 40 - 1


def put_varint(out: bytearray, value: int) -> None:
    """Append ``value`` (0 <= value <= MAX_VARINT) as LEB128: 7 bits a byte, low group first."""
    if not 0 <= value <= MAX_VARINT:
        raise ValueError(f"varint value {value} out of range [0, {MAX_VARINT}]")
    while True:
        b = value & 0x7F
        value >>= 7
        if value:
            out.append(b | 0x80)
        else:
            out.append(b)
            return


def get_varint(buf: bytes, pos: int, what: str) -> tuple[int, int]:
    """Read a canonical varint at ``pos``; returns (value, next position).

    Raises CorruptArchiveError naming ``what`` when the varint is truncated, longer than 6 bytes,
    above MAX_VARINT or not canonical (a multi-byte varint ending in a zero byte).
    """
    v = 0
    shift = 0
    while True:
        if pos >= len(buf):
            raise CorruptArchiveError(f"{what}: header truncated")
        b = buf[pos]
        pos += 1
        v |= (b & 0x7F) << shift
        if not b & 0x80:
            break
        shift += 7
        if shift > 42:
            raise CorruptArchiveError(f"{what}: header varint too long")
    if v > MAX_VARINT or (shift and b == 0):
        raise CorruptArchiveError(f"{what}: header value {v} out of range or not canonical")
    return v, pos
