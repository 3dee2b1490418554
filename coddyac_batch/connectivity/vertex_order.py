"""Vertex-order stream: the original id of each decoded vertex (format: docs/format/connectivity.md).

Real meshes number neighbouring vertices close together, and consecutive decoded vertices are
neighbours, so the original id of each non-dummy decoded vertex is coded as the difference to a
prediction: the previous vertex's id (mode PREV), the previous or the one before, whichever is
closer (mode PREV2, for meshes numbered in interleaved rows), one of the M most recent distinct
id ranges (mode RECENT, for subdivided meshes, whose old vertices and each level's edge points
are numbered in separate ranges that a traversal visits in turn), or nothing (mode ABS, for
shuffled orders).  The encoder keeps the mode (and for RECENT the slot count and threshold) that
codes shortest.  Each difference becomes a class symbol (+1, 0, or sign and bit length) coded
with an adaptive order-0/1/2 symbol model and, for classes wider than one value, a mantissa
coded as an int in the context of its bit length.  A shuffled order costs about ``log2(V)``
bits per vertex; a coherent one a few bits.
"""

from __future__ import annotations

import numpy as np

from coddyac_batch.common.kernels import Kernels
from coddyac_batch.common.varint import get_varint, put_varint
from coddyac_batch.connectivity._constants import (
    N_ORDER_MODES,
    ORDER_CLASSES,
    ORDER_MAX_EXP,
    ORDER_MAX_SLOTS,
    ORDER_MIN_SLOTS,
    ORDER_MODE_ABS,
    ORDER_MODE_PREV,
    ORDER_MODE_PREV2,
    ORDER_MODE_RECENT,
    ORDER_RECENT_NEAR_BITS,
    ORDER_RECENT_SINCE,
    ORDER_RECENT_SLOTS,
    ORDER_VERSION,
)
from coddyac_batch.connectivity.codec import require_archive_version
from coddyac_batch.entropy import decode_ints, decode_symbols, encode_ints, encode_symbols_shortest
from coddyac_batch.errors import CorruptArchiveError

K = Kernels("coddyac_batch.connectivity._order_kernels")

__all__ = ["encode_vertex_order", "decode_vertex_order", "traversal_numbering"]

_WHAT = "vertex-order stream"


def _bit_length(x: np.ndarray) -> np.ndarray:
    """Bit length of non-negative int64 values below 2**52."""
    _, exp = np.frexp(x.astype(np.float64))
    return exp.astype(np.int64)


def _classify(delta: np.ndarray):
    """(class, exponent, signed mantissa) of each difference (see ``_constants``)."""
    cls = np.empty(delta.shape, dtype=np.int64)
    pos = delta >= 2
    neg = delta <= -1
    m = np.where(pos, delta - 2, np.where(neg, -delta - 1, 0))
    e = _bit_length(m + 1) - 1
    mant = m + 1 - (np.int64(1) << e) - np.where(e >= 1, np.int64(1) << np.maximum(e - 1, 0), 0)
    cls[delta == 1] = 0
    cls[delta == 0] = 1
    cls[pos] = 2 + 2 * e[pos]
    cls[neg] = 3 + 2 * e[neg]
    return cls, e, mant


def _mantissas(cls: np.ndarray, e: np.ndarray, mant: np.ndarray) -> bytes:
    """The int stream of the mantissas of classes wider than one value, context the bit length."""
    wide = (cls >= 2) & (e >= 1)
    return encode_ints(mant[wide], e[wide].astype(np.int32), ORDER_MAX_EXP + 1)


def _deltas(cls: np.ndarray, mant_data: bytes) -> np.ndarray:
    """Differences from their classes and the mantissa stream (inverse of ``_classify``)."""
    wide_cls = cls >= 2
    e = np.where(wide_cls, (cls - 2) >> 1, 0)
    wide = wide_cls & (e >= 1)
    mant = decode_ints(mant_data, e[wide].astype(np.int32), ORDER_MAX_EXP + 1)
    half = np.int64(1) << np.maximum(e[wide] - 1, 0)
    if mant.size and (np.any(mant < -half) or np.any(mant >= half)):
        raise CorruptArchiveError(f"{_WHAT}: mantissa out of range")
    m = (np.int64(1) << e) - 1
    m[wide] += mant + half
    delta = np.where(cls == 0, 1, 0)
    delta = np.where(wide_cls & (cls % 2 == 0), m + 2, delta)
    return np.where(wide_cls & (cls % 2 == 1), -m - 1, delta)


