"""Loop subdivision of animated meshes as a sparse linear operator, and dense test stores.

The CoDDyaC paper's dense scenario is a low-poly animation smoothed into a dense mesh by
subdivision. Loop subdivision is linear in the vertex positions, with weights that depend only on
the connectivity, so one sparse matrix ``S`` (V', V) maps the positions of *every* frame:
``new = S @ old``. :func:`loop_operator` builds one level, :func:`subdivide` composes levels and
:func:`write_subdivided_store` applies the composed operator to an ``.npz`` animation one output
vertex chunk at a time, writing a zarr v3 trajectory store without ever holding the dense result.

Rules (one level, ``V`` old vertices, ``E`` undirected edges)
--------------------------------------------------------------
Output vertex ``i < V`` is the *even* (repositioned) old vertex ``i``; output vertex ``V + e`` is
the *odd* vertex of edge ``e``, edges numbered in increasing ``(min, max)`` endpoint order (the
order of ``np.unique`` on sorted endpoint pairs, the same as
:func:`coddyac_batch.testing.strategies.subdivide`).

* An edge is *interior* when exactly two face sides lie on it (in either orientation), otherwise
  (one side: boundary; three or more: non-manifold) it is a *crease*.
* Odd vertex of an interior edge ``(a, b)`` with opposite vertices ``c, d``:
  ``3/8 a + 3/8 b + 1/8 c + 1/8 d``; of a crease edge: ``1/2 a + 1/2 b``.
* Even vertex ``v`` with ``n`` distinct neighbours and ``k`` incident crease edges:

  - *smooth* (``k <= 1``, i.e. interior vertex or dart): ``(1 - n beta) v + beta sum(neighbours)``
    with Loop's ``beta = (5/8 - (3/8 + cos(2 pi / n) / 4)^2) / n`` (``weights="loop"``, default)
    or Warren's ``beta = 3 / (8 n)`` for ``n > 3``, ``3/16`` otherwise (``weights="warren"``);
  - *crease* (``k == 2``: boundary vertex, or on a line of non-manifold edges):
    ``3/4 v + 1/8`` each of its two crease neighbours (cubic B-spline along the crease);
  - *corner*, kept in place (``k >= 3``; or a non-manifold vertex, i.e. one whose faces form
    more than one fan, such as two surfaces touching at a point; or an isolated vertex).

  These are the crease rules of Hoppe et al. (1994) with boundary and non-manifold edges as
  creases. Every row of ``S`` is a convex combination (non-negative weights summing to one) on
  any input, so the result never leaves the convex hull of the input's one-rings.

* Degenerate faces (a repeated index) are subdivided like the others (their children are
  degenerate too); their self-edges ``(a, a)`` get the odd vertex ``a`` and are ignored by the
  even rules, and a vertex in such a face counts as non-manifold (a corner) when it has other
  faces. Nothing in the input makes the construction fail.
* Face ``t = (a, b, c)`` becomes the four faces ``(a, ab, ca)``, ``(ab, b, bc)``,
  ``(ca, bc, c)`` and ``(ab, bc, ca)`` at rows ``t``, ``T + t``, ``2T + t`` and ``3T + t``: the
  orientation of every input face is kept.

Trajectory store layout (zarr v3 group)
---------------------------------------
This is the trajectory store of docs/format/store.md (read by :mod:`coddyac_batch.io.store`),
except that ``vertices`` and ``faces`` use zstd level 1 (or no compressor) for speed; zarr records
the codecs in each array's metadata, so readers decode either.

``vertices``
    float32 (F, V, 3), chunks (F, C, 3) with ``C = min(chunk_vertices, V)``: one chunk holds the
    whole trajectory of ``C`` consecutive vertices; every chunk is stored (also one equal to the
    fill value 0). Dimension names ``frame, vertex, axis``.
``faces``
    int64 (T, 3), chunks of ``min(T, 2**20)`` rows; dimension names ``triangle, corner``.
group attribute ``coddyac_store``
    ``{"version": 1, "frames": F, "vertices": V, "triangles": T, "chunk_vertices": C,
    "source": str, "complete": bool}``; written first with ``complete`` false, set true as the
    last write. The store is built in a hidden temporary sibling directory and renamed into
    place at the end, so a store under its final name is always complete.

Frames: ``frames=None`` keeps all; fewer than the input keeps the first ``frames``; more extends
the sequence as a **ping-pong of the real frames** (0, 1, ..., F-1, F-2, ..., 1, 0, 1, ...):
every stored frame is a real (subdivided) frame, but motion reverses at each end, so an extended
sequence holds no more distinct shapes than the input (PCA of the trajectories sees the same
subspace as for the input frames).
"""

