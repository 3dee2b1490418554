"""The connectivity encoder's EdgeBreaker traversal of any triangle soup, before any entropy
coding: the soup made a closed oriented manifold (``_manifold``), the traversal
(``_edgebreaker_encode_kernels._eb_encode``), the splits whose tip offset the decoder cannot
derive from the symbol string made explicit, and the decoded view the decoder rebuilds
(:class:`DecodedConnectivity`). ``codec`` codes its streams.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coddyac_batch.common.kernels import Kernel
from coddyac_batch.connectivity._constants import INT_CTX_OFFSET, INT_CTX_SPLIT, INT_CTX_STACK, OP_M, OP_S, OP_X, ST_OK
from coddyac_batch.connectivity._manifold import build_closed_manifold
from coddyac_batch.errors import InputError

_eb_encode = Kernel("coddyac_batch.connectivity._edgebreaker_encode_kernels", "_eb_encode")
_derive_offsets = Kernel("coddyac_batch.connectivity._edgebreaker_offset_kernels", "_derive_offsets")

__all__ = ["DecodedConnectivity", "traverse"]


@dataclass(frozen=True, eq=False)
class DecodedConnectivity:
    """What :func:`decode_connectivity` rebuilds.

    Attributes
    ----------
    n_decoded : int
        ``V'``: traversal vertices (dummies and split copies included, in order of creation),
        then the isolated vertices.
    is_dummy : (V',) bool
    traversal_faces : (T', 3) int64
        Manifold part in decoded ids, consistently oriented, in traversal order; each row is
        ``(tip, left, right)`` of its triangle (a component's first triangle: its 3 new vertices).
    prediction_triples : (V', 3) int64
        ``(a, b, o)`` per decoded vertex: gate ends and the vertex across the gate (-1 where
        missing or a dummy); see ``docs/format/connectivity.md``.
    flips : (T',) bool
        Input orientation of each traversal face was reversed.
    extra_faces : (n_extra, 3) int64
        Faces kept out of the manifold part, in their input orientation, in decoded ids.
    n_faces : int
        ``T``, faces of the input (``T' + n_extra``).
    n_components : int
    n_isolated : int
    """

    n_decoded: int
    is_dummy: np.ndarray
    traversal_faces: np.ndarray
    prediction_triples: np.ndarray
    flips: np.ndarray
    extra_faces: np.ndarray
    n_faces: int
    n_components: int
    n_isolated: int


# ----------------------------------------------------------------------------- validation
def _check_faces(faces, n_vertices) -> tuple[np.ndarray, int]:
    f = np.asarray(faces)
    if f.ndim != 2 or f.shape[1] != 3 or f.dtype.kind not in "iu":
        raise ValueError(f"faces must be a (T, 3) integer array, got {f.dtype} of shape {f.shape}")
    if isinstance(n_vertices, (bool, np.bool_)) or not isinstance(n_vertices, (int, np.integer)):
        raise ValueError(f"n_vertices must be an int, got {type(n_vertices).__name__}")
    n_vertices = int(n_vertices)
    if n_vertices < 0 or n_vertices >= 2**31:
        raise InputError(f"n_vertices must be in [0, 2**31), got {n_vertices}")
    if 12 * f.shape[0] >= 2**31:
        # The traversal's corner tables are int32: 3 corners per face and per boundary-fan face.
        raise InputError(f"{f.shape[0]} faces: at most {(2**31 - 1) // 12} are supported")
    f = np.ascontiguousarray(f, dtype=np.int64)
    if f.size and (int(f.min()) < 0 or int(f.max()) >= n_vertices):
        raise InputError(
            f"faces (shape {f.shape}) must index vertices in [0, {n_vertices}), got values in "
            f"[{int(f.min())}, {int(f.max())}]"
        )
    return f, n_vertices


# ----------------------------------------------------------------------------- ints layout
def _side_int_layout(ops: np.ndarray):
    """Positions and contexts of the side ints: one per X, two per M, in op order."""
    is_x = ops == OP_X
    is_m = ops == OP_M
    per = is_x.astype(np.int64) + 2 * is_m
    start = np.cumsum(per) - per
    n = int(per.sum())
    ctx = np.empty(n, dtype=np.int32)
    ctx[start[is_x]] = INT_CTX_SPLIT
    ctx[start[is_m]] = INT_CTX_STACK
    ctx[start[is_m] + 1] = INT_CTX_OFFSET
    return is_x, is_m, start, ctx


@dataclass(frozen=True, eq=False)
class _Traversal:
    """The encoder's EdgeBreaker traversal before any entropy coding."""

    decoded: DecodedConnectivity
    decoded_to_original: np.ndarray
    ops: np.ndarray
    side: np.ndarray
    int_ctx: np.ndarray
    n_dummies: int
    n_split_copies: int


def _traverse(f: np.ndarray, n_vertices: int) -> _Traversal:
    """Traversal of validated faces ``f``: the CLERS symbols, side ints and decoded view."""
    t_all = f.shape[0]
    mf = build_closed_manifold(f)
    n_faces_c = mf.cv.size // 3
    n_vert_c = mf.vdummy.size
    # int32 outputs (ids, corners and offsets are below 2**31): less memory at the peak.
    ops = np.empty(n_faces_c, dtype=np.uint8)
    op_a = np.empty(n_faces_c, dtype=np.int32)
    op_b = np.empty(n_faces_c, dtype=np.int32)
    tri_corner = np.empty(n_faces_c, dtype=np.int32)
    tri = np.empty((n_faces_c, 3), dtype=np.int32)
    dec_vertex = np.empty(n_vert_c, dtype=np.int32)
    triples = np.empty((n_vert_c, 3), dtype=np.int32)
    st, n_ops, n_tri, n_dec, n_comp = _eb_encode(
        mf.cv, mf.co, mf.n_real, mf.vdummy, ops, op_a, op_b, tri_corner, tri, dec_vertex, triples
    )
    if st != ST_OK or n_tri != n_faces_c or n_dec != n_vert_c:  # pragma: no cover - a bug
        raise AssertionError(f"internal error in the EdgeBreaker encoder (status {st})")
    # The corner tables are used up: release them (peak memory is per face).
    n_real, flip, split_orig, extra_idx, vdummy = mf.n_real, mf.flip, mf.split_orig, mf.extra_idx, mf.vdummy
    del mf
    ops = ops[:n_ops]
    op_a = op_a[:n_ops]
    op_b = op_b[:n_ops]

    # Splits whose offset the decoder would derive wrongly (around handles and merges) become X.
    is_m = ops == OP_M
    m_ints = np.stack([op_a[is_m], op_b[is_m]], axis=1).ravel().astype(np.int64)
    derived = np.empty(n_ops, dtype=np.int64)
    st = _derive_offsets(ops, m_ints, derived)
    if st != ST_OK:  # pragma: no cover - a bug
        raise AssertionError(f"internal error deriving split offsets (status {st})")
    ops[(ops == OP_S) & (derived != op_a)] = OP_X
    is_x, is_m, start, int_ctx = _side_int_layout(ops)
    side = np.empty(int_ctx.size, dtype=np.int64)
    side[start[is_x]] = op_a[is_x]
    side[start[is_m]] = op_a[is_m]
    side[start[is_m] + 1] = op_b[is_m]
    del op_a, op_b, derived

    # Decoded ids and the decoded view the decoder will rebuild.
    vdummy = vdummy.astype(bool)
    face_of = tri_corner // 3
    del tri_corner
    real = face_of < n_real
    traversal_faces = tri[real].astype(np.int64)
    del tri
    flips = flip[face_of[real]].astype(bool)
    del face_of, real

    referenced = np.zeros(n_vertices, dtype=bool)
    referenced[split_orig] = True
    isolated = np.flatnonzero(~referenced)
    is_dummy_dec = vdummy[dec_vertex]
    d2o_trav = np.full(n_vert_c, -1, dtype=np.int64)
    d2o_trav[~is_dummy_dec] = split_orig[dec_vertex[~is_dummy_dec]]
    d2o = np.concatenate([d2o_trav, isolated])
    n_dec_all = d2o.size
    # Extra faces name their vertices by one decoded copy each (any copy restores the same id).
    if extra_idx.size:
        copy_of = np.full(n_vertices, -1, dtype=np.int64)
        real_ids = np.flatnonzero(d2o >= 0)
        copy_of[d2o[real_ids]] = real_ids
        extra = copy_of[f[extra_idx]]
    else:
        extra = np.zeros((0, 3), dtype=np.int64)

    decoded = DecodedConnectivity(
        n_decoded=n_dec_all,
        is_dummy=np.concatenate([is_dummy_dec, np.zeros(isolated.size, dtype=bool)]),
        traversal_faces=traversal_faces,
        prediction_triples=np.concatenate(
            [triples, np.full((isolated.size, 3), -1, dtype=np.int64)]
        ),
        flips=flips,
        extra_faces=extra,
        n_faces=t_all,
        n_components=int(n_comp),
        n_isolated=int(isolated.size),
    )
    return _Traversal(decoded, d2o, ops, side, int_ctx, int(vdummy.sum()),
                      int(split_orig.size - np.count_nonzero(referenced)))


def traverse(faces, n_vertices) -> tuple[DecodedConnectivity, np.ndarray]:
    """What :func:`encode_connectivity` gives the decoder, without coding the streams: the
    decoded view and ``decoded_to_original``. The patches of format version 5 take their coding
    order from it on both sides (the same faces always give the same traversal), so the traversal
    is part of that format: changing it is a new format version (the golden fixtures with
    several patches fail first).

    Parameters and errors: as :func:`encode_connectivity`.
    """
    f, n_vertices = _check_faces(faces, n_vertices)
    t = _traverse(f, n_vertices)
    return t.decoded, t.decoded_to_original