def _differences(ids: np.ndarray, mode: int):
    """(delta, choice) of each id under mode PREV, PREV2 or ABS (inverse: ``_kernels._order_undelta``)."""
    p1 = np.concatenate([[-1], ids[:-1]])
    choice = np.zeros(ids.size, dtype=np.uint8)
    if mode == ORDER_MODE_PREV:
        return ids - p1, choice
    if mode == ORDER_MODE_ABS:
        return ids + 1, choice
    p2 = np.concatenate([[-1, -1], ids[:-2]])[: ids.size]
    # Ties keep the previous vertex, so a coherent order pays almost nothing for the choice.
    choice[np.abs(ids - p2 - 1) < np.abs(ids - p1 - 1)] = 1
    return ids - np.where(choice == 1, p2, p1), choice


def _encode_mode(ids: np.ndarray, mode: int) -> bytes:
    """Mode PREV, PREV2 or ABS: one class-symbol stream (PREV2: with the choice bit), mantissas."""
    delta, choice = _differences(ids, mode)
    cls, e, mant = _classify(delta)
    if mode == ORDER_MODE_PREV2:
        sym, alphabet = 2 * cls + choice, 2 * ORDER_CLASSES
    else:
        sym, alphabet = cls, ORDER_CLASSES
    sym_data, order = encode_symbols_shortest(sym.astype(np.uint8), alphabet)
    out = bytearray([ORDER_VERSION, mode, order])
    put_varint(out, len(sym_data))
    return bytes(out) + sym_data + _mantissas(cls, e, mant)


def _conditional_entropy_bits(sym: np.ndarray, alphabet: int) -> float:
    """Empirical entropy, in bits, of ``sym`` given the symbol before (0 before the first)."""
    prev = np.concatenate([[0], sym[:-1]]).astype(np.int64)
    pairs = np.bincount(prev * alphabet + sym, minlength=alphabet * alphabet).astype(np.float64)
    given = np.repeat(np.bincount(prev, minlength=alphabet), alphabet).astype(np.float64)
    return float(np.sum(pairs * np.log2(np.maximum(given, 1) / np.maximum(pairs, 1))))


class _RecentSplit:
    """``ids`` under mode RECENT with ``n_slots`` slots and threshold ``near_bits``: each id's
    slot, and the class, exponent and mantissa of its difference."""

    def __init__(self, ids: np.ndarray, n_slots: int, near_bits: int):
        self.n_slots, self.near_bits = n_slots, near_bits
        self.slot = np.empty(ids.size, dtype=np.uint8)
        delta = np.empty(ids.size, dtype=np.int64)
        K._order_recent(ids, n_slots, near_bits, self.slot, delta)
        self.cls, self.e, self.mant = _classify(delta)

    def estimate(self) -> float:
        """Bits the stream would take, from empirical entropies: coding every setting's streams
        costs twice as much and picks the same within 0.02%."""
        cls, e, slot = self.cls, self.e, self.slot
        bits = _conditional_entropy_bits(slot.astype(np.int64), self.n_slots)
        bits += sum(_conditional_entropy_bits(cls[slot == j], ORDER_CLASSES) for j in range(self.n_slots))
        return bits + float(e[(cls >= 2) & (e >= 1)].sum())


def _encode_recent(ids: np.ndarray, n_slots: int, near_bits: int) -> bytes:
    """Mode RECENT with these settings (see :func:`_encode_split`)."""
    return _encode_split(_RecentSplit(ids, n_slots, near_bits))


def _encode_split(split: _RecentSplit) -> bytes:
    """Mode RECENT: the slot stream, one class stream per slot (a slot's differences have their
    own statistics: the front slot follows the traversal, the others catch returns to older
    id ranges), mantissas."""
    slot, cls, e, mant, n_slots = split.slot, split.cls, split.e, split.mant, split.n_slots
    slot_data, slot_order = encode_symbols_shortest(slot, n_slots)
    out = bytearray([ORDER_VERSION, ORDER_MODE_RECENT, n_slots, split.near_bits, slot_order])
    put_varint(out, len(slot_data))
    out += slot_data
    for j in range(n_slots):
        cls_data, cls_order = encode_symbols_shortest(cls[slot == j].astype(np.uint8), ORDER_CLASSES)
        out.append(cls_order)
        put_varint(out, len(cls_data))
        out += cls_data
    return bytes(out) + _mantissas(cls, e, mant)


