"""Connectivity coder: any triangle soup <-> one byte stream (format: docs/format/connectivity.md).

The encoder entropy-codes the parts of the EdgeBreaker traversal (``traversal``: the soup made
a closed oriented manifold, the CLERS symbols and their side ints). The decoder rebuilds the
traversal forward with active boundary loops (``_edgebreaker_decode_kernels._eb_decode``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from coddyac_batch.common.kernels import Kernel
from coddyac_batch.common.varint import get_varint, put_varint
from coddyac_batch.connectivity._constants import (
    CLERS_BASE_MAX_ORDER,
    CLERS_HIGH_ORDERS_SINCE,
    CLERS_LONG,
    CLERS_LONG_ORDERS,
    CLERS_MAX_ORDER,
    CONN_FIELDS,
    CONN_MAGIC,
    CONN_VERSION,
    FLIPS_ORDER,
    MAX_ITEMS_PER_BYTE,
    N_EXTRA_CTX,
    N_INT_CTX,
    N_OPS,
    OP_D,
    ST_BAD_OFFSET,
    ST_BAD_OP,
    ST_CAPACITY,
    ST_INTS_COUNT,
    ST_OK,
    ST_OPS_LONG,
    ST_OPS_SHORT,
)
from coddyac_batch.connectivity.traversal import DecodedConnectivity, _check_faces, _side_int_layout, _traverse
from coddyac_batch.entropy import decode_ints, decode_symbols, encode_ints, encode_symbols, encode_symbols_shortest
from coddyac_batch.errors import CorruptArchiveError

_eb_decode = Kernel("coddyac_batch.connectivity._edgebreaker_decode_kernels", "_eb_decode")
_derive_offsets = Kernel("coddyac_batch.connectivity._edgebreaker_offset_kernels", "_derive_offsets")

__all__ = [
    "ConnectivityEncoding",
    "encode_connectivity",
    "decode_connectivity",
    "restore_faces",
    "clers_string",
    "require_archive_version",
]

_STATUS = {
    ST_BAD_OP: "impossible CLERS symbol for the decoder state",
    ST_BAD_OFFSET: "split offset or merge operand out of range",
    ST_OPS_SHORT: "CLERS string ends inside a component",
    ST_OPS_LONG: "CLERS symbols left after the last component",
    ST_INTS_COUNT: "side ints not consumed exactly",
    ST_CAPACITY: "more triangles or vertices than the header announces",
}


@dataclass(frozen=True, eq=False)
class ConnectivityEncoding:
    """Result of :func:`encode_connectivity`.

    Attributes
    ----------
    stream : bytes
        Everything the decoder needs (the vertex order is stored separately).
    decoded_to_original : (V',) int64
        Original id of each decoded vertex, -1 for a dummy.
    decoded : DecodedConnectivity
        Exactly what ``decode_connectivity(stream)`` returns.
    symbols : (n_symbols,) uint8
        The CLERS string (``clers_string`` prints it).
    stats : dict
        Symbol counts and sub-stream sizes, for reports.
    """

    stream: bytes
    decoded_to_original: np.ndarray
    decoded: DecodedConnectivity
    symbols: np.ndarray
    stats: dict = field(default_factory=dict)


def clers_string(symbols) -> str:
    """The CLERS string as text, one letter per symbol (``CLERSDXM``)."""
    return "".join("CLERSDXM"[int(s)] for s in np.asarray(symbols))


def _extra_values(extra: np.ndarray):
    """Extra faces as ints: first vertex minus the previous face's first, then 2nd/3rd minus 1st."""
    vals = np.empty(extra.shape, dtype=np.int64)
    first = extra[:, 0]
    vals[:, 0] = np.diff(first, prepend=0)
    vals[:, 1] = extra[:, 1] - first
    vals[:, 2] = extra[:, 2] - first
    ctx = np.tile(np.arange(3, dtype=np.int32), extra.shape[0])
    return vals.ravel(), ctx


def _best_symbols(symbols: np.ndarray, alphabet: int) -> tuple[bytes, int]:
    """Shortest coding over the context orders (not the lowest ones on long strings, nor those
    with more contexts than symbols, which cannot learn and whose models cost time to set up)."""
    orders = range(CLERS_MAX_ORDER + 1) if symbols.size < CLERS_LONG else CLERS_LONG_ORDERS
    return encode_symbols_shortest(symbols, alphabet, [o for o in orders if alphabet ** o <= symbols.size])


# ----------------------------------------------------------------------------- encoder
def encode_connectivity(faces, n_vertices) -> ConnectivityEncoding:
    """Encode the connectivity of any triangle soup.

    Parameters
    ----------
    faces : (T, 3) integer array
        Vertex indices in ``[0, n_vertices)``; repeated indices, duplicate faces, non-manifold
        edges and vertices, inconsistent orientation, boundaries, handles are all allowed.
    n_vertices : int
        Number of original vertices (unreferenced ones become isolated decoded vertices).

    Returns
    -------
    ConnectivityEncoding

    Raises
    ------
    ValueError
        ``faces`` is not a (T, 3) integer array.
    InputError
        An index is out of range.
    """
    f, n_vertices = _check_faces(faces, n_vertices)
    t = _traverse(f, n_vertices)
    ops, side, int_ctx, extra, flips = t.ops, t.side, t.int_ctx, t.decoded.extra_faces, t.decoded.flips
    t_all, n_comp, isolated = t.decoded.n_faces, t.decoded.n_components, t.decoded.n_isolated
    n_ops = ops.size

    # Sub-streams.
    clers, clers_order = _best_symbols(ops, N_OPS) if n_ops else (b"", 2)
    ints_data = encode_ints(side, int_ctx, N_INT_CTX)
    flips_data = (
        encode_symbols(flips.astype(np.uint8), 2, FLIPS_ORDER) if flips.any() else b""
    )
    ev, ec = _extra_values(extra)
    extra_data = encode_ints(ev, ec, N_EXTRA_CTX)
    values = {
        "n_faces": t_all,
        "n_extra": int(extra.shape[0]),
        "n_components": int(n_comp),
        "n_symbols": int(n_ops),
        "n_isolated": int(isolated),
        "clers_order": clers_order,
        "clers_bytes": len(clers),
        "ints_bytes": len(ints_data),
        "flips_bytes": len(flips_data),
        "extra_bytes": len(extra_data),
        "pad_bytes": 0,
    }
    items = _items(values)
    body = clers + ints_data + flips_data + extra_data
    pad = 0
    while True:
        values["pad_bytes"] = pad
        head = _header(values)
        total = len(head) + len(body) + pad
        if items <= MAX_ITEMS_PER_BYTE * total:
            break
        pad = -(-items // MAX_ITEMS_PER_BYTE) - len(head) - len(body)
    stream = head + body + bytes(pad)
    counts = np.bincount(ops, minlength=N_OPS)
    stats = {
        "n_symbols": int(n_ops),
        **{f"n_{ch}": int(counts[k]) for k, ch in enumerate("CLERSDXM")},
        "n_dummies": t.n_dummies,
        "n_split_copies": t.n_split_copies,
        "n_flipped": int(flips.sum()),
        "clers_order": clers_order,
        "header_bytes": len(head),
        "clers_bytes": len(clers),
        "ints_bytes": len(ints_data),
        "flips_bytes": len(flips_data),
        "extra_bytes": len(extra_data),
        "pad_bytes": pad,
        "stream_bytes": len(stream),
    }
    return ConnectivityEncoding(
        stream=stream, decoded_to_original=t.decoded_to_original, decoded=t.decoded, symbols=ops, stats=stats
    )


def _items(v: dict) -> int:
    return v["n_symbols"] + v["n_isolated"] + 3 * v["n_extra"] + v["n_components"]


def _header(values: dict) -> bytes:
    out = bytearray(CONN_MAGIC)
    out.append(CONN_VERSION)
    out.append(len(CONN_FIELDS))
    for name in CONN_FIELDS:
        put_varint(out, int(values[name]))
    return bytes(out)


# ----------------------------------------------------------------------------- decoder
def require_archive_version(format_version: int | None, since: int, what: str, feature: str) -> None:
    """Refuse a stream feature that the archive's format version predates.

    Parameters
    ----------
    format_version : int or None
        Format version of the archive the stream comes from; None when there is no archive
        (a stream decoded on its own may use every feature this reader knows).
    since : int
        First archive format version in which ``feature`` may appear.
    what, feature : str
        The stream and the feature, for the message.

    Raises
    ------
    CorruptArchiveError
        When ``format_version < since``: no writer of that version could have written it.
    """
    if format_version is not None and format_version < since:
        raise CorruptArchiveError(f"{what}: {feature} appears from archive format version {since} on, "
                                  f"this archive is version {format_version}")


def _parse_header(buf: bytes) -> tuple[dict, int]:
    what = "connectivity stream"
    if len(buf) < len(CONN_MAGIC) + 2 or buf[: len(CONN_MAGIC)] != CONN_MAGIC:
        raise CorruptArchiveError(f"{what}: bad magic (not a connectivity stream)")
    pos = len(CONN_MAGIC)
    version = buf[pos]
    n_fields = buf[pos + 1]
    pos += 2
    if version != CONN_VERSION:
        raise CorruptArchiveError(f"{what}: unsupported version {version} (this reader: 1)")
    if n_fields != len(CONN_FIELDS):
        raise CorruptArchiveError(f"{what}: {n_fields} header fields, version 1 has 11")
    values = {}
    for name in CONN_FIELDS:
        values[name], pos = get_varint(buf, pos, what)
    return values, pos


def decode_connectivity(stream, format_version: int | None = None) -> DecodedConnectivity:
    """Decode a stream written by :func:`encode_connectivity`.

    Parameters
    ----------
    stream : bytes
    format_version : int, optional
        Format version of the archive holding the stream: CLERS context orders above 2 are
        refused before version 4. None (a stream on its own): every order is allowed.

    Returns
    -------
    DecodedConnectivity

    Raises
    ------
    CorruptArchiveError
        When ``stream`` is not a stream the encoder can write (every allocation is bounded by
        the stream length first).
    """
    if not isinstance(stream, (bytes, bytearray, memoryview)):
        raise ValueError(f"stream must be bytes, got {type(stream).__name__}")
    buf = bytes(stream)
    what = "connectivity stream"
    v, pos = _parse_header(buf)
    sizes = [v["clers_bytes"], v["ints_bytes"], v["flips_bytes"], v["extra_bytes"], v["pad_bytes"]]
    if pos + sum(sizes) != len(buf):
        raise CorruptArchiveError(
            f"{what}: {len(buf)} bytes, header announces {pos + sum(sizes)}"
        )
    if _items(v) > MAX_ITEMS_PER_BYTE * len(buf):
        raise CorruptArchiveError(f"{what}: counts too large for a stream of {len(buf)} bytes")
    n_ops = v["n_symbols"]
    n_comp = v["n_components"]
    n_extra = v["n_extra"]
    n_iso = v["n_isolated"]
    if n_comp > n_ops or v["clers_order"] > CLERS_MAX_ORDER or n_extra > v["n_faces"]:
        raise CorruptArchiveError(f"{what}: inconsistent header counts")
    if v["clers_order"] > CLERS_BASE_MAX_ORDER:
        require_archive_version(format_version, CLERS_HIGH_ORDERS_SINCE, what,
                                f"CLERS context order {v['clers_order']}")
    parts = []
    for s in sizes:
        parts.append(buf[pos : pos + s])
        pos += s
    clers_data, ints_data, flips_data, extra_data, pad = parts
    if any(pad):
        raise CorruptArchiveError(f"{what}: non-zero padding")

    ops = decode_symbols(clers_data, n_ops, N_OPS, v["clers_order"])
    _, _, _, int_ctx = _side_int_layout(ops)
    side = decode_ints(ints_data, int_ctx, N_INT_CTX)
    derived = np.empty(n_ops, dtype=np.int64)
    st = _derive_offsets(ops, side, derived)
    if st != ST_OK:
        raise CorruptArchiveError(f"{what}: {_STATUS.get(st, f'status {st}')}")
    counts = np.bincount(ops, minlength=N_OPS)
    n_trav_v = 3 * n_comp + int(counts[0] + counts[OP_D])
    faces = np.empty((n_ops + n_comp, 3), dtype=np.int64)
    triples = np.empty((n_trav_v + n_iso, 3), dtype=np.int64)
    is_dummy = np.zeros(n_trav_v + n_iso, dtype=np.uint8)
    st, n_tri, n_dec = _eb_decode(ops, derived, side, n_comp, faces, triples[:n_trav_v],
                                    is_dummy[:n_trav_v])
    if st != ST_OK:
        raise CorruptArchiveError(f"{what}: {_STATUS.get(st, f'status {st}')}")
    if n_tri != faces.shape[0] or n_dec != n_trav_v:
        raise CorruptArchiveError(f"{what}: traversal does not match the symbol counts")
    triples[n_trav_v:] = -1
    is_dummy = is_dummy.astype(bool)
    real = ~np.any(is_dummy[faces], axis=1)
    traversal_faces = faces[real]
    n_real = traversal_faces.shape[0]
    if n_real + n_extra != v["n_faces"]:
        raise CorruptArchiveError(f"{what}: {n_real} + {n_extra} faces, header says {v['n_faces']}")
    if flips_data:
        flips = decode_symbols(flips_data, n_real, 2, FLIPS_ORDER).astype(bool)
    else:
        flips = np.zeros(n_real, dtype=bool)
    ev = decode_ints(extra_data, np.tile(np.arange(3, dtype=np.int32), n_extra), N_EXTRA_CTX)
    ev = ev.reshape(n_extra, 3)
    extra = np.empty((n_extra, 3), dtype=np.int64)
    extra[:, 0] = np.cumsum(ev[:, 0])
    extra[:, 1] = ev[:, 1] + extra[:, 0]
    extra[:, 2] = ev[:, 2] + extra[:, 0]
    n_all = n_trav_v + n_iso
    if n_extra and (extra.min() < 0 or extra.max() >= n_all or is_dummy[extra].any()):
        raise CorruptArchiveError(f"{what}: extra face names a missing or dummy vertex")
    return DecodedConnectivity(
        n_decoded=n_all,
        is_dummy=is_dummy,
        traversal_faces=traversal_faces,
        prediction_triples=triples,
        flips=flips,
        extra_faces=extra,
        n_faces=int(v["n_faces"]),
        n_components=int(n_comp),
        n_isolated=int(n_iso),
    )


def restore_faces(decoded: DecodedConnectivity, decoded_to_original) -> np.ndarray:
    """The input faces, in original ids (same multiset of oriented triangles).

    Parameters
    ----------
    decoded : DecodedConnectivity
    decoded_to_original : (V',) int64
        From :func:`decode_vertex_order` (or the encoder).

    Returns
    -------
    (T, 3) int64
        Traversal faces (input orientation restored) then the extra faces.
    """
    d2o = np.asarray(decoded_to_original)
    if d2o.shape != (decoded.n_decoded,) or d2o.dtype.kind not in "iu":
        raise ValueError(
            f"decoded_to_original must be a ({decoded.n_decoded},) integer array, got "
            f"{d2o.dtype} of shape {d2o.shape}"
        )
    f = decoded.traversal_faces.copy()
    fl = decoded.flips
    f[fl, 1] = decoded.traversal_faces[fl, 2]
    f[fl, 2] = decoded.traversal_faces[fl, 1]
    out = d2o.astype(np.int64)[np.concatenate([f, decoded.extra_faces])]
    if out.size and out.min() < 0:
        raise CorruptArchiveError("vertex order maps a face vertex to a dummy")
    return out
