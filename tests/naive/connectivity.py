"""Slow pure-Python twins of the numba kernels in ``_*_kernels.py`` (for tests only).

They follow the same conventions (see the ``_kernels`` docstring) but keep every active loop as
a plain Python list rotated so that the gate is its first element, and find a split tip by
searching every loop, so they share no pointer bookkeeping with the kernels.  Each returns what
its kernel writes into its output arrays, as lists or numpy arrays.
"""

from __future__ import annotations

from collections import deque

import numpy as np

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
    ST_INTS_COUNT,
    ST_OK,
    ST_OPS_LONG,
    ST_OPS_SHORT,
)


def _nx(c):
    return c - 2 if c % 3 == 2 else c + 1


def _pv(c):
    return c + 2 if c % 3 == 0 else c - 1


def orient_bfs_ref(mate, same):
    """Twin of ``_orient_bfs``: returns (flip, comp, n_comp)."""
    n = len(mate) // 3
    flip = [0] * n
    comp = [-1] * n
    n_comp = 0
    for root in range(n):
        if comp[root] >= 0:
            continue
        comp[root] = n_comp
        q = deque([root])
        while q:
            f = q.popleft()
            for i in range(3):
                m = int(mate[3 * f + i])
                if m < 0 or comp[m // 3] >= 0:
                    continue
                comp[m // 3] = n_comp
                flip[m // 3] = flip[f] ^ int(same[3 * f + i])
                q.append(m // 3)
        n_comp += 1
    return np.array(flip, np.uint8), np.array(comp, np.int64), n_comp


def extra_face_mask_ref(faces):
    """Twin of ``_extra_face_mask``: repeated index, or vertex set seen before."""
    seen = set()
    out = []
    for x, y, z in np.asarray(faces).tolist():
        key = frozenset((x, y, z))
        out.append(len(key) < 3 or key in seen)
        seen.add(key)
    return np.array(out, np.uint8)


def pair_edges_ref(faces):
    """Twin of ``_pair_edges``: returns (mate, same)."""
    groups = {}
    f = np.asarray(faces).tolist()
    for c in range(3 * len(f)):
        u, w = f[c // 3][(c % 3 + 1) % 3], f[c // 3][(c % 3 + 2) % 3]
        groups.setdefault((min(u, w), max(u, w)), []).append((c, u))
    mate = [-1] * (3 * len(f))
    same = [0] * (3 * len(f))
    for g in groups.values():
        if len(g) == 2:
            (c, uc), (d, ud) = g
            mate[c], mate[d] = d, c
            same[c] = same[d] = int(uc == ud)
    return np.array(mate, np.int64), np.array(same, np.uint8)


def glue_ref(faces, flip):
    """Twin of ``_glue`` from the oriented faces themselves: a half-edge u -> w is glued to the
    unique w -> u when its undirected edge has exactly two faces."""
    f = np.asarray(faces).tolist()
    fo = [[a, c, b] if fl else [a, b, c] for (a, b, c), fl in zip(f, flip)]
    count = {}
    where = {}
    for c in range(3 * len(fo)):
        u, w = fo[c // 3][(c % 3 + 1) % 3], fo[c // 3][(c % 3 + 2) % 3]
        count[frozenset((u, w))] = count.get(frozenset((u, w)), 0) + 1
        where.setdefault((u, w), []).append(c)
    co = [-1] * (3 * len(fo))
    for (u, w), cs in where.items():
        if count[frozenset((u, w))] == 2 and len(cs) == 1 and len(where.get((w, u), [])) == 1:
            co[cs[0]] = where[(w, u)][0]
    return np.array(co, np.int64)


def fan_labels_ref(co):
    """Twin of ``_fan_labels`` by union-find over the glued edges: returns (n_fans, labels)."""
    n = len(co)
    parent = list(range(n))

    def find(x):
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    for c in range(n):
        o = int(co[c])
        if o > c:  # edge n(c) -> p(c) glued to n(o) -> p(o) reversed
            for x, y in ((_nx(c), _pv(o)), (_pv(c), _nx(o))):
                rx, ry = find(x), find(y)
                if rx != ry:
                    parent[max(rx, ry)] = min(rx, ry)
    labels, seen = [], {}
    for c in range(n):
        labels.append(seen.setdefault(find(c), len(seen)))
    return len(seen), np.array(labels, np.int64)


def _delta(op):
    return {OP_L: -1, OP_R: -1, OP_E: -3}.get(op, 1)


def derive_offsets_ref(ops, ints):
    """Twin of ``_derive_offsets``: returns (status, derived list)."""
    derived = [-1] * len(ops)
    stack = []  # [op index, running sum after it, alive]
    total = 0
    ii = 0
    for i, op in enumerate(int(o) for o in ops):
        if op > OP_M:
            return ST_BAD_OP, derived
        total += _delta(op)
        if op in (OP_S, OP_X):
            ii += op == OP_X
            stack.append([i, total, True])
        elif op == OP_M:
            if ii + 1 >= len(ints):
                return ST_INTS_COUNT, derived
            s = int(ints[ii])
            ii += 2
            if not 0 <= s < len(stack) or not stack[-1 - s][2]:
                return ST_BAD_OFFSET, derived
            stack[-1 - s][2] = False
        elif op == OP_E:
            while stack:
                j, sj, alive = stack.pop()
                if alive:
                    derived[j] = -(total - sj) - 1
                    break
    if ii > len(ints):
        return ST_INTS_COUNT, derived
    return ST_OK, derived


def eb_encode_ref(cv, co, n_real, vdummy):
    """Twin of ``_eb_encode``: returns (ops, op_a, op_b, tri_corner, dec_vertex, triples, n_comp).

    A loop is a list of occurrences ``[vertex, corner]``: ``corner`` faces the loop edge from this
    occurrence to the next, inside the triangle still to decode.
    """
    cv = [int(x) for x in cv]
    co = [int(x) for x in co]
    n_faces = len(cv) // 3
    vis = [False] * n_faces
    dec = {}
    ops, op_a, op_b, tri_corner, dec_vertex, triples = [], [], [], [], [], []
    n_comp = 0

    def new_vertex(v, triple):
        dec[v] = len(dec_vertex)
        dec_vertex.append(v)
        triples.append(triple)

    def pid(v):
        return -1 if vdummy[v] else dec[v]

    for f0 in range(n_real):
        if vis[f0]:
            continue
        n_comp += 1
        vis[f0] = True
        c0 = 3 * f0
        tri_corner.append(c0)
        v0, v1, v2 = cv[c0], cv[c0 + 1], cv[c0 + 2]
        new_vertex(v0, (-1, -1, -1))
        new_vertex(v1, (dec[v0], -1, -1))
        new_vertex(v2, (dec[v0], dec[v1], -1))
        # gate (v1, v0), then v0 -> v2 -> v1
        cur = [[v1, co[c0 + 2]], [v0, co[c0 + 1]], [v2, co[c0]]]
        stack = []  # [loop, alive]
        while True:
            lo, ro = cur[0], cur[1]
            c = lo[1]
            cn, cp = _nx(c), _pv(c)
            assert not vis[c // 3] and cv[cn] == lo[0] and cv[cp] == ro[0]
            vis[c // 3] = True
            tri_corner.append(c)
            tip = cv[c]
            if tip not in dec:
                if vdummy[tip]:
                    ops.append(OP_D)
                    new_vertex(tip, (-1, -1, -1))
                else:
                    ops.append(OP_C)
                    new_vertex(tip, (pid(lo[0]), pid(ro[0]), pid(cv[co[c]])))
                op_a.append(0)
                op_b.append(0)
                cur = [[tip, co[cn]]] + cur[1:] + [[lo[0], co[cp]]]
                continue
            r_vis = vis[co[cn] // 3]
            l_vis = vis[co[cp] // 3]
            op_a.append(0)
            op_b.append(0)
            if r_vis and l_vis:
                assert len(cur) == 3 and cur[2][0] == tip
                ops.append(OP_E)
                cur = None
                while stack:
                    loop, alive = stack.pop()
                    if alive:
                        cur = loop
                        break
                if cur is None:
                    break
                continue
            if r_vis:
                assert cur[2][0] == tip
                ops.append(OP_R)
                cur = [[lo[0], co[cp]]] + cur[2:]
                continue
            if l_vis:
                assert cur[-1][0] == tip
                ops.append(OP_L)
                cur = [[tip, co[cn]]] + cur[1:-1]
                continue
            k = c
            while not vis[co[_pv(k)] // 3]:
                k = _pv(co[_pv(k)])
            want = _pv(k)  # faces the loop edge leaving the tip occurrence
            hits = [j for j, o in enumerate(cur) if o[1] == want]
            if hits:
                j = hits[0]
                assert cur[j][0] == tip
                ops.append(OP_S)
                op_a[-1] = j - 1
                old = cur[j][1]
                loop2 = [[lo[0], co[cp]], [tip, old]] + cur[j + 1 :]
                cur = [[tip, co[cn]]] + cur[1:j]
                stack.append([loop2, True])
                continue
            for si, (loop, alive) in enumerate(stack):  # noqa: B007 (si is read after the loop)
                if not alive:
                    continue
                hits = [j for j, o in enumerate(loop) if o[1] == want]
                if hits:
                    break
            else:  # pragma: no cover
                raise AssertionError("split tip on no loop")
            j = hits[0]
            ops.append(OP_M)
            op_a[-1] = len(stack) - 1 - si
            op_b[-1] = j
            stack[si][1] = False
            old = loop[j][1]
            cur = (
                [[tip, co[cn]]] + cur[1:] + [[lo[0], co[cp]], [tip, old]] + loop[j + 1 :] + loop[:j]
            )
    assert all(vis)
    return ops, op_a, op_b, tri_corner, dec_vertex, triples, n_comp


def eb_decode_ref(ops, derived, ints, n_comp):
    """Twin of ``_eb_decode``: returns (status, faces, triples, is_dummy).

    A loop is a list of occurrences ``[vertex, opposite]``: ``opposite`` is the third vertex of
    the decoded triangle on the loop edge from this occurrence to the next.
    """
    ops = [int(o) for o in ops]
    ints = [int(x) for x in ints]
    faces, triples, is_dummy = [], [], []
    i = ii = 0
    stack = []
    for _ in range(n_comp):
        v0 = len(is_dummy)
        is_dummy += [False] * 3
        triples += [(-1, -1, -1), (v0, -1, -1), (v0, v0 + 1, -1)]
        faces.append((v0, v0 + 1, v0 + 2))
        cur = [[v0 + 1, v0 + 2], [v0, v0 + 1], [v0 + 2, v0]]
        while True:
            if i >= len(ops):
                return ST_OPS_SHORT, faces, triples, is_dummy
            op = ops[i]
            i += 1
            (lv, lopp), (rv, _) = cur[0], cur[1]

            def pid(v):
                return -1 if is_dummy[v] else v

            if op in (OP_C, OP_D):
                nv = len(is_dummy)
                is_dummy.append(op == OP_D)
                triples.append((-1, -1, -1) if op == OP_D else (pid(lv), pid(rv), pid(lopp)))
                faces.append((nv, lv, rv))
                cur = [[nv, lv]] + cur[1:] + [[lv, rv]]
            elif op == OP_R:
                if len(cur) < 3:
                    return ST_BAD_OP, faces, triples, is_dummy
                faces.append((cur[2][0], lv, rv))
                cur = [[lv, rv]] + cur[2:]
            elif op == OP_L:
                if len(cur) < 3:
                    return ST_BAD_OP, faces, triples, is_dummy
                faces.append((cur[-1][0], lv, rv))
                cur = [[cur[-1][0], lv]] + cur[1:-1]
            elif op == OP_E:
                if len(cur) != 3:
                    return ST_BAD_OP, faces, triples, is_dummy
                faces.append((cur[2][0], lv, rv))
                cur = None
                while stack:
                    loop, alive = stack.pop()
                    if alive:
                        cur = loop
                        break
                if cur is None:
                    break
            elif op in (OP_S, OP_X):
                if op == OP_S:
                    kk = derived[i - 1]
                else:
                    if ii >= len(ints):
                        return ST_INTS_COUNT, faces, triples, is_dummy
                    kk = ints[ii]
                    ii += 1
                if not 1 <= kk <= len(cur) - 2:
                    return ST_BAD_OFFSET, faces, triples, is_dummy
                j = kk + 1
                tip, old = cur[j]
                faces.append((tip, lv, rv))
                loop2 = [[lv, rv], [tip, old]] + cur[j + 1 :]
                cur = [[tip, lv]] + cur[1:j]
                stack.append([loop2, True])
            elif op == OP_M:
                if ii + 1 >= len(ints):
                    return ST_INTS_COUNT, faces, triples, is_dummy
                s, j = ints[ii], ints[ii + 1]
                ii += 2
                if not 0 <= s < len(stack) or not stack[-1 - s][1]:
                    return ST_BAD_OFFSET, faces, triples, is_dummy
                loop = stack[-1 - s][0]
                if not 0 <= j < len(loop):
                    return ST_BAD_OFFSET, faces, triples, is_dummy
                stack[-1 - s][1] = False
                tip, old = loop[j]
                faces.append((tip, lv, rv))
                cur = [[tip, lv]] + cur[1:] + [[lv, rv], [tip, old]] + loop[j + 1 :] + loop[:j]
            else:
                return ST_BAD_OP, faces, triples, is_dummy
    if i != len(ops):
        return ST_OPS_LONG, faces, triples, is_dummy
    if ii != len(ints):
        return ST_INTS_COUNT, faces, triples, is_dummy
    return ST_OK, faces, triples, is_dummy


def order_undelta_ref(mode, delta, choice):
    """Twin of ``_order_undelta``."""
    out = []
    for i, d in enumerate(int(x) for x in delta):
        p1 = out[-1] if out else -1
        p2 = out[-2] if len(out) > 1 else -1
        pred = p1 if mode == 0 else (p2 if choice[i] else p1) if mode == 1 else -1
        out.append(pred + d)
    return np.array(out, np.int64)
