"""A deterministic sample animation made by the project's own code (no external data).

Three components, so that the default ``make compress`` exercises what real data has: a torus
(closed, genus 1) that bends and twists, a waving flag with a hole (two boundary loops), and a
bouncing, squashing sphere (closed, genus 0).
"""

from __future__ import annotations

import numpy as np


def _grid_faces(rows: int, cols: int, wrap_rows: bool, wrap_cols: bool) -> np.ndarray:
    """Two triangles per cell of a rows x cols vertex grid, optionally wrapped (torus)."""
    r_end = rows if wrap_rows else rows - 1
    c_end = cols if wrap_cols else cols - 1
    i, j = np.meshgrid(np.arange(r_end), np.arange(c_end), indexing="ij")
    a = i * cols + j
    b = i * cols + (j + 1) % cols
    c = ((i + 1) % rows) * cols + j
    d = ((i + 1) % rows) * cols + (j + 1) % cols
    return np.concatenate([np.stack([a, b, d], -1).reshape(-1, 3),
                           np.stack([a, d, c], -1).reshape(-1, 3)])


def _torus(frames: np.ndarray, rows=40, cols=20):
    u = np.linspace(0, 2 * np.pi, rows, endpoint=False)[:, None]
    v = np.linspace(0, 2 * np.pi, cols, endpoint=False)[None, :]
    t = frames[:, None, None]
    big, small = 1.0, 0.35 * (1 + 0.15 * np.sin(2 * t + u))
    twist = v + 0.8 * np.sin(t) * np.cos(u)
    x = (big + small * np.cos(twist)) * np.cos(u)
    y = (big + small * np.cos(twist)) * np.sin(u)
    z = small * np.sin(twist) + 0.4 * np.sin(t) * np.cos(u)
    verts = np.stack([x, y, z], -1).reshape(len(frames), -1, 3)
    return verts, _grid_faces(rows, cols, True, True)


def _flag(frames: np.ndarray, rows=30, cols=40):
    i, j = np.meshgrid(np.arange(rows), np.arange(cols), indexing="ij")
    s, h = j / (cols - 1) * 2.0, i / (rows - 1) * 1.4
    t = frames[:, None, None]
    x = 3.0 + s * (1 - 0.05 * np.sin(t)) + 0 * t
    y = h + 0.05 * s * np.sin(3 * t - 4 * s)
    z = 0.25 * s * np.sin(2.5 * t - 3.0 * s + 0.5 * h)
    verts = np.stack([x, y, z], -1).reshape(len(frames), -1, 3)
    faces = _grid_faces(rows, cols, False, False)
    # Cut a hole: drop the faces of cells in a block in the middle.
    cell = lambda f: (f.min(axis=1) // cols, f.min(axis=1) % cols)  # noqa: E731
    r, c = cell(faces)
    keep = ~((r >= 10) & (r < 16) & (c >= 15) & (c < 24))
    return verts, faces[keep]


def _sphere(frames: np.ndarray, rows=24, cols=32):
    theta = np.linspace(0, np.pi, rows + 2)[1:-1][:, None]
    phi = np.linspace(0, 2 * np.pi, cols, endpoint=False)[None, :]
    t = frames[:, None]
    squash = 1 + 0.25 * np.sin(3 * t)
    ring = np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi),
                     np.cos(theta) * np.ones_like(phi)], -1).reshape(-1, 3)
    pts = np.concatenate([ring, [[0, 0, 1], [0, 0, -1]]])
    out = np.empty((len(frames), len(pts), 3))
    out[..., 0] = -3.0 + 0.6 * pts[:, 0] / np.sqrt(squash)
    out[..., 1] = 0.6 * pts[:, 1] / np.sqrt(squash)
    out[..., 2] = 0.6 * pts[:, 2] * squash + np.abs(np.sin(1.5 * t)) * 1.5
    body = _grid_faces(rows, cols, False, True)
    north, south = rows * cols, rows * cols + 1
    top = np.stack([np.full(cols, north), (np.arange(cols) + 1) % cols, np.arange(cols)], -1)
    bottom = np.stack([np.full(cols, south), (rows - 1) * cols + np.arange(cols),
                       (rows - 1) * cols + (np.arange(cols) + 1) % cols], -1)
    return out, np.concatenate([top, body, bottom])


def sample_animation(frames: int = 120) -> tuple[np.ndarray, np.ndarray]:
    """The sample: (frames, 2770, 3) float32 vertices and (5290, 3) int32 faces, the same every run."""
    times = np.linspace(0, 4 * np.pi, frames)
    parts = [_torus(times), _flag(times), _sphere(times)]
    verts, faces, offset = [], [], 0
    for v, f in parts:
        verts.append(v)
        faces.append(f + offset)
        offset += v.shape[1]
    return (np.concatenate(verts, axis=1).astype(np.float32),
            np.concatenate(faces).astype(np.int32))
