"""CRC32C (Castagnoli), the checksum of an archive's header and of every chunk of its arrays.

The ``crc32c`` package computes it at memory speed, but importing it costs about 0.03 s (its
``__init__`` looks its own version up through importlib.metadata): a third of ``coddyac
inspect``'s work on a small archive, which checksums only its header and a few small chunks.
Payloads up to :data:`SMALL_PAYLOAD` bytes are therefore checksummed here, a table lookup a
byte; larger ones by the package, imported then.
"""

from __future__ import annotations

#: Largest payload checksummed here (about 1 ms); past it the package's import pays for itself.
SMALL_PAYLOAD = 16384
#: The reflected CRC32C polynomial.
_POLYNOMIAL = 0x82F63B78


def _table() -> tuple[int, ...]:
    rows = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = (crc >> 1) ^ (_POLYNOMIAL if crc & 1 else 0)
        rows.append(crc)
    return tuple(rows)


_TABLE = _table()


def crc32c(data) -> int:
    """CRC32C of ``data`` (bytes-like), as ``crc32c.crc32c`` gives it."""
    view = memoryview(data).cast("B")
    if len(view) > SMALL_PAYLOAD:
        import crc32c as fast

        return fast.crc32c(view)
    crc, table = 0xFFFFFFFF, _TABLE
    for byte in view.tobytes():
        crc = table[(crc ^ byte) & 0xFF] ^ (crc >> 8)
    return crc ^ 0xFFFFFFFF
