"""Shared helpers of the io tests (a uniquely named module: other stages have conftests too)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from coddyac_batch.io import Animation

#: ../shared/data relative to the repository root.
DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data"


def messy_animation(frames: int = 4, seed: int = 0) -> Animation:
    """A small animation with the defects the readers and writers must keep as they are.

    Vertices 7 and 8 are unreferenced, vertex 6 is referenced by a degenerate face only; faces
    include duplicates, a flipped duplicate and repeated-index faces. Coordinates cover awkward
    float32 values (negative zero, subnormals, the largest finite float32, many digits).
    """
    rng = np.random.default_rng(seed)
    v = (rng.standard_normal((frames, 9, 3)) * 1000).astype(np.float32)
    v[0, 0] = [-0.0, np.float32(1e-45), np.finfo(np.float32).max]
    v[0, 1] = [np.finfo(np.float32).tiny, -np.finfo(np.float32).max, np.float32(0.1)]
    v[1, 7] = [np.float32(1 / 3), np.float32(-2 / 3), np.float32(1e-38)]
    faces = np.array(
        [
            [0, 1, 2],
            [1, 2, 3],
            [0, 1, 2],  # duplicate
            [2, 1, 0],  # flipped duplicate
            [3, 4, 5],
            [4, 4, 5],  # repeated index
            [6, 6, 6],  # fully degenerate, vertex 6 referenced only here
        ],
        dtype=np.int64,
    )
    return Animation(np.ascontiguousarray(v), faces, "<test>")


def assert_same_animation(a: Animation, b: Animation) -> None:
    """Bit-exact coordinates (-0.0 included), identical faces in the same order."""
    assert a.vertices.shape == b.vertices.shape
    assert b.vertices.dtype == np.float32 and b.faces.dtype == np.int64
    np.testing.assert_array_equal(a.vertices.view(np.uint32), b.vertices.view(np.uint32))
    np.testing.assert_array_equal(a.faces, b.faces)


def bits_equal(a, b):
    """Float32 arrays equal bit for bit (NaN patterns, -0 and subnormals included)."""
    assert a.shape == b.shape and b.dtype == np.float32
    np.testing.assert_array_equal(np.asarray(a, np.float32).view(np.uint32), b.view(np.uint32))


def input_error(call, path, *fragments, separator: str = ": ") -> str:
    """The one-line InputError ``call()`` raises, starting with ``path`` and naming ``fragments``."""
    import os

    import pytest

    from coddyac_batch.errors import InputError
    with pytest.raises(InputError) as info:
        call()
    msg = str(info.value)
    assert "\n" not in msg, msg
    assert msg.startswith(f"{os.fspath(path)}{separator}"), msg
    for fragment in fragments:
        assert fragment in msg, msg
    return msg


def edit_store_header(path, **changes) -> None:
    """Set (or, given None, remove) fields of a trajectory store's ``coddyac_store`` header."""
    import zarr

    group = zarr.open_group(str(path), mode="r+")
    header = dict(group.attrs["coddyac_store"])
    for key, value in changes.items():
        if value is None:
            header.pop(key)
        else:
            header[key] = value
    group.attrs["coddyac_store"] = header


def write_rest_mdd(path, vertices: np.ndarray) -> None:
    """An MDD of ``vertices`` (F, V, 3) with a rest frame: the file holds F + 1 frames of points
    (the first a rest pose of all 3.0) while its header says F frames and lists F times."""
    from coddyac_batch.io import write_mdd

    frames, n, _ = vertices.shape
    rest = np.full((1, n, 3), 3.0, np.float32)
    write_mdd(path, np.concatenate([rest, vertices]))
    data = bytearray(Path(path).read_bytes())
    data[0:4] = frames.to_bytes(4, "big")
    del data[8 + 4 * frames: 8 + 4 * (frames + 1)]
    Path(path).write_bytes(bytes(data))