def encode_vertex_order(decoded_to_original, n_original) -> bytes:
    """Encode the map from decoded to original vertex ids.

    Parameters
    ----------
    decoded_to_original : (V',) int64
        Original id of each decoded vertex, -1 at dummies (split copies repeat an id).
    n_original : int
        Number of original vertices.

    Returns
    -------
    bytes
    """
    d2o = np.asarray(decoded_to_original)
    if d2o.ndim != 1 or d2o.dtype.kind not in "iu":
        raise ValueError(
            f"decoded_to_original must be a 1-D integer array, got {d2o.dtype} of shape {d2o.shape}"
        )
    d2o = d2o.astype(np.int64)
    n_original = int(n_original)
    if not 0 <= n_original < 2**ORDER_MAX_EXP:
        raise ValueError(f"n_original must be in [0, 2**{ORDER_MAX_EXP}), got {n_original}")
    if d2o.size and (d2o.min() < -1 or d2o.max() >= n_original):
        raise ValueError(
            f"decoded_to_original (shape {d2o.shape}) holds ids outside [-1, {n_original})"
        )
    ids = d2o[d2o >= 0]
    # One candidate at a time (the shortest so far kept): their temporaries take some 100 bytes
    # a vertex, more than the rest of a whole mesh's coding holds.
    best = _encode_mode(ids, ORDER_MODE_PREV)
    for candidate in (lambda: _encode_mode(ids, ORDER_MODE_PREV2), lambda: _encode_mode(ids, ORDER_MODE_ABS),
                      lambda: _encode_split(_best_recent_split(ids))):
        stream = candidate()
        if len(stream) < len(best):
            best = stream
    return best


def _best_recent_split(ids: np.ndarray) -> _RecentSplit:
    """The RECENT settings of least estimated bits (ties: the first tried); one candidate is
    held besides the best, so memory stays a few bytes per vertex."""
    best, best_bits = None, 0.0
    for n_slots in ORDER_RECENT_SLOTS:
        for near_bits in ORDER_RECENT_NEAR_BITS:
            split = _RecentSplit(ids, n_slots, near_bits)
            bits = split.estimate()
            if best is None or bits < best_bits:
                best, best_bits = split, bits
    return best


def decode_vertex_order(data, decoded, n_original, complete: bool = True,
                        format_version: int | None = None) -> np.ndarray:
    """Decode the map written by :func:`encode_vertex_order`.

    Parameters
    ----------
    data : bytes
    decoded : DecodedConnectivity
        Gives ``V'`` and the dummy positions.
    n_original : int
        Ids are in ``[0, n_original)``.
    complete : bool
        Every id in ``[0, n_original)`` must occur (a whole mesh); False for a patch, which
        names a subset of a larger mesh's ids.
    format_version : int, optional
        Format version of the archive holding the stream: mode RECENT is refused before
        version 4. None (a stream on its own): every mode is allowed.

    Returns
    -------
    (V',) int64
        Original id per decoded vertex, -1 exactly at dummies.

    Raises
    ------
    CorruptArchiveError
        Undecodable bytes, an id out of range, an original id missing, or more original ids
        than decoded vertices.
    """
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise ValueError(f"data must be bytes, got {type(data).__name__}")
    buf = bytes(data)
    n_original = int(n_original)
    is_dummy = np.asarray(decoded.is_dummy, dtype=bool)
    n_real = int((~is_dummy).sum())
    if n_original < 0 or (complete and n_original > n_real):
        raise CorruptArchiveError(
            f"{_WHAT}: {n_original} original vertices for {n_real} decoded non-dummy vertices"
        )
    if len(buf) < 4 or buf[0] != ORDER_VERSION or buf[1] >= N_ORDER_MODES:
        raise CorruptArchiveError(f"{_WHAT}: bad version or mode")
    if buf[1] == ORDER_MODE_RECENT:
        require_archive_version(format_version, ORDER_RECENT_SINCE, _WHAT, "mode RECENT")
        ids = _decode_recent(buf, n_real)
    else:
        ids = _decode_mode(buf, n_real)
    if n_real and (ids.min() < 0 or ids.max() >= n_original):
        raise CorruptArchiveError(f"{_WHAT}: vertex id out of [0, {n_original})")
    if complete and np.bincount(ids, minlength=n_original).min(initial=1) < 1:
        raise CorruptArchiveError(f"{_WHAT}: an original vertex id is missing")
    out = np.full(is_dummy.size, -1, dtype=np.int64)
    out[~is_dummy] = ids
    return out


