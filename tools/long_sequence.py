"""Long test sequences: an animation ping-ponged to any number of frames, with a slow drift, as a
PC2 point cache written frame block by frame block.

Issue 13 (long sequences, temporal segments) needs inputs of thousands of frames at about ten
thousand vertices, and the real data sets have at most a few hundred frames. This tool makes them
from a real one without ever holding the result: memory is the input (subdivided, in float64)
and one block of output frames, whatever the number of frames asked for (18 000 frames of
11 616 vertices are 2.5 GB of float32; the tool holds about 60 MB for them).

Output frame ``t`` (``0 <= t < F``), for an input of ``n`` frames:

* **ping-pong**: it is input frame ``p(t)``, the sequence ``0, 1, ..., n - 1, n - 2, ..., 1, 0,
  1, ...`` (period ``2 (n - 1)``, no frame repeated at the turns; every output frame is frame 0
  when ``n == 1``), the order of
  :func:`tools.loop_subdivide.ping_pong_indices`;
* **subdivision** (``levels`` > 0): that frame after ``levels`` levels of Loop subdivision
  (:func:`tools.loop_subdivide.subdivide`, Loop's weights; cow's 2904 vertices
  become 11 616 with one level);
* **drift**: plus a rigid translation along +x of ``drift * diagonal * t / (F - 1)`` (0 at the
  first frame, ``drift`` times the diagonal at the last; none when ``F == 1``), ``diagonal``
  being the length of the diagonal of the axis-aligned bounding box of the (subdivided) input's
  frame 0. The drift makes the sequence non-periodic: no two turns of the ping-pong are the same
  frames.

Each output coordinate is computed in float64 (the subdivision, then the drift) and rounded once
to float32: the output is a deterministic function of the input and the options (same bytes on
every run).

The faces (``faces_out``) are written as a binary little-endian PLY: the output's frame 0 as the
vertices (float32 x, y, z) and the (subdivided) triangles (uchar count, int32 indices), the
plain layout :mod:`coddyac_batch.io.mesh` reads without trimesh; ``--faces`` of the point cache.

    python -m tools.long_sequence INPUT.npz OUT.pc2 --frames F [--faces-out OUT.ply]
        [--drift D] [--levels L] [--block-frames B] [--overwrite]
"""

from __future__ import annotations

import argparse
import operator
import os
import sys
import time
from collections.abc import Callable

import numpy as np

from coddyac_batch.io import PC2Writer
from tools.loop_subdivide import _int_at_least, subdivide

__all__ = ["BLOCK_BYTES", "DEFAULT_DRIFT", "ping_pong", "drift_offsets", "write_faces_ply",
           "write_long_sequence", "main"]

#: Default drift: a quarter of the bounding-box diagonal of frame 0 over the whole sequence.
DEFAULT_DRIFT = 0.25
#: Float32 bytes of one block of output frames (the default block is the most whole frames that
#: fit, at least one).
BLOCK_BYTES = 8 << 20


def ping_pong(n_source: int, frames: np.ndarray) -> np.ndarray:
    """The input frame of each output frame number in ``frames`` (int64 array, any values >= 0):
    ``0, 1, ..., n_source - 1, n_source - 2, ..., 1, 0, 1, ...``.

    The same as ``ping_pong_indices(n_source, F)[frames]`` for any ``F`` above ``frames``
    (:func:`tools.loop_subdivide.ping_pong_indices`), without an array of ``F``.
    """
    n_source = operator.index(n_source)
    if n_source < 1:
        raise ValueError(f"need n_source >= 1, got {n_source}")
    t = np.asarray(frames, dtype=np.int64)
    if n_source == 1:
        return np.zeros_like(t)
    period = 2 * (n_source - 1)
    t = t % period
    return np.where(t < n_source, t, period - t)


def drift_offsets(first: int, last: int, n_frames: int, length: float) -> np.ndarray:
    """The x translation (float64, ``(last - first,)``) of output frames ``first .. last - 1`` of
    ``n_frames``: ``length * t / (n_frames - 1)``, all zero when ``n_frames == 1``."""
    t = np.arange(first, last, dtype=np.float64)
    if n_frames <= 1:
        return np.zeros_like(t)
    return length * t / (n_frames - 1)


