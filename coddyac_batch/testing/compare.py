"""Comparisons tests need: faces as a multiset of oriented triangles, directories byte for byte."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def canonical_faces(faces) -> np.ndarray:
    """Faces rotated to their lexicographically smallest rotation (cyclic order, hence orientation,
    kept; faces with a repeated index included), then sorted: two face arrays describe the same
    oriented triangles iff these are equal."""
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if len(f) == 0:
        return f
    rotations = np.stack([np.roll(f, -k, axis=1) for k in range(3)], axis=1)  # (T, 3 rotations, 3)
    best = rotations[:, 0]
    for k in (1, 2):
        cand = rotations[:, k]
        smaller = (cand[:, 0] < best[:, 0]) | ((cand[:, 0] == best[:, 0]) & (
            (cand[:, 1] < best[:, 1]) | ((cand[:, 1] == best[:, 1]) & (cand[:, 2] < best[:, 2]))))
        best = np.where(smaller[:, None], cand, best)
    return best[np.lexsort(best.T[::-1])]


def same_oriented_faces(a, b) -> bool:
    ca, cb = canonical_faces(a), canonical_faces(b)
    return ca.shape == cb.shape and bool(np.array_equal(ca, cb))


def archive_bytes(path) -> dict:
    """Every file under a directory (an archive, a store, a frame directory), by relative path:
    two directories hold the same bytes iff these are equal."""
    root = Path(path)
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}