from __future__ import annotations

import argparse
import math
import operator
import os
import sys
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

__all__ = [
    "STORE_KEY",
    "STORE_VERSION",
    "FACE_CHUNK_ROWS",
    "loop_operator",
    "subdivide",
    "ping_pong_indices",
    "write_subdivided_store",
    "main",
]

STORE_KEY = "coddyac_store"
STORE_VERSION = 1
FACE_CHUNK_ROWS = 1 << 20
_WEIGHTS = ("loop", "warren")
_COMPRESSIONS = ("zstd", "none")


# ----------------------------------------------------------------------------- operator
def _check_faces(faces, n_vertices) -> tuple[np.ndarray, int]:
    f = np.asarray(faces)
    if f.ndim != 2 or f.shape[1] != 3 or f.dtype.kind not in "iu":
        raise ValueError(
            f"faces must be a (T, 3) integer array, got shape {f.shape} and dtype {f.dtype}"
        )
    n = operator.index(n_vertices)
    if n < 0:
        raise ValueError(f"n_vertices must be >= 0, got {n}")
    if f.size:
        lo, hi = f.min(), f.max()
        if lo < 0 or hi >= n:
            bad = int(lo) if lo < 0 else int(hi)
            raise ValueError(f"faces (shape {f.shape}) refer to vertex {bad} outside [0, {n})")
    return np.ascontiguousarray(f, dtype=np.int64), n


def _check_weights(weights: str) -> None:
    if weights not in _WEIGHTS:
        raise ValueError(f"weights must be one of {_WEIGHTS}, got {weights!r}")


def _beta(valence: np.ndarray, weights: str) -> np.ndarray:
    n = valence.astype(np.float64)
    safe = np.maximum(n, 1.0)
    if weights == "loop":
        beta = (5.0 / 8.0 - (3.0 / 8.0 + np.cos(2.0 * np.pi / safe) / 4.0) ** 2) / safe
    else:
        beta = np.where(n > 3, 3.0 / (8.0 * safe), 3.0 / 16.0)
    beta[n == 0] = 0.0
    return beta


def _fan_counts(
    faces: np.ndarray,
    n_vertices: int,
    inv: np.ndarray,
    elo: np.ndarray,
    ehi: np.ndarray,
    self_edge: np.ndarray,
) -> np.ndarray:
    """Number of face fans around each vertex (> 1: non-manifold vertex), int64 (V,).

    One graph node per (edge, endpoint); each face corner at ``v`` links the nodes of its two
    sides at ``v``. The components are the fans (cycles around interior vertices, paths
    around boundary ones), each belonging to one vertex.
    """
    n_edges = elo.shape[0]
    he = inv.reshape(-1, 3)
    out_e = he.reshape(-1)  # side leaving corner k
    in_e = he[:, [2, 0, 1]].reshape(-1)  # side entering corner k
    corner_v = faces.reshape(-1)
    ok = ~(self_edge[out_e] | self_edge[in_e])
    out_e, in_e, corner_v = out_e[ok], in_e[ok], corner_v[ok]
    n1 = 2 * out_e + (ehi[out_e] == corner_v)
    n2 = 2 * in_e + (ehi[in_e] == corner_v)
    graph = sp.coo_matrix(
        (np.ones(n1.shape[0], dtype=np.int8), (n1, n2)), shape=(2 * n_edges, 2 * n_edges)
    ).tocsr()
    n_comp, labels = connected_components(graph, directed=False)
    node_v = np.stack([elo, ehi], axis=1).reshape(-1)
    valid = np.repeat(~self_edge, 2)
    comp_v = np.full(n_comp, -1, dtype=np.int64)
    comp_v[labels[valid]] = node_v[valid]
    return np.bincount(comp_v[comp_v >= 0], minlength=n_vertices)