def write_faces_ply(path, vertices: np.ndarray, faces: np.ndarray, *, overwrite: bool = False,
                    comment: str | None = None) -> None:
    """A binary little-endian PLY of one frame (float32 x y z) and its triangles (uchar 3, int32
    indices), written atomically."""
    from coddyac_batch.storage.atomic import atomic_file

    v = np.ascontiguousarray(vertices, dtype="<f4")
    f = np.asarray(faces)
    if f.size and (f.min() < 0 or f.max() >= v.shape[0]):
        raise ValueError(f"faces refer to vertices outside [0, {v.shape[0]})")
    records = np.empty(f.shape[0], dtype=[("n", "u1"), ("i", "<i4", 3)])
    records["n"] = 3
    records["i"] = f
    lines = ["ply", "format binary_little_endian 1.0"]
    if comment:
        lines.append("comment " + " ".join(comment.split()))
    lines += [f"element vertex {v.shape[0]}", "property float x", "property float y", "property float z",
              f"element face {f.shape[0]}", "property list uchar int vertex_indices", "end_header"]
    with atomic_file(path, overwrite=overwrite) as fh:
        fh.write(("\n".join(lines) + "\n").encode("ascii"))
        fh.write(memoryview(v).cast("B"))
        fh.write(records.tobytes())


