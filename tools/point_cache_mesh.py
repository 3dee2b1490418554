"""A Loop-subdivided shared sequence as a PC2 point cache and a plain OBJ faces mesh, written
frame by frame and block by block (the layout of issue 25's inputs: what a scanned or simulated
sequence of millions of vertices comes as). ``--copies K`` places K copies side by side along x
(a crowd: K separate components), for vertex counts no level of subdivision gives.

    python -m tools.point_cache_mesh NPZ LEVELS FRAMES OUT.pc2 OUT.obj [--copies K]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from coddyac_batch.io.pc2 import PC2Writer
from tools.loop_subdivide import ping_pong_indices, subdivide

#: Faces written to the OBJ file at a time.
FACE_BLOCK = 1 << 20


def write_point_cache_mesh(npz: Path, levels: int, frames: int, pc2: Path, obj: Path,
                           copies: int = 1) -> tuple[int, int]:
    """Write ``frames`` frames of ``npz`` (the first ones, ping-ponged past its own) subdivided
    ``levels`` times, ``copies`` times side by side; returns (vertices, triangles)."""
    data = np.load(npz)
    # Frames beyond the sequence's own are a ping-pong of its real frames (as tools.loop_subdivide's).
    vertices, faces = data["vertices"][ping_pong_indices(len(data["vertices"]), frames)], data["faces"]
    faces, operator = subdivide(faces, vertices.shape[1], levels)
    n = operator.shape[0]
    # Each copy moved along x by the whole sequence's width and a tenth, so that none touch.
    width = 1.1 * float(np.ptp(vertices[..., 0])) or 1.0
    shift = np.zeros((copies, 1, 3))
    shift[:, 0, 0] = width * np.arange(copies)

    def frame_of(f: int) -> np.ndarray:
        one = operator @ vertices[f].astype(np.float64)
        return (one[None] + shift).reshape(-1, 3).astype(np.float32)

    with PC2Writer(pc2, len(vertices), n * copies, overwrite=True) as sink:
        for f in range(len(vertices)):
            sink.write(f, f + 1, frame_of(f)[None])
    first = frame_of(0)
    with open(obj, "w") as fh:
        for a in range(0, len(first), FACE_BLOCK):
            np.savetxt(fh, first[a:a + FACE_BLOCK], fmt="v %.6f %.6f %.6f")
        for c in range(copies):
            for a in range(0, len(faces), FACE_BLOCK):
                np.savetxt(fh, faces[a:a + FACE_BLOCK] + 1 + c * n, fmt="f %d %d %d")
    return n * copies, len(faces) * copies


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("npz", type=Path)
    parser.add_argument("levels", type=int)
    parser.add_argument("frames", type=int)
    parser.add_argument("pc2", type=Path)
    parser.add_argument("obj", type=Path)
    parser.add_argument("--copies", type=int, default=1, help="copies side by side along x (default 1)")
    args = parser.parse_args(argv)
    print(*write_point_cache_mesh(args.npz, args.levels, args.frames, args.pc2, args.obj, args.copies))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
