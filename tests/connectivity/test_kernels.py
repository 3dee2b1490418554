"""numba kernels against their slow pure-Python twins (``_reference.py``)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from coddyac_batch.connectivity import _manifold_kernels as MF
from coddyac_batch.connectivity import _order_kernels as OK
from coddyac_batch.connectivity._constants import N_OPS, OP_M, OP_S, OP_X, ST_OK
from coddyac_batch.connectivity._edgebreaker_decode_kernels import _eb_decode
from coddyac_batch.connectivity._edgebreaker_encode_kernels import _eb_encode
from coddyac_batch.connectivity._edgebreaker_offset_kernels import _derive_offsets
from coddyac_batch.connectivity._manifold import (
    build_closed_manifold,
    split_extra_faces,
)
from coddyac_batch.connectivity.traversal import _side_int_layout
from coddyac_batch.testing import strategies as ms
from tests.naive import connectivity as R


def _kernel_encode(mf):
    nf = mf.cv.size // 3
    nv = mf.vdummy.size
    ops = np.empty(nf, np.uint8)
    a = np.empty(nf, np.int64)
    b = np.empty(nf, np.int64)
    tc = np.empty(nf, np.int64)
    faces = np.empty((nf, 3), np.int64)
    dv = np.empty(nv, np.int64)
    tr = np.empty((nv, 3), np.int64)
    st_, n_ops, n_tri, n_dec, n_comp = _eb_encode(mf.cv, mf.co, mf.n_real, mf.vdummy,
                                                     ops, a, b, tc, faces, dv, tr)
    assert st_ == ST_OK and n_tri == nf and n_dec == nv
    dec_of = np.empty(nv, np.int64)
    dec_of[dv] = np.arange(nv)
    cn = np.where(tc % 3 == 2, tc - 2, tc + 1)
    cp = np.where(tc % 3 == 0, tc + 2, tc - 1)
    np.testing.assert_array_equal(faces, dec_of[np.stack([mf.cv[tc], mf.cv[cn], mf.cv[cp]], 1)])
    return ops[:n_ops], a[:n_ops], b[:n_ops], tc, dv, tr, n_comp


@given(ms.meshes(max_components=3))
def test_orient_bfs_matches_reference(mesh):
    f, n = mesh
    keep, _ = split_extra_faces(f, max(n, 1))
    fm = np.ascontiguousarray(f[keep])
    mate = np.empty(3 * fm.shape[0], np.int64)
    same = np.empty(3 * fm.shape[0], np.uint8)
    MF._pair_edges(fm, max(n, 1), mate, same)
    flip = np.empty(fm.shape[0], np.uint8)
    comp = np.empty(fm.shape[0], np.int64)
    n_comp = MF._orient_bfs(mate, same, flip, comp)
    rflip, rcomp, rn = R.orient_bfs_ref(mate, same)
    assert n_comp == rn
    np.testing.assert_array_equal(flip, rflip)
    np.testing.assert_array_equal(comp, rcomp)


@settings(max_examples=100)
@given(ms.meshes(max_components=3))
def test_encoder_and_decoder_match_reference(mesh):
    mf = build_closed_manifold(mesh[0])
    ops, a, b, tc, dv, tr, n_comp = _kernel_encode(mf)
    rops, ra, rb, rtc, rdv, rtr, rn = R.eb_encode_ref(mf.cv, mf.co, mf.n_real, mf.vdummy)
    assert n_comp == rn
    np.testing.assert_array_equal(ops, rops)  # same CLERS string
    np.testing.assert_array_equal(a, ra)
    np.testing.assert_array_equal(b, rb)
    np.testing.assert_array_equal(tc, rtc)
    np.testing.assert_array_equal(dv, rdv)
    np.testing.assert_array_equal(tr, np.array(rtr, np.int64).reshape(-1, 3))

    # Derived offsets, then the decoder, on the final symbol string.
    m = ops == OP_M
    derived = np.empty(ops.size, np.int64)
    m_ints = np.stack([a[m], b[m]], 1).ravel()
    assert _derive_offsets(ops, m_ints, derived) == ST_OK
    st_r, rder = R.derive_offsets_ref(ops, m_ints)
    assert st_r == ST_OK
    np.testing.assert_array_equal(derived, rder)
    ops = ops.copy()
    ops[(ops == OP_S) & (derived != a)] = OP_X
    is_x, is_m, start, ctx = _side_int_layout(ops)
    side = np.empty(ctx.size, np.int64)
    side[start[is_x]] = a[is_x]
    side[start[is_m]] = a[is_m]
    side[start[is_m] + 1] = b[is_m]
    derived2 = np.empty(ops.size, np.int64)
    assert _derive_offsets(ops, side, derived2) == ST_OK
    np.testing.assert_array_equal(derived2, derived)  # choosing X changes no derived value
    faces = np.empty((ops.size + n_comp, 3), np.int64)
    dtr = np.empty((tr.shape[0], 3), np.int64)
    dd = np.empty(tr.shape[0], np.uint8)
    st_, n_tri, n_dec = _eb_decode(ops, derived, side, n_comp, faces, dtr, dd)
    assert st_ == ST_OK
    st_r, rf, rt, rd = R.eb_decode_ref(ops, derived, side, n_comp)
    assert st_r == ST_OK
    np.testing.assert_array_equal(faces, np.array(rf, np.int64).reshape(-1, 3))
    np.testing.assert_array_equal(dtr, np.array(rt, np.int64).reshape(-1, 3))
    np.testing.assert_array_equal(dd.astype(bool), rd)
    np.testing.assert_array_equal(dtr, tr)  # the decoder rebuilds the encoder's triples


@settings(max_examples=200)
@given(st.lists(st.integers(0, N_OPS + 1), max_size=60), st.lists(st.integers(-3, 12),
                                                                    max_size=12),
       st.integers(1, 3))
def test_kernels_on_garbage_match_reference(ops, ints, n_comp):
    ops = np.array(ops, np.uint8)
    ints = np.array(ints, np.int64)
    derived = np.empty(ops.size, np.int64)
    st_k = _derive_offsets(ops, ints, derived)
    st_r, rder = R.derive_offsets_ref(ops, ints)
    assert st_k == st_r
    if st_k != ST_OK:
        return
    np.testing.assert_array_equal(derived, rder)
    nv = 3 * n_comp + ops.size
    faces = np.empty((ops.size + n_comp, 3), np.int64)
    tr = np.empty((nv, 3), np.int64)
    dd = np.empty(nv, np.uint8)
    st_k, n_tri, n_dec = _eb_decode(ops, derived, ints, n_comp, faces, tr, dd)
    st_r, rf, rt, rd = R.eb_decode_ref(ops, derived, ints, n_comp)
    assert st_k == st_r
    if st_k == ST_OK:
        np.testing.assert_array_equal(faces[:n_tri], np.array(rf, np.int64).reshape(-1, 3))
        np.testing.assert_array_equal(tr[:n_dec], np.array(rt, np.int64).reshape(-1, 3))


@given(st.integers(0, 2), st.lists(st.integers(-50, 50), max_size=40), st.data())
def test_order_undelta_matches_reference(mode, delta, data):
    delta = np.array(delta, np.int64)
    choice = np.array(data.draw(st.lists(st.integers(0, 1), min_size=delta.size,
                                         max_size=delta.size)), np.uint8)
    out = np.empty(delta.size, np.int64)
    OK._order_undelta(mode, delta, choice, out)
    np.testing.assert_array_equal(out, R.order_undelta_ref(mode, delta, choice))


@given(ms.meshes(max_components=3))
def test_face_and_edge_grouping_match_reference(mesh):
    f, n = mesh
    extra = np.empty(f.shape[0], np.uint8)
    MF._extra_face_mask(f, max(n, 1), extra)
    np.testing.assert_array_equal(extra, R.extra_face_mask_ref(f))
    fm = np.ascontiguousarray(f[extra == 0])
    mate = np.empty(3 * fm.shape[0], np.int64)
    same = np.empty(3 * fm.shape[0], np.uint8)
    MF._pair_edges(fm, max(n, 1), mate, same)
    rmate, rsame = R.pair_edges_ref(fm)
    np.testing.assert_array_equal(mate, rmate)
    np.testing.assert_array_equal(same, rsame)
    flip = np.random.default_rng(0).integers(0, 2, fm.shape[0]).astype(np.uint8)
    co = np.empty(mate.size, np.int64)
    MF._glue(mate, same, flip, co)
    np.testing.assert_array_equal(co, R.glue_ref(fm, flip))


def test_grouping_with_large_buckets():
    # A vertex shared by 100 faces (a fan/cone), and 100 copies of one face.
    n = 102
    fan = np.stack([np.zeros(100, np.int64), np.arange(1, 101), np.arange(2, 102)], 1)
    f = np.concatenate([fan, np.tile([[5, 7, 9]], (100, 1)), fan[::-1, ::-1]])
    extra = np.empty(f.shape[0], np.uint8)
    MF._extra_face_mask(f, n, extra)
    np.testing.assert_array_equal(extra, R.extra_face_mask_ref(f))
    mate = np.empty(3 * f.shape[0], np.int64)
    same = np.empty(3 * f.shape[0], np.uint8)
    fm = np.ascontiguousarray(f[:100])
    MF._pair_edges(fm, n, mate[:300], same[:300])
    rmate, rsame = R.pair_edges_ref(fm)
    np.testing.assert_array_equal(mate[:300], rmate)
    np.testing.assert_array_equal(same[:300], rsame)


@given(ms.meshes(max_components=3))
def test_fan_labels_match_reference(mesh):
    mf = build_closed_manifold(mesh[0])
    co = mf.co[: 3 * mf.n_real].copy()
    co[co >= 3 * mf.n_real] = -1  # the cut mesh, before its boundaries were closed
    labels = np.empty(co.size, np.int64)
    n = MF._fan_labels(co, labels)
    rn, rlabels = R.fan_labels_ref(co)
    assert n == rn
    np.testing.assert_array_equal(labels, rlabels)
    np.testing.assert_array_equal(labels, mf.cv[: 3 * mf.n_real])