def loop_operator(
    faces, n_vertices: int, *, weights: str = "loop"
) -> tuple[np.ndarray, sp.csr_matrix]:
    """One level of Loop subdivision as a sparse linear operator.

    Parameters
    ----------
    faces : (T, 3) array_like of integers
        Triangles, 0-based indices in ``[0, n_vertices)``. Any defects allowed (boundaries,
        non-manifold edges and vertices, degenerate or duplicate faces, unreferenced vertices);
        see the module docstring for the rules.
    n_vertices : int
        Number of vertices ``V`` (unreferenced ones included: their rows are the identity).
    weights : {"loop", "warren"}
        Even-vertex weights: Loop's original beta (default) or Warren's simplification.

    Returns
    -------
    new_faces : (4T, 3) int64
        Face ``j T + t`` is child ``j`` of input face ``t`` (see the module docstring);
        orientation preserved.
    S : scipy.sparse.csr_matrix, (V + E, V) float64
        New positions are ``S @ old`` (old (V, k) for any k, e.g. all frames side by side).
        Rows ``0..V-1``: even vertices; row ``V + e``: odd vertex of edge ``e`` (edges in
        increasing ``(min, max)`` order). Canonical format (sorted indices, no duplicates),
        every row non-negative and summing to 1.

    Raises
    ------
    ValueError
        ``faces`` not a (T, 3) integer array, or an index outside ``[0, n_vertices)``.
    """
    f, n_v = _check_faces(faces, n_vertices)
    _check_weights(weights)
    n_t = f.shape[0]
    # Side k of face t runs from corner k to corner k+1; its opposite vertex is corner k+2.
    u = f.reshape(-1)
    w = f[:, [1, 2, 0]].reshape(-1)
    opp = f[:, [2, 0, 1]].reshape(-1)
    lo = np.minimum(u, w)
    key = lo * max(n_v, 1) + np.maximum(u, w)
    del lo, w
    uniq, inv = np.unique(key, return_inverse=True)
    del key
    inv = inv.reshape(-1)
    n_e = uniq.shape[0]
    elo = uniq // max(n_v, 1)
    ehi = uniq - elo * max(n_v, 1)
    del uniq
    sides = np.bincount(inv, minlength=n_e)
    self_edge = elo == ehi
    interior = (sides == 2) & ~self_edge
    crease = ~interior & ~self_edge
    del sides

    rows: list[np.ndarray] = []
    cols: list[np.ndarray] = []
    vals: list[np.ndarray] = []

    # Odd vertices.
    odd = n_v + np.arange(n_e, dtype=np.int64)
    end_w = np.where(interior, 3.0 / 8.0, 0.5)
    rows += [odd, odd]
    cols += [elo, ehi]
    vals += [end_w, end_w]
    wing = interior[inv]
    rows.append(n_v + inv[wing])
    cols.append(opp[wing])
    vals.append(np.full(int(wing.sum()), 1.0 / 8.0))
    del wing, opp, odd

    # Even vertices.
    real = ~self_edge
    a, b = elo[real], ehi[real]
    valence = np.bincount(a, minlength=n_v) + np.bincount(b, minlength=n_v)
    n_crease = np.bincount(elo[crease], minlength=n_v) + np.bincount(ehi[crease], minlength=n_v)
    fans = _fan_counts(f, n_v, inv, elo, ehi, self_edge)
    fixed = (valence == 0) | (n_crease > 2) | (fans > 1)
    on_crease = (n_crease == 2) & ~fixed
    smooth = ~fixed & ~on_crease
    beta = _beta(valence, weights)
    crease_side = crease[real]
    for x, y in ((a, b), (b, a)):
        wx = np.where(smooth[x], beta[x], np.where(on_crease[x] & crease_side, 1.0 / 8.0, 0.0))
        keep = wx != 0.0
        rows.append(x[keep])
        cols.append(y[keep])
        vals.append(wx[keep])
    diag = np.where(fixed, 1.0, np.where(on_crease, 3.0 / 4.0, 1.0 - valence * beta))
    ids = np.arange(n_v, dtype=np.int64)
    rows.append(ids)
    cols.append(ids)
    vals.append(diag)

    r = np.concatenate(rows)
    c = np.concatenate(cols)
    v = np.concatenate(vals)
    del rows, cols, vals
    s = sp.csr_matrix((v, (r, c)), shape=(n_v + n_e, n_v), dtype=np.float64)
    del r, c, v
    s.sum_duplicates()
    s.sort_indices()

    mid = n_v + inv.reshape(n_t, 3)
    new = np.empty((4 * n_t, 3), dtype=np.int64)
    ab, bc, ca = mid[:, 0], mid[:, 1], mid[:, 2]
    fa, fb, fc = f[:, 0], f[:, 1], f[:, 2]
    for j, child in enumerate(((fa, ab, ca), (ab, fb, bc), (ca, bc, fc), (ab, bc, ca))):
        block = new[j * n_t : (j + 1) * n_t]
        for k in range(3):
            block[:, k] = child[k]
    return new, s