def write_long_sequence(
    npz_path,
    out_path,
    frames: int,
    *,
    faces_out=None,
    drift: float = DEFAULT_DRIFT,
    levels: int = 0,
    block_frames: int | None = None,
    overwrite: bool = False,
    progress: Callable[[int, int], None] | None = None,
) -> dict:
    """Write the long sequence of an ``.npz`` animation as a PC2 point cache (module docstring).

    Parameters
    ----------
    npz_path : str or path-like
        Animation with ``vertices`` (n, V, 3) and ``faces`` (T, 3)
        (:func:`coddyac_batch.io.read_npz`).
    out_path : str or path-like
        The ``.pc2`` file to create (built under a temporary name, renamed into place).
    frames : int
        ``F`` >= 1, output frames.
    faces_out : str or path-like, optional
        A binary PLY of the faces (with frame 0 as its vertices) to write too.
    drift : float
        ``D``: the translation reaches ``D`` times the frame-0 bounding-box diagonal at the last
        frame (finite, any sign; 0: no drift).
    levels : int
        Loop subdivision levels, >= 0.
    block_frames : int, optional
        Frames per block handed to the writer (default: as many as fit :data:`BLOCK_BYTES` of
        float32, at least one).
    overwrite : bool
        Replace existing outputs.
    progress : callable(done_frames, total_frames), optional
        Called after each block is written.

    Returns
    -------
    dict
        ``frames``, ``vertices``, ``triangles``, ``source_frames``, ``source_vertices``,
        ``levels``, ``diagonal`` (frame 0's bounding-box diagonal), ``drift`` (D) and
        ``drift_length`` (D times the diagonal), ``block_frames``.

    Raises
    ------
    InputError
        The ``.npz`` is missing or invalid.
    OutputExistsError
        An output exists and ``overwrite`` is false.
    ValueError
        ``frames`` or ``block_frames`` < 1, ``levels`` < 0, a non-finite ``drift``.
    """
    from coddyac_batch.errors import OutputExistsError
    from coddyac_batch.io import read_npz

    frames = operator.index(frames)
    if frames < 1:
        raise ValueError(f"frames must be >= 1, got {frames}")
    levels = operator.index(levels)
    if levels < 0:
        raise ValueError(f"levels must be >= 0, got {levels}")
    drift = float(drift)
    if not np.isfinite(drift):
        raise ValueError(f"drift must be finite, got {drift}")
    if block_frames is not None and operator.index(block_frames) < 1:
        raise ValueError(f"block_frames must be >= 1, got {block_frames}")
    for path in (out_path, faces_out):
        # Checked before the subdivision; the writers check again.
        if path is not None and os.path.lexists(path) and not overwrite:
            raise OutputExistsError(f"{os.fspath(path)}: output exists (pass overwrite=True to replace it)")

    anim = read_npz(npz_path)
    n_src, v0, _ = anim.vertices.shape
    faces, s_total = subdivide(anim.faces, v0, levels)
    n_v = s_total.shape[0]
    # Every input frame, subdivided, in float64: (n, V', 3), bounded by the input, not by F.
    if levels:
        flat = anim.vertices.transpose(1, 0, 2).reshape(v0, n_src * 3).astype(np.float64)
        base = np.ascontiguousarray((s_total @ flat).reshape(n_v, n_src, 3).transpose(1, 0, 2))
        del flat
    else:
        base = anim.vertices.astype(np.float64)
    del anim, s_total
    diagonal = float(np.linalg.norm(base[0].max(axis=0) - base[0].min(axis=0)))
    length = drift * diagonal
    step = max(1, BLOCK_BYTES // (12 * n_v)) if block_frames is None else operator.index(block_frames)
    step = min(step, frames)

    if faces_out is not None:
        # Frame 0 has no drift.
        write_faces_ply(faces_out, base[0].astype(np.float32), faces, overwrite=overwrite,
                        comment=f"tools.long_sequence: faces of {os.fspath(out_path)}")

    out = np.empty((step, n_v, 3), dtype=np.float64)
    with PC2Writer(out_path, frames, n_v, overwrite=overwrite, axis="frames") as sink:
        for a in range(0, frames, step):
            b = min(frames, a + step)
            block = out[: b - a]
            np.take(base, ping_pong(n_src, np.arange(a, b)), axis=0, out=block)
            block[:, :, 0] += drift_offsets(a, b, frames, length)[:, None]
            sink.write(a, b, block.astype(np.float32))
            if progress is not None:
                progress(b, frames)
    return {"frames": int(frames), "vertices": int(n_v), "triangles": int(faces.shape[0]),
            "source_frames": int(n_src), "source_vertices": int(v0), "levels": levels,
            "diagonal": diagonal, "drift": drift, "drift_length": length, "block_frames": int(step)}


# ----------------------------------------------------------------------------- command line
def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m tools.long_sequence",
        description=(
            "Write a long PC2 point cache from an .npz animation: its frames ping-ponged "
            "(0..n-1, n-2..1, 0, ...) to F frames, optionally Loop-subdivided, plus a rigid drift "
            "along +x growing linearly to D times frame 0's bounding-box diagonal at the last "
            "frame; written frame block by frame block."
        ),
    )
    p.add_argument("input", help=".npz with vertices (n, V, 3) and faces (T, 3)")
    p.add_argument("output", help=".pc2 point cache to create")
    p.add_argument("--frames", type=_int_at_least(1), required=True, help="output frames F")
    p.add_argument("--faces-out", default=None, metavar="MESH.ply",
                   help="also write the faces as a binary PLY (frame 0 as its vertices), for --faces")
    p.add_argument("--drift", type=float, default=DEFAULT_DRIFT, metavar="D",
                   help=f"drift at the last frame, in bounding-box diagonals of frame 0 (default {DEFAULT_DRIFT})")
    p.add_argument("--levels", type=_int_at_least(0), default=0, help="Loop subdivision levels (default 0)")
    p.add_argument("--block-frames", type=_int_at_least(1), default=None,
                   help="frames per written block (default: about 8 MB of float32)")
    p.add_argument("--overwrite", action="store_true", help="replace existing outputs")
    return p


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point; returns the exit status (2 on a user error)."""
    from coddyac_batch.errors import CoddyacError

    parser = _parser()
    args = parser.parse_args(argv)
    if not np.isfinite(args.drift):
        parser.error(f"--drift must be finite, got {args.drift}")
    start = time.perf_counter()
    try:
        meta = write_long_sequence(args.input, args.output, args.frames, faces_out=args.faces_out,
                                   drift=args.drift, levels=args.levels, block_frames=args.block_frames,
                                   overwrite=args.overwrite)
    except CoddyacError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    elapsed = time.perf_counter() - start
    size = os.path.getsize(args.output)
    faces = f"; faces in {args.faces_out}" if args.faces_out else ""
    print(
        f"{args.output}: {meta['frames']} frames x {meta['vertices']} vertices "
        f"({meta['source_frames']} frames ping-ponged, {meta['levels']} Loop level(s) of "
        f"{meta['source_vertices']} vertices), drift {meta['drift_length']:.4g} along +x "
        f"({meta['drift']:g} x diagonal {meta['diagonal']:.4g}); {size / 1e9:.3f} GB{faces}; {elapsed:.1f} s"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