def _decode_mode(buf: bytes, n: int) -> np.ndarray:
    """The ``n`` ids of a mode PREV, PREV2 or ABS stream."""
    mode, order = buf[1], buf[2]
    if order > 2:
        raise CorruptArchiveError(f"{_WHAT}: bad symbol order {order}")
    n_sym, pos = get_varint(buf, 3, _WHAT)
    if pos + n_sym > len(buf):
        raise CorruptArchiveError(f"{_WHAT}: symbol stream runs past the end")
    alphabet = 2 * ORDER_CLASSES if mode == ORDER_MODE_PREV2 else ORDER_CLASSES
    sym = decode_symbols(buf[pos : pos + n_sym], n, alphabet, order).astype(np.int64)
    if mode == ORDER_MODE_PREV2:
        choice = (sym & 1).astype(np.uint8)
        cls = sym >> 1
    else:
        choice = np.zeros(n, dtype=np.uint8)
        cls = sym
    delta = _deltas(cls, buf[pos + n_sym :])
    ids = np.empty(n, dtype=np.int64)
    K._order_undelta(int(mode), delta, choice, ids)
    return ids


def _sub_stream(buf: bytes, pos: int, what: str) -> tuple[int, bytes, int]:
    """(context order, bytes, next position) of an order byte + varint length + stream."""
    if pos >= len(buf) or buf[pos] > 2:
        raise CorruptArchiveError(f"{_WHAT}: {what}: missing or bad symbol order")
    size, start = get_varint(buf, pos + 1, _WHAT)
    if start + size > len(buf):
        raise CorruptArchiveError(f"{_WHAT}: {what} runs past the end")
    return buf[pos], buf[start : start + size], start + size


def _decode_recent(buf: bytes, n: int) -> np.ndarray:
    """The ``n`` ids of a mode RECENT stream."""
    if len(buf) < 6:
        raise CorruptArchiveError(f"{_WHAT}: truncated header")
    n_slots, near_bits = buf[2], buf[3]
    if not ORDER_MIN_SLOTS <= n_slots <= ORDER_MAX_SLOTS or near_bits > ORDER_MAX_EXP + 1:
        raise CorruptArchiveError(f"{_WHAT}: bad slot count {n_slots} or threshold {near_bits}")
    order, data, pos = _sub_stream(buf, 4, "slot stream")
    slot = decode_symbols(data, n, n_slots, order)
    cls = np.empty(n, dtype=np.int64)
    for j in range(n_slots):
        at = slot == j
        order, data, pos = _sub_stream(buf, pos, f"class stream of slot {j}")
        cls[at] = decode_symbols(data, int(at.sum()), ORDER_CLASSES, order)
    delta = _deltas(cls, buf[pos:])
    ids = np.empty(n, dtype=np.int64)
    K._order_unrecent(slot, delta, n_slots, near_bits, ids)
    return ids


def traversal_numbering(decoded_to_original: np.ndarray, n_original: int) -> np.ndarray:
    """A numbering of the vertices in the order the traversal decodes them: (V,) int64, the
    original id of new vertex i. A vertex split by the traversal takes the place of its first
    copy; vertices in no face (which the traversal never reaches) come last, in their order.
    Renumbered so, a mesh's vertex-order stream codes ids 0, 1, 2, ... (``--any-order``).

    Parameters
    ----------
    decoded_to_original : (V',) int64, from :func:`coddyac_batch.connectivity.encode_connectivity`
    n_original : int
    """
    ids = np.asarray(decoded_to_original, dtype=np.int64)
    ids = ids[ids >= 0]
    seen, first = np.unique(ids, return_index=True)
    reached = ids[np.sort(first)]
    unreached = np.setdiff1d(np.arange(n_original, dtype=np.int64), seen, assume_unique=True)
    return np.concatenate([reached, unreached])