def subdivide(
    faces, n_vertices: int, levels: int, *, weights: str = "loop"
) -> tuple[np.ndarray, sp.csr_matrix]:
    """``levels`` levels of Loop subdivision, composed into one sparse operator.

    Parameters
    ----------
    faces : (T, 3) array_like of integers
    n_vertices : int
    levels : int
        Number of levels, >= 0 (0 gives the input faces and the identity).
    weights : {"loop", "warren"}

    Returns
    -------
    faces : (4**levels T, 3) int64
    S_total : scipy.sparse.csr_matrix, (V_levels, V) float64
        ``S_levels @ ... @ S_1``; rows non-negative, summing to 1.

    Raises
    ------
    ValueError
        Bad ``faces`` (see :func:`loop_operator`) or negative ``levels``.
    """
    f, n = _check_faces(faces, n_vertices)
    _check_weights(weights)
    levels = operator.index(levels)
    if levels < 0:
        raise ValueError(f"levels must be >= 0, got {levels}")
    total = None
    for _ in range(levels):
        f, s = loop_operator(f, n, weights=weights)
        n = s.shape[0]
        total = s if total is None else (s @ total).tocsr()
        del s
    if total is None:
        total = sp.identity(n, dtype=np.float64, format="csr")
    total.sort_indices()
    return f, total


# ----------------------------------------------------------------------------- store
def ping_pong_indices(n_source: int, n_frames: int) -> np.ndarray:
    """Source frame of each output frame: the first ``n_frames``, extended back and forth.

    Parameters
    ----------
    n_source : int
        Number of real frames, >= 1.
    n_frames : int
        Number of frames wanted, >= 1.

    Returns
    -------
    (n_frames,) int64
        ``0, 1, ..., n_source - 1, n_source - 2, ..., 1, 0, 1, ...`` truncated to ``n_frames``
        (period ``2 (n_source - 1)``, no frame repeated at the turns; all zeros when
        ``n_source == 1``).
    """
    n_source, n_frames = operator.index(n_source), operator.index(n_frames)
    if n_source < 1 or n_frames < 1:
        raise ValueError(f"need n_source >= 1 and n_frames >= 1, got {n_source}, {n_frames}")
    t = np.arange(n_frames, dtype=np.int64)
    if n_frames <= n_source:
        return t
    if n_source == 1:
        return np.zeros(n_frames, dtype=np.int64)
    period = 2 * (n_source - 1)
    t %= period
    return np.where(t < n_source, t, period - t)


def _source_text(path, levels, weights, n_src_frames, n_frames, v0, t0, v1, t1) -> str:
    if n_frames == n_src_frames:
        frames = f"all {n_frames} frames"
    elif n_frames < n_src_frames:
        frames = f"first {n_frames} of {n_src_frames} frames"
    else:
        frames = (
            f"{n_frames} frames: ping-pong extension (0..{n_src_frames - 1}..0..) of the "
            f"{n_src_frames} real frames"
        )
    return (
        f"Loop subdivision, {levels} level(s), {weights} weights, of {os.fspath(path)}: "
        f"{v0} -> {v1} vertices, {t0} -> {t1} triangles; {frames}"
    )


def _positive(name: str, value) -> int:
    value = operator.index(value)
    if value < 1:
        raise ValueError(f"{name} must be >= 1, got {value}")
    return value


