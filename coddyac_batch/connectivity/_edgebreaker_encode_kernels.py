"""numba kernel of the EdgeBreaker encoder's traversal (private; public wrappers in ``codec.py``).
The decoder is in ``_edgebreaker_decode_kernels.py``, the split offsets that both sides derive
from the CLERS string in ``_edgebreaker_offset_kernels.py``; the corner table's conventions are
in ``_corner_kernels.py``.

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
    ST_INTERNAL,
    ST_OK,
)
from coddyac_batch.connectivity._corner_kernels import _nx, _pv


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
