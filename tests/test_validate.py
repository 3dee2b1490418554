"""Input validation: every rejection, with the named file / frame / vertex / face / field."""

from __future__ import annotations

import numpy as np
import pytest

from coddyac_batch.common.validate import (
    validate_animation,
    validate_compatible_frames,
    validate_faces,
    validate_vertices,
)
from coddyac_batch.errors import InputError

SRC = "data/walk.npz"


def _mesh(frames=5, vertices=20, seed=0):
    rng = np.random.default_rng(seed)
    v = rng.standard_normal((frames, vertices, 3)).astype(np.float32)
    f = np.array([[0, 1, 2], [1, 2, 3], [2, 3, 4], [0, 2, 4]], dtype=np.int64)
    return v, f


def _raises(vertices, faces, *fragments, source=SRC, **kw) -> str:
    with pytest.raises(InputError) as info:
        validate_animation(vertices, faces, source, **kw)
    msg = str(info.value)
    assert "\n" not in msg, msg
    assert msg.startswith(source + ": "), msg
    for fragment in fragments:
        assert fragment in msg, msg
    return msg


# ---------------------------------------------------------------------------------------------
# vertices


def test_vertices_wrong_shape_2d():
    _, f = _mesh()
    _raises(
        np.zeros((10, 5), np.float32),
        f,
        "field 'vertices' has shape (10, 5), expected (frames, vertices, 3)",
    )


@pytest.mark.parametrize("shape", [(4, 6, 2), (4, 6, 4), (4, 6, 3, 1), (12,)])
def test_vertices_wrong_shape(shape):
    _, f = _mesh()
    text = "(" + ", ".join(map(str, shape)) + ("," if len(shape) == 1 else "") + ")"
    _raises(np.zeros(shape, np.float32), f, "field 'vertices'", f"shape {text}")


def test_vertices_zero_frames():
    _, f = _mesh()
    _raises(np.zeros((0, 5, 3), np.float32), f, "field 'vertices'", "zero frames")


def test_vertices_zero_vertices():
    _, f = _mesh()
    _raises(np.zeros((3, 0, 3), np.float32), f, "field 'vertices'", "zero vertices")


@pytest.mark.parametrize("dtype", [object, np.complex64, bool, "U3"])
def test_vertices_bad_dtype(dtype):
    _, f = _mesh()
    _raises(np.zeros((2, 5, 3), dtype=dtype), f, "field 'vertices'", "dtype")


def test_vertices_ragged_list():
    _, f = _mesh()
    _raises([[[0, 0, 0]], [[0, 0, 0], [1, 1, 1]]], f, "field 'vertices'")


def test_nan_coordinate_names_frame_and_vertex():
    v, f = _mesh(frames=5, vertices=20)
    v[3, 17, 1] = np.nan
    _raises(v, f, "frame 3, vertex 17: coordinate is NaN", "axis y")


@pytest.mark.parametrize("value,sign", [(np.inf, "+inf"), (-np.inf, "-inf")])
def test_infinite_coordinate(value, sign):
    v, f = _mesh()
    v[4, 2, 0] = value
    _raises(v, f, "frame 4, vertex 2: coordinate is infinite", sign, "axis x")


def test_first_bad_coordinate_is_reported():
    v, f = _mesh()
    v[2, 9, 2] = np.nan
    v[2, 3, 0] = np.inf
    v[4, 0, 0] = np.nan
    _raises(v, f, "frame 2, vertex 3: coordinate is infinite")


def test_float64_overflowing_float32():
    v, f = _mesh()
    v = v.astype(np.float64)
    v[1, 5, 2] = 1e39
    _raises(v, f, "frame 1, vertex 5", "overflows float32", "1e+39", "axis z")


def test_frame_names_used_in_message():
    v, f = _mesh(frames=3)
    v[2, 7, 0] = np.nan
    names = [f"dir/frame_{i}.obj" for i in range(3)]
    msg = _raises(v, f, "frame 2, vertex 7: coordinate is NaN", source="dir/frame_2.obj",
                  frame_names=names)
    assert msg.startswith("dir/frame_2.obj: ")


def test_vertices_helper_returns_float32_c_contiguous():
    v, _ = _mesh()
    fortran = np.asfortranarray(v.astype(np.float64))
    out = validate_vertices(fortran, SRC)
    assert out.dtype == np.float32 and out.flags.c_contiguous
    np.testing.assert_array_equal(out, v)
    ints = validate_vertices(np.arange(2 * 4 * 3).reshape(2, 4, 3), SRC)
    assert ints.dtype == np.float32


# ---------------------------------------------------------------------------------------------
# faces