def write_subdivided_store(
    npz_path: str | os.PathLike,
    out_path: str | os.PathLike,
    levels: int,
    frames: int | None = None,
    chunk_vertices: int = 32768,
    *,
    weights: str = "loop",
    compression: str = "zstd",
    overwrite: bool = False,
    progress: Callable[[int, int], None] | None = None,
) -> dict:
    """Subdivide an ``.npz`` animation and write it as a zarr v3 trajectory store, chunk by chunk.

    Memory holds the base animation (as float64, (V, F * 3)), the composed operator and at most
    two output chunks (one being encoded and written by a worker thread while the next is
    computed), never the dense result: for each output vertex chunk ``[a, b)`` the block
    ``S_total[a:b] @ base`` (F, b - a, 3) is computed in float64, rounded to float32 and written
    as one whole zarr chunk.

    Parameters
    ----------
    npz_path : str or path-like
        Animation with ``vertices`` (F, V, 3) and ``faces`` (T, 3) (read with
        :func:`coddyac_batch.io.npz.read_npz`).
    out_path : str or path-like
        Store directory to create (layout in the module docstring).
    levels : int
        Loop subdivision levels, >= 0.
    frames : int or None
        Number of output frames: ``None`` all; at most F the first ``frames``; more than F a
        ping-pong of the real frames (:func:`ping_pong_indices`).
    chunk_vertices : int
        ``C``, vertices per chunk of ``vertices`` (capped at the output vertex count).
    weights : {"loop", "warren"}
    compression : {"zstd", "none"}
        zstd level 1 or no compressor for ``vertices`` and ``faces``.
    overwrite : bool
        Replace an existing ``out_path``.
    progress : callable(done_vertices, total_vertices), optional
        Called after each chunk is written.

    Returns
    -------
    dict
        The final ``coddyac_store`` attribute (``complete`` true).

    Raises
    ------
    InputError
        The ``.npz`` is missing or invalid.
    OutputExistsError
        ``out_path`` exists and ``overwrite`` is false.
    ValueError
        ``levels`` < 0, ``frames`` or ``chunk_vertices`` < 1, unknown ``weights`` or
        ``compression``.
    """
    import zarr
    from zarr.codecs import ZstdCodec

    from coddyac_batch.io.npz import read_npz
    from coddyac_batch.storage.atomic import atomic_directory

    levels = operator.index(levels)
    if levels < 0:
        raise ValueError(f"levels must be >= 0, got {levels}")
    chunk = _positive("chunk_vertices", chunk_vertices)
    if frames is not None:
        frames = _positive("frames", frames)
    _check_weights(weights)
    if compression not in _COMPRESSIONS:
        raise ValueError(f"compression must be one of {_COMPRESSIONS}, got {compression!r}")
    out_path = Path(out_path)
    if os.path.lexists(out_path) and not overwrite:
        # Checked before the (possibly long) subdivision; atomic_directory checks again.
        from coddyac_batch.errors import OutputExistsError

        raise OutputExistsError(f"{out_path}: output exists (pass overwrite=True to replace it)")

    anim = read_npz(npz_path)
    n_src, v0, _ = anim.vertices.shape
    t0 = anim.faces.shape[0]
    n_frames = n_src if frames is None else frames
    idx = ping_pong_indices(n_src, n_frames)
    # One row per base vertex holding its whole trajectory: the right operand of S's rows.
    base = np.empty((v0, n_frames, 3), dtype=np.float64)
    for j, i in enumerate(idx):
        base[:, j, :] = anim.vertices[i]
    base = base.reshape(v0, n_frames * 3)
    faces0 = anim.faces
    del anim

    faces, s_total = subdivide(faces0, v0, levels, weights=weights)
    del faces0
    n_v, n_t = s_total.shape[0], faces.shape[0]
    # The store format caps C at V (docs/format/store.md).
    chunk = min(chunk, n_v)
    meta = {
        "version": STORE_VERSION,
        "frames": int(n_frames),
        "vertices": int(n_v),
        "triangles": int(n_t),
        "chunk_vertices": int(chunk),
        "source": _source_text(npz_path, levels, weights, n_src, n_frames, v0, t0, n_v, n_t),
        "complete": False,
    }
    compressors = [ZstdCodec(level=1)] if compression == "zstd" else None

    with atomic_directory(out_path, overwrite=overwrite) as tmp:
        group = zarr.open_group(str(tmp), mode="w", zarr_format=3)
        group.attrs[STORE_KEY] = meta
        # Every chunk is stored, even one equal to the fill value: readers take a missing chunk
        # for an incomplete store.
        config = {"write_empty_chunks": True}
        varr = group.create_array(
            "vertices", shape=(n_frames, n_v, 3), chunks=(n_frames, chunk, 3), dtype="float32",
            compressors=compressors, filters=None, fill_value=0.0,
            dimension_names=("frame", "vertex", "axis"), config=config,
        )  # fmt: skip
        rows = max(1, min(n_t, FACE_CHUNK_ROWS))
        farr = group.create_array(
            "faces", shape=(n_t, 3), chunks=(rows, 3), dtype="int64",
            compressors=compressors, filters=None, fill_value=0,
            dimension_names=("triangle", "corner"), config=config,
        )  # fmt: skip
        for start in range(0, n_t, rows):
            farr[start : start + rows] = faces[start : start + rows]
        del faces
        # One chunk is encoded and written by a worker thread while the next is computed (both
        # release the GIL): at most two output chunks are alive at any time.
        with ThreadPoolExecutor(max_workers=1) as writer:
            pending = None
            for a in range(0, n_v, chunk):
                b = min(a + chunk, n_v)
                block = s_total[a:b] @ base  # (b - a, F * 3) float64
                out = np.ascontiguousarray(
                    block.reshape(b - a, n_frames, 3).transpose(1, 0, 2), dtype=np.float32
                )
                del block
                if pending is not None:
                    pending.result()
                    if progress is not None:
                        progress(a, n_v)
                pending = writer.submit(varr.__setitem__, (slice(None), slice(a, b)), out)
                del out
            if pending is not None:
                pending.result()
                if progress is not None:
                    progress(n_v, n_v)
        meta = dict(meta, complete=True)
        group.attrs[STORE_KEY] = meta
    return meta


