"""A Loop-subdivided shared sequence as a PC2 point cache and a plain OBJ faces mesh, written
frame by frame and block by block (the layout of issue 25's inputs: what a scanned or simulated
sequence of millions of vertices comes as).

    python -m tools.point_cache_mesh NPZ LEVELS FRAMES OUT.pc2 OUT.obj
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from coddyac_batch.io.pc2 import PC2Writer
from tools.loop_subdivide import subdivide

#: Faces written to the OBJ file at a time.
FACE_BLOCK = 1 << 20


def write_point_cache_mesh(npz: Path, levels: int, frames: int, pc2: Path, obj: Path) -> tuple[int, int]:
    """Write the first ``frames`` frames of ``npz`` subdivided ``levels`` times; returns
    (vertices, triangles)."""
    data = np.load(npz)
    vertices, faces = data["vertices"][:frames], data["faces"]
    faces, operator = subdivide(faces, vertices.shape[1], levels)
    n = operator.shape[0]
    with PC2Writer(pc2, len(vertices), n, overwrite=True) as sink:
        for f, frame in enumerate(vertices):
            sink.write(f, f + 1, (operator @ frame.astype(np.float64)).astype(np.float32)[None])
    first = (operator @ vertices[0].astype(np.float64)).astype(np.float32)
    with open(obj, "w") as fh:
        for a in range(0, n, FACE_BLOCK):
            np.savetxt(fh, first[a:a + FACE_BLOCK], fmt="v %.6f %.6f %.6f")
        for a in range(0, len(faces), FACE_BLOCK):
            np.savetxt(fh, faces[a:a + FACE_BLOCK] + 1, fmt="f %d %d %d")
    return n, len(faces)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("npz", type=Path)
    parser.add_argument("levels", type=int)
    parser.add_argument("frames", type=int)
    parser.add_argument("pc2", type=Path)
    parser.add_argument("obj", type=Path)
    args = parser.parse_args(argv)
    print(*write_point_cache_mesh(args.npz, args.levels, args.frames, args.pc2, args.obj))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
