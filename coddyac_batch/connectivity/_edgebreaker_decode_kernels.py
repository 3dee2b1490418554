"""numba kernel of the EdgeBreaker decoder (private; public wrappers in ``codec.py``): the
traversed triangles rebuilt from the CLERS string. The gate, tip and active loops it keeps are
the encoder's (``_edgebreaker_encode_kernels.py``); the split offsets it reads are derived by
``_edgebreaker_offset_kernels.py``. The kernel never raises: it returns a status code from
``_constants``. It releases the GIL (``nogil=True``), so that worker threads decode several
patches at once.
"""

import numpy as np
from numba import njit

from coddyac_batch.connectivity._constants import (
    OP_C,
    OP_D,
    OP_E,
    OP_L,
    OP_M,
    OP_R,
    OP_S,
    OP_X,
    ST_BAD_OFFSET,
    ST_BAD_OP,
    ST_CAPACITY,
    ST_INTS_COUNT,
    ST_OK,
    ST_OPS_LONG,
    ST_OPS_SHORT,
)


@njit(cache=True, nogil=True)
def _eb_decode(ops, derived, ints, n_comp, faces, triples, is_dummy):
    """Rebuild the traversed triangles from the CLERS string (forward, with active loops).

    Parameters
    ----------
    ops : (n,) uint8
        CLERS string.
    derived : (n,) int64
        Output of :func:`_derive_offsets` (used at S).
    ints : (m,) int64
        Side ints (X: offset; M: stack position from the top, offset).
    n_comp : int
        Number of components.
    faces : (n + n_comp, 3) int64, out
        Decoded triangles ``(tip, left, right)`` in traversal order.
    triples : (V, 3) int64, out
        Prediction triples (V = 3 n_comp + #C + #D).
    is_dummy : (V,) uint8, out

    Returns
    -------
    (status, n_tri, n_dec)
    """
    n = ops.size
    cap = 3 * n_comp + n + 1
    occ_v = np.empty(cap, np.int64)
    occ_next = np.empty(cap, np.int64)
    occ_prev = np.empty(cap, np.int64)
    occ_opp = np.empty(cap, np.int64)
    st_g = np.empty(n + 1, np.int64)
    st_len = np.empty(n + 1, np.int64)
    st_alive = np.empty(n + 1, np.uint8)
    n_vcap = is_dummy.size
    n_occ = 0
    n_tri = 0
    n_dec = 0
    sp = 0
    i = 0
    ii = 0
    for _comp in range(n_comp):
        if n_dec + 3 > n_vcap or n_tri >= faces.shape[0]:
            return ST_CAPACITY, n_tri, n_dec
        v0 = n_dec
        for j in range(3):
            is_dummy[n_dec + j] = 0
            triples[n_dec + j, 0] = -1
            triples[n_dec + j, 1] = -1
            triples[n_dec + j, 2] = -1
        triples[v0 + 1, 0] = v0
        triples[v0 + 2, 0] = v0
        triples[v0 + 2, 1] = v0 + 1
        n_dec += 3
        faces[n_tri, 0] = v0
        faces[n_tri, 1] = v0 + 1
        faces[n_tri, 2] = v0 + 2
        n_tri += 1
        o0 = n_occ
        o1 = n_occ + 1
        o2 = n_occ + 2
        n_occ += 3
        occ_v[o0] = v0
        occ_v[o1] = v0 + 1
        occ_v[o2] = v0 + 2
        occ_next[o0] = o2
        occ_next[o2] = o1
        occ_next[o1] = o0
        occ_prev[o2] = o0
        occ_prev[o1] = o2
        occ_prev[o0] = o1
        occ_opp[o0] = v0 + 1
        occ_opp[o2] = v0
        occ_opp[o1] = v0 + 2
        g = o1
        length = 3
        while True:
            if i >= n:
                return ST_OPS_SHORT, n_tri, n_dec
            op = ops[i]
            i += 1
            if n_tri >= faces.shape[0] or n_occ >= cap:
                return ST_CAPACITY, n_tri, n_dec
            r_occ = occ_next[g]
            lv = occ_v[g]
            rv = occ_v[r_occ]
            if op == OP_C or op == OP_D:
                # C / D: new tip t between left and right; continue through (t, right)
                if n_dec >= n_vcap:
                    return ST_CAPACITY, n_tri, n_dec
                nv = n_dec
                n_dec += 1
                if op == OP_D:
                    is_dummy[nv] = 1
                    triples[nv, 0] = -1
                    triples[nv, 1] = -1
                    triples[nv, 2] = -1
                else:
                    is_dummy[nv] = 0
                    o = occ_opp[g]
                    triples[nv, 0] = -1 if is_dummy[lv] else lv
                    triples[nv, 1] = -1 if is_dummy[rv] else rv
                    triples[nv, 2] = -1 if is_dummy[o] else o
                faces[n_tri, 0] = nv
                faces[n_tri, 1] = lv
                faces[n_tri, 2] = rv
                n_tri += 1
                x = n_occ
                n_occ += 1
                occ_v[x] = nv
                occ_next[g] = x
                occ_prev[x] = g
                occ_next[x] = r_occ
                occ_prev[r_occ] = x
                occ_opp[x] = lv
                occ_opp[g] = rv
                g = x
                length += 1
            elif op == OP_R:
                # R: tip = next(right), glued along the right edge; right leaves the loop
                if length < 3:
                    return ST_BAD_OP, n_tri, n_dec
                t_occ = occ_next[r_occ]
                faces[n_tri, 0] = occ_v[t_occ]
                faces[n_tri, 1] = lv
                faces[n_tri, 2] = rv
                n_tri += 1
                occ_next[g] = t_occ
                occ_prev[t_occ] = g
                occ_opp[g] = rv
                length -= 1
            elif op == OP_L:
                # L: tip = prev(left), glued along the left edge; left leaves the loop
                if length < 3:
                    return ST_BAD_OP, n_tri, n_dec
                t_occ = occ_prev[g]
                faces[n_tri, 0] = occ_v[t_occ]
                faces[n_tri, 1] = lv
                faces[n_tri, 2] = rv
                n_tri += 1
                occ_next[t_occ] = r_occ
                occ_prev[r_occ] = t_occ
                occ_opp[t_occ] = lv
                g = t_occ
                length -= 1
            elif op == OP_E:
                # E: the loop (left, right, tip) is the triangle itself: it closes
                if length != 3:
                    return ST_BAD_OP, n_tri, n_dec
                t_occ = occ_next[r_occ]
                faces[n_tri, 0] = occ_v[t_occ]
                faces[n_tri, 1] = lv
                faces[n_tri, 2] = rv
                n_tri += 1
                found = False
                while sp > 0:
                    sp -= 1
                    if st_alive[sp]:
                        g = st_g[sp]
                        length = st_len[sp]
                        found = True
                        break
                if not found:
                    break
            elif op == OP_S or op == OP_X or op == OP_M:
                # S / X: tip k occurrences after right on this loop; M: on a pending loop.
                #    ... -> tip -> ...       split: tip -> right -> ... (current)
                #          /  \                    left -> tip' -> ... (pushed)
                #    left +----+ right       merge: the two loops become one
                split = op != OP_M
                if split:
                    if op == OP_S:
                        kk = derived[i - 1]
                    else:
                        if ii >= ints.size:
                            return ST_INTS_COUNT, n_tri, n_dec
                        kk = ints[ii]
                        ii += 1
                    if kk < 1 or kk > length - 2:
                        return ST_BAD_OFFSET, n_tri, n_dec
                    if kk <= length - 1 - kk:
                        t_occ = r_occ
                        for _ in range(kk):
                            t_occ = occ_next[t_occ]
                    else:
                        t_occ = g
                        for _ in range(length - 1 - kk):
                            t_occ = occ_prev[t_occ]
                    len2 = length - kk
                    length = kk + 1
                else:
                    if ii + 1 >= ints.size:
                        return ST_INTS_COUNT, n_tri, n_dec
                    s = ints[ii]
                    off = ints[ii + 1]
                    ii += 2
                    if s < 0 or s >= sp:
                        return ST_BAD_OFFSET, n_tri, n_dec
                    pos = sp - 1 - s
                    if st_alive[pos] == 0:
                        return ST_BAD_OFFSET, n_tri, n_dec
                    m_len = st_len[pos]
                    if off < 0 or off >= m_len:
                        return ST_BAD_OFFSET, n_tri, n_dec
                    t_occ = st_g[pos]
                    if off <= m_len - off:
                        for _ in range(off):
                            t_occ = occ_next[t_occ]
                    else:
                        for _ in range(m_len - off):
                            t_occ = occ_prev[t_occ]
                    st_alive[pos] = 0
                    length = length + m_len + 1
                    len2 = 0
                tip = occ_v[t_occ]
                faces[n_tri, 0] = tip
                faces[n_tri, 1] = lv
                faces[n_tri, 2] = rv
                n_tri += 1
                x = n_occ
                n_occ += 1
                occ_v[x] = tip
                old_next = occ_next[t_occ]
                old_opp = occ_opp[t_occ]
                occ_next[t_occ] = r_occ
                occ_prev[r_occ] = t_occ
                occ_opp[t_occ] = lv
                occ_next[g] = x
                occ_prev[x] = g
                occ_next[x] = old_next
                occ_prev[old_next] = x
                occ_opp[x] = old_opp
                occ_opp[g] = rv
                if split:
                    st_g[sp] = g
                    st_len[sp] = len2
                    st_alive[sp] = 1
                    sp += 1
                g = t_occ
            else:
                return ST_BAD_OP, n_tri, n_dec
    if i != n:
        return ST_OPS_LONG, n_tri, n_dec
    if ii != ints.size:
        return ST_INTS_COUNT, n_tri, n_dec
    return ST_OK, n_tri, n_dec