# ----------------------------------------------------------------------------- command line
def _du(path: Path) -> int:
    total = 0
    for root, _dirs, files in os.walk(path):
        for name in files:
            total += os.lstat(os.path.join(root, name)).st_size
    return total


def _int_at_least(minimum: int):
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be at least {minimum}: {text!r}")
        return value

    return parse


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m tools.loop_subdivide",
        description=(
            "Loop-subdivide an .npz animation and write a zarr v3 trajectory store chunk by "
            "chunk (frames beyond the input's are a ping-pong of the real frames)."
        ),
    )
    p.add_argument("input", help=".npz with vertices (F, V, 3) and faces (T, 3)")
    p.add_argument("output", help="store directory to create (zarr v3 group)")
    p.add_argument("--levels", type=_int_at_least(0), required=True)
    p.add_argument("--frames", type=_int_at_least(1), default=None,
                   help="output frames (default: all; more than the input: ping-pong)")
    p.add_argument("--chunk-vertices", type=_int_at_least(1), default=32768)
    p.add_argument("--weights", choices=_WEIGHTS, default="loop")
    p.add_argument("--compression", choices=_COMPRESSIONS, default="zstd")
    p.add_argument("--overwrite", action="store_true", help="replace an existing output")
    return p


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point; returns the exit status (2 on a user error)."""
    from coddyac_batch.errors import CoddyacError

    args = _parser().parse_args(argv)
    start = time.perf_counter()
    try:
        meta = write_subdivided_store(
            args.input, args.output, args.levels, args.frames, args.chunk_vertices,
            weights=args.weights, compression=args.compression, overwrite=args.overwrite,
        )  # fmt: skip
    except CoddyacError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    elapsed = time.perf_counter() - start
    disk = _du(Path(args.output))
    raw = meta["frames"] * meta["vertices"] * 3 * 4 + meta["triangles"] * 3 * 8
    n_chunks = math.ceil(meta["vertices"] / meta["chunk_vertices"])
    print(
        f"{args.output}: {meta['frames']} frames x {meta['vertices']} vertices, "
        f"{meta['triangles']} triangles, {n_chunks} vertex chunks; "
        f"{disk / 1e9:.3f} GB on disk ({raw / 1e9:.3f} GB uncompressed); {elapsed:.1f} s"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
