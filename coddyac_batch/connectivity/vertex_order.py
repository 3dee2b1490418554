"""Vertex-order stream: the original id of each decoded vertex (format: docs/format/connectivity.md).

Real meshes number neighbouring vertices close together, and consecutive decoded vertices are
neighbours, so the original id of each non-dummy decoded vertex is coded as the difference to a
prediction: the previous vertex's id (mode PREV), the previous or the one before, whichever is
closer (mode PREV2, for meshes numbered in interleaved rows), or nothing (mode ABS, for shuffled
orders).  The encoder keeps the mode that codes shortest.  Each difference becomes a class
symbol (+1, 0, or sign and bit length) coded with an adaptive order-0/1/2 symbol model (the
context is the previous differences' classes) and, for classes wider than one value, a mantissa
coded as an int in the context of its bit length.  A shuffled order costs about ``log2(V)``
bits per vertex; a coherent one a few bits.
"""

from __future__ import annotations

import numpy as np

from ..entropy import decode_ints, decode_symbols, encode_ints, encode_symbols
from ..errors import CorruptArchiveError
from . import _kernels as K
from ..varint import get_varint, put_varint
from ._constants import (
    N_ORDER_MODES,
    ORDER_CLASSES,
    ORDER_MAX_EXP,
    ORDER_MODE_ABS,
    ORDER_MODE_PREV,
    ORDER_MODE_PREV2,
    ORDER_VERSION,
)

__all__ = ["encode_vertex_order", "decode_vertex_order"]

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


def _differences(ids: np.ndarray, mode: int):
    """(delta, choice) of each id under ``mode`` (inverse: ``_kernels._order_undelta``)."""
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
    delta, choice = _differences(ids, mode)
    cls, e, mant = _classify(delta)
    if mode == ORDER_MODE_PREV2:
        sym, alphabet = 2 * cls + choice, 2 * ORDER_CLASSES
    else:
        sym, alphabet = cls, ORDER_CLASSES
    sym = sym.astype(np.uint8)
    wide = (cls >= 2) & (e >= 1)
    best = None
    for order in (0, 1, 2):
        data = encode_symbols(sym, alphabet, order)
        if best is None or len(data) < len(best[0]):
            best = (data, order)
    sym_data, order = best
    mant_data = encode_ints(mant[wide], e[wide].astype(np.int32), ORDER_MAX_EXP + 1)
    out = bytearray([ORDER_VERSION, mode, order])
    put_varint(out, len(sym_data))
    return bytes(out) + sym_data + mant_data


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
    streams = [_encode_mode(ids, mode) for mode in range(N_ORDER_MODES)]
    return min(streams, key=len)


def decode_vertex_order(data, decoded, n_original, complete: bool = True) -> np.ndarray:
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
    if len(buf) < 4 or buf[0] != ORDER_VERSION or buf[1] >= N_ORDER_MODES or buf[2] > 2:
        raise CorruptArchiveError(f"{_WHAT}: bad version, mode or symbol order")
    mode, order = buf[1], buf[2]
    n_sym, pos = get_varint(buf, 3, _WHAT)
    if pos + n_sym > len(buf):
        raise CorruptArchiveError(f"{_WHAT}: symbol stream runs past the end")
    alphabet = 2 * ORDER_CLASSES if mode == ORDER_MODE_PREV2 else ORDER_CLASSES
    sym = decode_symbols(buf[pos : pos + n_sym], n_real, alphabet, order).astype(np.int64)
    if mode == ORDER_MODE_PREV2:
        choice = (sym & 1).astype(np.uint8)
        cls = sym >> 1
    else:
        choice = np.zeros(n_real, dtype=np.uint8)
        cls = sym
    wide_cls = cls >= 2
    e = np.where(wide_cls, (cls - 2) >> 1, 0)
    wide = wide_cls & (e >= 1)
    mant = decode_ints(buf[pos + n_sym :], e[wide].astype(np.int32), ORDER_MAX_EXP + 1)
    half = np.int64(1) << np.maximum(e[wide] - 1, 0)
    if mant.size and (np.any(mant < -half) or np.any(mant >= half)):
        raise CorruptArchiveError(f"{_WHAT}: mantissa out of range")
    m = (np.int64(1) << e) - 1
    m[wide] += mant + half
    delta = np.where(cls == 0, 1, 0)
    delta = np.where(wide_cls & (cls % 2 == 0), m + 2, delta)
    delta = np.where(wide_cls & (cls % 2 == 1), -m - 1, delta)
    ids = np.empty(n_real, dtype=np.int64)
    K._order_undelta(int(mode), delta, choice, ids)
    if n_real and (ids.min() < 0 or ids.max() >= n_original):
        raise CorruptArchiveError(f"{_WHAT}: vertex id out of [0, {n_original})")
    if complete and np.bincount(ids, minlength=n_original).min(initial=1) < 1:
        raise CorruptArchiveError(f"{_WHAT}: an original vertex id is missing")
    out = np.full(is_dummy.size, -1, dtype=np.int64)
    out[~is_dummy] = ids
    return out