@pytest.mark.parametrize("shape", [(4, 4), (4, 2), (12,), (2, 2, 3)])
def test_faces_not_triangles(shape):
    v, _ = _mesh()
    text = "(" + ", ".join(map(str, shape)) + ("," if len(shape) == 1 else "") + ")"
    _raises(v, np.zeros(shape, np.int64), "field 'faces'", f"shape {text}",
            "only triangle faces are supported")


def test_faces_empty_mesh():
    v, _ = _mesh()
    _raises(v, np.zeros((0, 3), np.int64), "field 'faces'", "zero faces", "empty mesh")


@pytest.mark.parametrize("dtype", [np.float32, np.float64, bool, object])
def test_faces_non_integer_dtype(dtype):
    v, f = _mesh()
    _raises(v, f.astype(dtype), "field 'faces'", "dtype", "expected integer")


def test_face_index_too_large():
    rng = np.random.default_rng(1)
    v = rng.standard_normal((2, 800, 3)).astype(np.float32)
    f = rng.integers(0, 800, size=(30, 3))
    f[12, 1] = 900
    f[20, 0] = 1000
    _raises(v, f, "face 12 refers to vertex 900 but the mesh has 800 vertices")


def test_face_index_equal_to_vertex_count():
    v, f = _mesh(vertices=20)
    f[2, 2] = 20
    _raises(v, f, "face 2 refers to vertex 20 but the mesh has 20 vertices")


def test_face_index_negative():
    v, f = _mesh()
    f[3, 0] = -1
    _raises(v, f, "face 3 refers to vertex -1", "negative")


def test_face_index_uint64_huge_does_not_wrap():
    v, f = _mesh()
    f = f.astype(np.uint64)
    f[1, 2] = np.uint64(2**64 - 1)
    _raises(v, f, f"face 1 refers to vertex {2**64 - 1} but the mesh has 20 vertices")


def test_first_bad_face_is_reported():
    v, f = _mesh(vertices=20)
    f[1, 2] = -5
    f[0, 1] = 25
    _raises(v, f, "face 0 refers to vertex 25")


# ---------------------------------------------------------------------------------------------
# what is valid


def test_valid_messy_mesh_passes_and_is_canonical():
    v, _ = _mesh(frames=3, vertices=10)
    faces = np.array(
        [
            [0, 1, 2],
            [0, 1, 2],  # duplicate
            [2, 1, 0],  # flipped duplicate
            [3, 3, 4],  # degenerate (repeated index)
            [5, 5, 5],  # fully degenerate
        ],
        dtype=np.int32,
    )  # vertices 6..9 unreferenced
    out_v, out_f = validate_animation(v, faces, SRC)
    assert out_v.dtype == np.float32 and out_v.shape == (3, 10, 3) and out_v.flags.c_contiguous
    assert out_f.dtype == np.int64 and out_f.flags.c_contiguous
    np.testing.assert_array_equal(out_f, faces)
    np.testing.assert_array_equal(out_v, v)


def test_single_frame_single_vertex_valid():
    v = np.zeros((1, 1, 3), np.float32)
    _, f = validate_animation(v, [[0, 0, 0]], SRC)
    assert f.shape == (1, 3)


def test_validate_faces_direct():
    out = validate_faces(np.array([[0, 1, 2]], dtype=np.uint8), 3, SRC)
    assert out.dtype == np.int64


# ---------------------------------------------------------------------------------------------
# frame compatibility


def _compatible(**kw):
    f = np.array([[0, 1, 2], [1, 2, 3]], dtype=np.int64)
    args = dict(
        reference_vertex_count=4,
        reference_faces=f,
        vertex_count=4,
        faces=f.copy(),
        source="d/frame_7.obj",
        frame=7,
        reference="d/frame_0.obj",
    )
    args.update(kw)
    with pytest.raises(InputError) as info:
        validate_compatible_frames(**args)
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith("d/frame_7.obj: frame 7")
    assert "d/frame_0.obj" in msg
    return msg


def test_compatible_frames_ok():
    f = np.array([[0, 1, 2]])
    validate_compatible_frames(3, f, 3, f.copy(), source="a", frame=1, reference="b")


def test_compatible_frames_vertex_count():
    msg = _compatible(vertex_count=5)
    assert "has 5 vertices but the first frame d/frame_0.obj has 4" in msg


def test_compatible_frames_face_count():
    msg = _compatible(faces=np.array([[0, 1, 2]]))
    assert "has 1 faces but the first frame d/frame_0.obj has 2" in msg


def test_compatible_frames_face_differs():
    msg = _compatible(faces=np.array([[0, 1, 2], [1, 3, 2]]))
    assert "face 1 is (1, 3, 2) but in the first frame d/frame_0.obj it is (1, 2, 3)" in msg
