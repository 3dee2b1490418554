"""Encoder-side preprocessing: any triangle soup -> a closed oriented manifold corner table.

Only the encoder runs this; the decoder never needs to know how the soup was cut.  The passes
over all faces are numba kernels (``_kernels``: bucket sorts of face and edge keys, orientation
BFS, gluing, vertex fans); the rest is vectorised numpy over the boundary edges.

Steps
-----
1. Faces with a repeated index, and faces whose vertex set repeats an earlier face's (either
   orientation), become *extra faces*, stored verbatim.
2. The remaining faces are oriented by a BFS over edges shared by exactly two faces; each face
   gets a flip flag.  Per BFS component the orientation needing fewer flips is kept.
3. Edges with more than two faces, and edges whose two faces still disagree after the BFS
   (non-orientable surfaces), are cut: each face keeps its own boundary edge.
4. Each vertex whose corners form several fans across the glued edges is split, one copy per fan.
5. Each boundary loop is closed with a dummy vertex and a fan of dummy triangles.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from coddyac_batch.common.kernels import Kernels

K = Kernels("coddyac_batch.connectivity._manifold_kernels")


@dataclass(frozen=True)
class ClosedManifold:
    """A closed oriented manifold built from a triangle soup (see module docstring).

    Attributes
    ----------
    cv, co : (3F,) int32
        Corner table; faces ``0 .. n_real-1`` are the manifold faces (input order), the others
        dummy-fan faces ``(dummy, w, u)``, one per boundary half-edge ``u -> w``.
    n_real : int
    vdummy : (V_s + n_loops,) uint8
        1 for the dummy vertices (ids ``V_s ..``).
    split_orig : (V_s,) int64
        Original vertex of each (split) manifold vertex.
    flip : (n_real,) uint8
        1 where the input face was reversed.
    manifold_idx : (n_real,) int64
        Input index of each manifold face.
    extra_idx : (n_extra,) int64
        Input index of each extra face, ascending.
    """

    cv: np.ndarray
    co: np.ndarray
    n_real: int
    vdummy: np.ndarray
    split_orig: np.ndarray
    flip: np.ndarray
    manifold_idx: np.ndarray
    extra_idx: np.ndarray


def split_extra_faces(faces: np.ndarray, n_v: int) -> tuple[np.ndarray, np.ndarray]:
    """Indices (ascending) of the manifold candidates and of the extra faces.

    Extra faces repeat an index, or repeat the vertex set of an earlier face.
    """
    extra = np.empty(faces.shape[0], dtype=np.uint8)
    K._extra_face_mask(faces, n_v, extra)
    return np.flatnonzero(extra == 0), np.flatnonzero(extra)


def build_closed_manifold(faces: np.ndarray) -> ClosedManifold:
    """Cut, orient, split and close a triangle soup (see module docstring).

    Parameters
    ----------
    faces : (T, 3) int64
        Validated: non-negative indices below 2**31.
    """
    t = faces.shape[0]
    n_v = int(faces.max()) + 1 if t else 1
    if n_v > 3 * t + 1024:
        # Few faces on sparse ids: counting sorts need compact ids.
        uniq, inv = np.unique(faces, return_inverse=True)
        mf = build_closed_manifold(inv.reshape(faces.shape).astype(np.int64))
        return replace(mf, split_orig=uniq[mf.split_orig])
    manifold_idx, extra_idx = split_extra_faces(faces, n_v)
    fm = np.ascontiguousarray(faces[manifold_idx])
    tm = fm.shape[0]

    # -- orientation over edges with exactly two faces; the rest are cut
    mate = np.empty(3 * tm, dtype=np.int64)
    same = np.empty(3 * tm, dtype=np.uint8)
    K._pair_edges(fm, n_v, mate, same)
    flip = np.zeros(tm, dtype=np.uint8)
    comp = np.empty(tm, dtype=np.int64)
    n_comp = K._orient_bfs(mate, same, flip, comp)
    if tm:
        # keep the orientation of the majority of each component's faces
        n_flip = np.bincount(comp, weights=flip, minlength=n_comp)
        size = np.bincount(comp, minlength=n_comp)
        flip ^= (2 * n_flip > size).astype(np.uint8)[comp]
    co = np.empty(3 * tm, dtype=np.int64)
    K._glue(mate, same, flip, co)
    # Large meshes: release each corner array once it is used up (peak memory is per face).
    del mate, same, comp
    fb = flip.astype(bool)
    fm[fb, 1], fm[fb, 2] = fm[fb, 2], fm[fb, 1]  # the faces as oriented (fm is a copy)
    del fb

    # -- vertex fans: one (split) vertex per fan of corners joined across glued edges
    split_of_corner = np.empty(3 * tm, dtype=np.int64)
    n_split = K._fan_labels(co, split_of_corner)
    if n_split < 0:  # pragma: no cover - a bug
        raise AssertionError("internal error: cut mesh is not an oriented corner table")
    split_orig = np.empty(n_split, dtype=np.int64)
    split_orig[split_of_corner] = fm.ravel()
    del fm

    # -- boundary loops, each closed by a dummy vertex and a fan of faces (dummy, w, u)
    bc = np.flatnonzero(co < 0)
    nb = bc.size
    su = split_of_corner[np.where(bc % 3 == 2, bc - 2, bc + 1)]
    sw = split_of_corner[np.where(bc % 3 == 0, bc + 2, bc - 1)]
    out_bnd = np.full(n_split, -1, dtype=np.int64)
    out_bnd[su] = np.arange(nb)
    succ = out_bnd[sw]  # the boundary edge leaving the end of each boundary edge
    if nb and (succ.min() < 0 or np.bincount(su, minlength=n_split).max() > 1 or np.bincount(succ).max() > 1):
        raise AssertionError("internal error: boundary of the cut mesh is not a set of loops")
    loop = np.empty(nb, dtype=np.int64)
    n_loops = K._loop_labels(succ, loop)
    # The corner tables the traversal reads are int32 (ids and corners are below 2**31): they
    # are held through the traversal, the peak of a large mesh.
    cv = np.empty(3 * (tm + nb), dtype=np.int32)
    cv[: 3 * tm] = split_of_corner
    cv[3 * tm :: 3] = n_split + loop
    cv[3 * tm + 1 :: 3] = sw
    cv[3 * tm + 2 :: 3] = su
    co_all = np.empty(3 * (tm + nb), dtype=np.int32)
    co_all[: 3 * tm] = co
    d0 = 3 * (tm + np.arange(nb))
    co_all[d0] = bc
    co_all[bc] = d0
    co_all[d0 + 2] = 3 * (tm + succ) + 1
    co_all[3 * (tm + succ) + 1] = d0 + 2
    del split_of_corner, co
    vdummy = np.zeros(n_split + n_loops, dtype=np.uint8)
    vdummy[n_split:] = 1
    return ClosedManifold(
        cv=cv,
        co=co_all,
        n_real=tm,
        vdummy=vdummy,
        split_orig=split_orig,
        flip=flip,
        manifold_idx=manifold_idx,
        extra_idx=extra_idx,
    )
