"""numba kernels of the EdgeBreaker coder (private; public wrappers in ``codec.py``): the
encoder's traversal, the offsets of the CLERS string and the decoder. The corner table's
conventions are in ``_corner_kernels.py``.

EdgeBreaker (Rossignac's corner-table form, right-first, explicit stack).  A triangle is entered
through a *gate* edge; ``c`` is the corner facing the gate, its vertex the *tip*::

                 tip = cv[c]
                   /\\
         left     /  \\     right
         edge    /    \\    edge          left  = cv[nx(c)]   left triangle:  co[pv(c)]
                /      \\                 right = cv[pv(c)]   right triangle: co[nx(c)]
          left +--------+ right
                  gate

Both coders keep the boundary of the decoded region as *active loops*: cyclic doubly linked
lists of vertex occurrences (a vertex can occur on several loops, or twice on one).  Occurrence
``u`` stands for the loop edge ``u -> next(u)``; the triangle still to be decoded beyond that
edge holds the half-edge ``u -> next(u)``, so the gate is ``(left, right) = (u, next(u))``.
The kernels never raise: they return a status code from ``_constants``. They release the GIL
(``nogil=True``), so that worker threads code several patches at once.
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
    ST_INTERNAL,
    ST_INTS_COUNT,
    ST_OK,
    ST_OPS_LONG,
    ST_OPS_SHORT,
)
from coddyac_batch.connectivity._corner_kernels import _nx, _pv


# ----------------------------------------------------------------------------- offsets
@njit(cache=True, nogil=True)
def _op_delta(op):
    # Change of the total number of loop edges caused by one op.
    if op == OP_L or op == OP_R:
        return -1
    if op == OP_E:
        return -3
    return 1


@njit(cache=True, nogil=True)
def _derive_offsets(ops, ints, derived):
    """Split offsets implied by the CLERS string itself (Rossignac's observation).

    The right branch of a split processes a loop of ``n`` edges; over that branch
    C, D, S, X and M add one edge each, L and R remove one and E removes three, so
    ``n = -(sum of the changes)``, and the tip sits ``n - 1`` occurrences after the gate's right
    end.  The branch ends with the E after which the decoder pops that split's pending loop,
    so one pass with the decoder's stack (M kills an entry in place, pops skip killed entries)
    finds every branch end.

    Parameters
    ----------
    ops : (n,) uint8
        CLERS string (S and X are treated alike, so choosing X never changes a derived value).
    ints : (m,) int64
        Side ints in op order: one per X, two per M (stack position from the top, offset).
    derived : (n,) int64, out
        The derived offset at each S or X whose branch ends, else -1.

    Returns
    -------
    int
        ST_OK, or a status code when the string or the M operands are inconsistent.
    """
    n = ops.size
    st_op = np.empty(n + 1, np.int64)
    st_sum = np.empty(n + 1, np.int64)
    st_alive = np.empty(n + 1, np.uint8)
    sp = 0
    total = 0
    ii = 0
    for i in range(n):
        derived[i] = -1
    for i in range(n):
        op = ops[i]
        if op > OP_M:
            return ST_BAD_OP
        total += _op_delta(op)
        if op == OP_S or op == OP_X:
            if op == OP_X:
                ii += 1
            st_op[sp] = i
            st_sum[sp] = total
            st_alive[sp] = 1
            sp += 1
        elif op == OP_M:
            if ii + 1 >= ints.size:
                return ST_INTS_COUNT
            s = ints[ii]
            ii += 2
            if s < 0 or s >= sp:
                return ST_BAD_OFFSET
            pos = sp - 1 - s
            if st_alive[pos] == 0:
                return ST_BAD_OFFSET
            st_alive[pos] = 0
        elif op == OP_E:
            while sp > 0:
                sp -= 1
                if st_alive[sp]:
                    derived[st_op[sp]] = -(total - st_sum[sp]) - 1
                    break
    if ii > ints.size:
        return ST_INTS_COUNT
    return ST_OK


# ----------------------------------------------------------------------------- encoder
@njit(cache=True, nogil=True)
def _eb_encode(cv, co, n_real, vdummy, ops, op_a, op_b, tri_corner, faces, dec_vertex, triples):
    """EdgeBreaker traversal of a closed oriented manifold corner table.

    Parameters
    ----------
    cv, co : (3F,) int32 or int64
        Corner table (module docstring); faces ``0 .. n_real-1`` are real, the rest dummy fans.
    n_real : int
        Components start at the lowest-index real face not yet visited.
    vdummy : (V,) uint8
        1 for dummy vertices.
    ops : (F,) uint8, out
        C, L, E, R, D, S or M per traversed triangle except each component's first (no X: the
        wrapper turns S into X where the derived offset is wrong).
    op_a, op_b : (F,) int32 or int64, out
        S: true tip offset ``k`` (tip is ``k`` occurrences after the gate's right end);
        M: stack position from the top, and offset of the tip from that loop's gate.
    tri_corner : (F,) int32 or int64, out
        Traversal order of the triangles: the corner facing the gate (for a component's first
        triangle its corner 0), so the decoded face is ``(cv[c], cv[nx(c)], cv[pv(c)])``.
    faces : (F, 3) int32 or int64, out
        Those faces in decoded ids, as the decoder rebuilds them.
    dec_vertex : (V,) int32 or int64, out
        Vertex of each decoded id, in order of creation.
    triples : (V, 3) int32 or int64, out
        Prediction triples in decoded ids (-1 for missing or dummy entries).

    Returns
    -------
    (status, n_ops, n_tri, n_dec, n_comp)
    """
    n_faces = cv.size // 3
    n_vert = vdummy.size
    vis_t = np.zeros(n_faces, np.uint8)
    # int32 work arrays (every id and corner is below 2**31): a large mesh's peak is here.
    dec = np.full(n_vert, -1, np.int32)
    cap = 3 * n_faces + 3
    occ_v = np.empty(cap, np.int32)
    occ_next = np.empty(cap, np.int32)
    occ_prev = np.empty(cap, np.int32)
    occ_loop = np.empty(cap, np.int32)
    occ_corner = np.empty(cap, np.int32)
    corner_occ = np.full(3 * n_faces, -1, np.int32)
    st_g = np.empty(n_faces + 1, np.int32)
    st_len = np.empty(n_faces + 1, np.int32)
    st_loop = np.empty(n_faces + 1, np.int32)
    st_alive = np.empty(n_faces + 1, np.uint8)
    loop_pos = np.empty(cap, np.int32)
    n_occ = 0
    n_loops = 0
    n_ops = 0
    n_tri = 0
    n_dec = 0
    n_comp = 0
    sp = 0
    for f0 in range(n_real):
        if vis_t[f0]:
            continue
        n_comp += 1
        c0 = 3 * f0
        vis_t[f0] = 1
        tri_corner[n_tri] = c0
        n_tri += 1
        for j in range(3):
            v = cv[c0 + j]
            if dec[v] >= 0 or vdummy[v]:
                return ST_INTERNAL, n_ops, n_tri, n_dec, n_comp
            dec[v] = n_dec
            dec_vertex[n_dec] = v
            triples[n_dec, 0] = -1
            triples[n_dec, 1] = -1
            triples[n_dec, 2] = -1
            if j >= 1:
                triples[n_dec, 0] = n_dec - j
            if j == 2:
                triples[n_dec, 1] = n_dec - 1
            n_dec += 1
        # Initial loop v0 -> v2 -> v1: the undecoded sides of the first triangle's edges.
        o0 = n_occ
        o1 = n_occ + 1
        o2 = n_occ + 2
        n_occ += 3
        occ_v[o0] = cv[c0]
        occ_v[o1] = cv[c0 + 1]
        occ_v[o2] = cv[c0 + 2]
        occ_next[o0] = o2
        occ_next[o2] = o1
        occ_next[o1] = o0
        occ_prev[o2] = o0
        occ_prev[o1] = o2
        occ_prev[o0] = o1
        occ_corner[o0] = co[c0 + 1]
        occ_corner[o2] = co[c0]
        occ_corner[o1] = co[c0 + 2]
        for o in range(o0, o0 + 3):
            corner_occ[occ_corner[o]] = o
            occ_loop[o] = n_loops
        cur_loop = n_loops
        n_loops += 1
        g = o1
        length = 3
        while True:
            c = occ_corner[g]
            t = c // 3
            if vis_t[t] or n_ops >= ops.size:
                return ST_INTERNAL, n_ops, n_tri, n_dec, n_comp
            vis_t[t] = 1
            op_a[n_ops] = 0
            op_b[n_ops] = 0
            cn = _nx(c)
            cp = _pv(c)
            r_occ = occ_next[g]
            if cv[cn] != occ_v[g] or cv[cp] != occ_v[r_occ]:
                return ST_INTERNAL, n_ops, n_tri, n_dec, n_comp
            tri_corner[n_tri] = c
            n_tri += 1
            tip = cv[c]
            if dec[tip] < 0:
                # C (or D):             tip (new)
                #                        /\
                #   loop ... -> left -> tip -> right -> ...   continue right: gate (tip, right)
                dec[tip] = n_dec
                dec_vertex[n_dec] = tip
                if vdummy[tip]:
                    ops[n_ops] = OP_D
                    triples[n_dec, 0] = -1
                    triples[n_dec, 1] = -1
                    triples[n_dec, 2] = -1
                else:
                    ops[n_ops] = OP_C
                    a = cv[cn]
                    b = cv[cp]
                    o = cv[co[c]]
                    triples[n_dec, 0] = -1 if vdummy[a] else dec[a]
                    triples[n_dec, 1] = -1 if vdummy[b] else dec[b]
                    triples[n_dec, 2] = -1 if vdummy[o] else dec[o]
                n_dec += 1
                x = n_occ
                n_occ += 1
                occ_v[x] = tip
                occ_loop[x] = cur_loop
                occ_next[g] = x
                occ_prev[x] = g
                occ_next[x] = r_occ
                occ_prev[r_occ] = x
                occ_corner[g] = co[cp]
                corner_occ[co[cp]] = g
                occ_corner[x] = co[cn]
                corner_occ[co[cn]] = x
                g = x
                length += 1
                n_ops += 1
                continue
            r_vis = vis_t[co[cn] // 3]
            l_vis = vis_t[co[cp] // 3]
            if r_vis and l_vis:
                # E:      tip            the loop is the triangle itself: it closes;
                #         /##\           pop the next pending loop.
                #   left +----+ right
                if length != 3:
                    return ST_INTERNAL, n_ops, n_tri, n_dec, n_comp
                ops[n_ops] = OP_E
                n_ops += 1
                found = False
                while sp > 0:
                    sp -= 1
                    if st_alive[sp]:
                        g = st_g[sp]
                        length = st_len[sp]
                        cur_loop = st_loop[sp]
                        found = True
                        break
                if not found:
                    break
                continue
            if r_vis:
                # R:      tip = next(right)     right edge already decoded: glue it;
                #         /  \##                right drops out of the loop,
                #   left +----+ right           continue left: gate (left, tip)
                t_occ = occ_next[r_occ]
                if occ_v[t_occ] != tip:
                    return ST_INTERNAL, n_ops, n_tri, n_dec, n_comp
                ops[n_ops] = OP_R
                occ_next[g] = t_occ
                occ_prev[t_occ] = g
                occ_corner[g] = co[cp]
                corner_occ[co[cp]] = g
                length -= 1
                n_ops += 1
                continue
            if l_vis:
                # L:  prev(left) = tip          left edge already decoded: glue it;
                #              ##/  \           left drops out of the loop,
                #          left +----+ right    continue right: gate (tip, right)
                t_occ = occ_prev[g]
                if occ_v[t_occ] != tip:
                    return ST_INTERNAL, n_ops, n_tri, n_dec, n_comp
                ops[n_ops] = OP_L
                occ_next[t_occ] = r_occ
                occ_prev[r_occ] = t_occ
                occ_corner[t_occ] = co[cn]
                corner_occ[co[cn]] = t_occ
                g = t_occ
                length -= 1
                n_ops += 1
                continue
            # S or M: the tip is a decoded vertex elsewhere on a loop.
            #
            #        ... -> tip -> ...          loop 1: tip -> right -> ... -> tip (now)
            #              /  \                 loop 2: left -> tip' -> ... -> left (pending)
            #        left +----+ right
            #
            # Find which occurrence of the tip: turn around the tip through undecoded triangles
            # (crossing left edges) up to the loop edge leaving the tip; its undecoded corner
            # maps to the occurrence.
            k = c
            guard = 0
            while True:
                oc = co[_pv(k)]
                if vis_t[oc // 3]:
                    break
                k = _pv(oc)
                guard += 1
                if guard > n_faces:
                    return ST_INTERNAL, n_ops, n_tri, n_dec, n_comp
            t_occ = corner_occ[_pv(k)]
            if t_occ < 0 or occ_v[t_occ] != tip:
                return ST_INTERNAL, n_ops, n_tri, n_dec, n_comp
            split = occ_loop[t_occ] == cur_loop
            if split:
                # Offset from right, walking from both ends (cost: the shorter side).
                fa = r_occ
                bb = g
                steps = 0
                kk = -1
                while True:
                    if fa == t_occ:
                        kk = steps
                        break
                    if bb == t_occ:
                        kk = length - 1 - steps
                        break
                    fa = occ_next[fa]
                    bb = occ_prev[bb]
                    steps += 1
                    if steps > length:
                        return ST_INTERNAL, n_ops, n_tri, n_dec, n_comp
                ops[n_ops] = OP_S
                op_a[n_ops] = kk
                op_b[n_ops] = 0
            else:
                l2 = occ_loop[t_occ]
                pos = loop_pos[l2]
                if pos < 0 or pos >= sp or st_alive[pos] == 0 or st_loop[pos] != l2:
                    return ST_INTERNAL, n_ops, n_tri, n_dec, n_comp
                g2 = st_g[pos]
                len2 = st_len[pos]
                fa = g2
                bb = g2
                steps = 0
                off = -1
                while True:
                    if fa == t_occ:
                        off = steps
                        break
                    if bb == t_occ:
                        off = (len2 - steps) % len2
                        break
                    fa = occ_next[fa]
                    bb = occ_prev[bb]
                    steps += 1
                    if steps > len2:
                        return ST_INTERNAL, n_ops, n_tri, n_dec, n_comp
                ops[n_ops] = OP_M
                op_a[n_ops] = sp - 1 - pos
                op_b[n_ops] = off
                st_alive[pos] = 0
            n_ops += 1
            # The same splice cuts one cycle in two (split) or joins two (merge).
            x = n_occ
            n_occ += 1
            occ_v[x] = tip
            old_next = occ_next[t_occ]
            old_corner = occ_corner[t_occ]
            occ_next[t_occ] = r_occ
            occ_prev[r_occ] = t_occ
            occ_corner[t_occ] = co[cn]
            corner_occ[co[cn]] = t_occ
            occ_next[g] = x
            occ_prev[x] = g
            occ_next[x] = old_next
            occ_prev[old_next] = x
            occ_corner[x] = old_corner
            corner_occ[old_corner] = x
            occ_corner[g] = co[cp]
            corner_occ[co[cp]] = g
            if split:
                len1 = kk + 1
                len2 = length - kk
                new_id = n_loops
                n_loops += 1
                # Relabel the smaller of the two loops (total cost O(n log n)).
                if len1 <= len2:
                    u = t_occ
                    for _ in range(len1):
                        occ_loop[u] = new_id
                        u = occ_next[u]
                    id1 = new_id
                    id2 = cur_loop
                    occ_loop[x] = cur_loop
                else:
                    u = x
                    for _ in range(len2):
                        occ_loop[u] = new_id
                        u = occ_next[u]
                    id1 = cur_loop
                    id2 = new_id
                st_g[sp] = g
                st_len[sp] = len2
                st_loop[sp] = id2
                st_alive[sp] = 1
                loop_pos[id2] = sp
                sp += 1
                cur_loop = id1
                g = t_occ
                length = len1
            else:
                if length >= len2:
                    # Merged loop keeps the current id; relabel the pending loop's part.
                    occ_loop[t_occ] = cur_loop
                    u = x
                    for _ in range(len2):
                        occ_loop[u] = cur_loop
                        u = occ_next[u]
                else:
                    cur_loop = l2
                    occ_loop[x] = l2
                    u = t_occ
                    for _ in range(length + 1):
                        occ_loop[u] = l2
                        u = occ_next[u]
                length = length + len2 + 1
                g = t_occ
    for t in range(n_faces):
        if vis_t[t] == 0:
            return ST_INTERNAL, n_ops, n_tri, n_dec, n_comp
    for i in range(n_tri):
        c = tri_corner[i]
        faces[i, 0] = dec[cv[c]]
        faces[i, 1] = dec[cv[_nx(c)]]
        faces[i, 2] = dec[cv[_pv(c)]]
    return ST_OK, n_ops, n_tri, n_dec, n_comp


# ----------------------------------------------------------------------------- decoder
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
