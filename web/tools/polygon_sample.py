"""An animated mesh of polygons for the JavaScript decoder's tests (no shared data set has
polygons): a jittered grid of quads, pentagons, hexagons and triangles
(coddyac_batch.testing.polygons.mixed_grid) beside a quad sphere, half of the polygons starting at
a random corner, under a travelling wave.

    python web/tools/polygon_sample.py OUT.npz [--cells N] [--frames F]
"""

from __future__ import annotations

import argparse
import sys

import numpy as np


def main(argv=None) -> int:
    from coddyac_batch.testing.polygons import mixed_grid, quad_sphere

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("out")
    parser.add_argument("--cells", type=int, default=120, help="grid cells a side (even)")
    parser.add_argument("--frames", type=int, default=60)
    args = parser.parse_args(argv)
    rng = np.random.default_rng(28)
    points, sizes, corners = mixed_grid(args.cells, args.cells, rng, start="random")
    ball, ball_sizes, ball_corners = quad_sphere(max(2, args.cells // 6), start="consistent")
    ball = ball * (args.cells / 6) + [args.cells / 2, args.cells / 2, args.cells / 3]
    corners = np.concatenate([corners, ball_corners + len(points)])
    sizes = np.concatenate([sizes, ball_sizes])
    points = np.concatenate([points, ball])
    t = np.arange(args.frames)[:, None]
    x, y = points[:, 0][None], points[:, 1][None]
    frames = np.repeat(points[None], args.frames, axis=0)
    frames[:, :, 2] += 2.0 * np.sin(0.15 * x + 0.2 * t) * np.cos(0.1 * y - 0.1 * t)
    frames[:, :, 0] += 0.5 * np.sin(0.05 * t + 0.02 * y)
    np.savez(args.out, vertices=frames.astype(np.float32), faces=corners.astype(np.int32),
             face_sizes=sizes.astype(np.int32))
    print(f"{args.out}: {args.frames} frames x {len(points)} vertices, {len(sizes)} polygons")
    return 0


if __name__ == "__main__":
    sys.exit(main())
