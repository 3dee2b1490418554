"""Polygon faces in and out: OBJ and PLY frame files (binary and ASCII) and .npz files with
``face_sizes`` read with every face's corners in their order, cut into triangles for coding;
the sinks write the polygons back; bad polygon input is one InputError naming the file and face."""

from __future__ import annotations

import numpy as np
import pytest

from coddyac_batch.errors import InputError
from coddyac_batch.io import Animation, open_sink, open_source, read_animation, write_animation
from coddyac_batch.io.mesh import read_mesh_file
from coddyac_batch.io.triangulate import triangulate
from coddyac_batch.testing.polygons import mixed_grid, quad_grid


def _animation(points, sizes, corners, frames: int = 3) -> Animation:
    t = np.arange(frames)[:, None, None]
    vertices = (points[None] + 0.01 * t).astype(np.float32)
    return Animation(vertices, triangulate(sizes, corners, vertices[0])[0], "test", (sizes, corners))


@pytest.fixture
def mixed():
    rng = np.random.default_rng(4)
    return _animation(*mixed_grid(6, 4, rng, "random"))


def _same_polygons(animation: Animation, sizes, corners):
    assert np.array_equal(animation.polygons[0], sizes) and np.array_equal(animation.polygons[1], corners)
    assert animation.polygons[0].dtype == np.int32 and animation.polygons[1].dtype == np.int64


@pytest.mark.parametrize("fmt", ["obj", "ply"])
def test_frame_directory_round_trip_keeps_every_polygon_in_order(tmp_path, mixed, fmt):
    write_animation(tmp_path / "frames", mixed, fmt)
    back = read_animation(tmp_path / "frames")
    _same_polygons(back, *mixed.polygons)
    np.testing.assert_array_equal(back.vertices, mixed.vertices)
    np.testing.assert_array_equal(back.faces, mixed.faces)  # the same cut of the same first frame


def test_npz_round_trip_and_layout(tmp_path, mixed):
    write_animation(tmp_path / "a.npz", mixed)
    with np.load(tmp_path / "a.npz") as data:
        assert set(data.files) == {"vertices", "faces", "face_sizes"}
        assert data["faces"].dtype == np.int32 and data["faces"].ndim == 1
        assert data["face_sizes"].dtype == np.int32
    back = read_animation(tmp_path / "a.npz")
    _same_polygons(back, *mixed.polygons)
    with open_source(tmp_path / "a.npz") as source:
        assert source.polygons is not None and np.array_equal(source.faces, mixed.faces)


def test_triangles_only_stay_as_before(tmp_path):
    """A triangle mesh writes no face_sizes, and a face_sizes of threes reads as triangles."""
    rng = np.random.default_rng(1)
    faces = rng.integers(0, 10, (12, 3))
    animation = Animation(rng.normal(size=(2, 10, 3)).astype(np.float32), faces)
    write_animation(tmp_path / "t.npz", animation)
    with np.load(tmp_path / "t.npz") as data:
        assert set(data.files) == {"vertices", "faces"} and data["faces"].shape == (12, 3)
    np.savez(tmp_path / "threes.npz", vertices=animation.vertices, faces=faces.ravel(), face_sizes=np.full(12, 3))
    back = read_animation(tmp_path / "threes.npz")
    assert back.polygons is None and np.array_equal(back.faces, faces)


def _obj(path, points, lines):
    path.write_text("".join(f"v {x} {y} {z}\n" for x, y, z in points) + "".join(f"{line}\n" for line in lines))
    return path


def test_obj_references_negative_textured_and_commented(tmp_path):
    points = [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0), (2, 0, 0)]
    path = _obj(tmp_path / "m.obj", points, ["vt 0 0", "o thing", "f 1/1/1 2/1/1 3/1/1 4/1/1 # a quad",
                                             "g other", "f -4 5 3", "usemtl x", "f 2//1 5//1 3//1"])
    mesh = read_mesh_file(path, "obj")
    assert mesh.faces is None
    assert mesh.polygons[0].tolist() == [4, 3, 3] and mesh.polygons[1].tolist() == [0, 1, 2, 3, 1, 4, 2, 1, 4, 2]
    np.testing.assert_array_equal(mesh.vertices, np.array(points, dtype=float))


def test_ascii_and_binary_ply_polygons(tmp_path, mixed):
    sizes, corners = mixed.polygons
    points = mixed.vertices[0]
    offsets = np.concatenate([[0], np.cumsum(sizes)])
    faces = [corners[offsets[k]:offsets[k + 1]] for k in range(len(sizes))]
    header = ["ply", "format ascii 1.0", f"element vertex {len(points)}", "property float x", "property float y",
              "property float z", "property float confidence", f"element face {len(sizes)}",
              "property list uchar int vertex_indices", "end_header"]
    body = [f"{x!r} {y!r} {z!r} 0.5" for x, y, z in points.tolist()] + \
        [" ".join(map(str, [len(f), *f.tolist()])) for f in faces]
    (tmp_path / "a.ply").write_text("\n".join(header + body) + "\n")
    mesh = read_mesh_file(tmp_path / "a.ply", "ply")
    assert np.array_equal(mesh.polygons[0], sizes) and np.array_equal(mesh.polygons[1], corners)
    np.testing.assert_array_equal(mesh.vertices, points.astype(np.float64))
    # Binary, big-endian, short counts: each face's list read in turn.
    binary = ["ply", "format binary_big_endian 1.0", f"element vertex {len(points)}", "property float x",
              "property float y", "property float z", f"element face {len(sizes)}",
              "property list ushort uint vertex_index", "end_header", ""]
    data = "\n".join(binary).encode() + points.astype(">f4").tobytes() + b"".join(
        np.array([len(f)], ">u2").tobytes() + f.astype(">u4").tobytes() for f in faces)
    (tmp_path / "b.ply").write_bytes(data)
    mesh = read_mesh_file(tmp_path / "b.ply", "ply")
    assert np.array_equal(mesh.polygons[0], sizes) and np.array_equal(mesh.polygons[1], corners)


@pytest.mark.parametrize("fmt", ["obj", "ply"])
def test_sinks_write_polygons(tmp_path, mixed, fmt):
    kind = {"obj": ("frames", "obj"), "ply": ("frames", "ply")}[fmt]
    with open_sink(tmp_path / kind[0], mixed.n_frames, mixed.n_vertices, mixed.faces, fmt=kind[1],
                   polygons=mixed.polygons) as sink:
        sink.write(0, mixed.n_frames, mixed.vertices)
    _same_polygons(read_animation(tmp_path / kind[0]), *mixed.polygons)
    with open_sink(tmp_path / "a.npz", mixed.n_frames, mixed.n_vertices, mixed.faces,
                   polygons=mixed.polygons) as sink:
        sink.write(0, mixed.n_frames, mixed.vertices)
    _same_polygons(read_animation(tmp_path / "a.npz"), *mixed.polygons)


def test_ply_faces_of_more_than_255_corners(tmp_path):
    t = np.linspace(0, 2 * np.pi, 300, endpoint=False)
    points = np.stack([np.cos(t), np.sin(t), 0 * t], axis=1)
    animation = _animation(points, np.array([300]), np.arange(300))
    write_animation(tmp_path / "big", animation, "ply")
    assert b"property list int int vertex_indices" in (tmp_path / "big" / "frame_00000.ply").read_bytes()
    _same_polygons(read_animation(tmp_path / "big"), *animation.polygons)


def test_a_sink_refuses_polygons_that_are_not_its_triangles(tmp_path, mixed):
    sizes, corners = mixed.polygons
    with pytest.raises(ValueError, match="not cut into"):
        open_sink(tmp_path / "a.npz", 1, mixed.n_vertices, mixed.faces[:-1], polygons=(sizes, corners))
    with pytest.raises(ValueError, match="face 0"):
        open_sink(tmp_path / "b.npz", 1, mixed.n_vertices, mixed.faces, polygons=(np.concatenate([[2], sizes[1:]]),
                                                                                     corners))


@pytest.mark.parametrize("case, message", [
    ("two corners", "face 1 has 2 corners"),
    ("out of range", "face 1 refers to vertex 99 but the mesh has 6 vertices"),
    ("negative", "face 0 refers to vertex -1"),
    ("sizes", "adds up to 9 corners but field 'faces' holds 8"),
    ("empty", "zero faces"),
    ("not flat", "expected a 1-D integer array"),
])
def test_bad_npz_polygons_name_the_file_and_face(tmp_path, case, message):
    vertices = np.zeros((2, 6, 3), np.float32)
    sizes, corners = np.array([4, 4]), np.array([0, 1, 2, 3, 2, 3, 4, 5])
    if case == "two corners":
        sizes, corners = np.array([4, 2]), corners[:6]
    elif case == "out of range":
        corners = np.where(np.arange(8) == 6, 99, corners)
    elif case == "negative":
        corners = np.where(np.arange(8) == 0, -1, corners)
    elif case == "sizes":
        sizes = np.array([4, 5])
    elif case == "empty":
        sizes, corners = np.zeros(0, int), np.zeros(0, int)
    else:
        corners = corners.reshape(2, 4)
    np.savez(tmp_path / "bad.npz", vertices=vertices, faces=corners, face_sizes=sizes)
    before = (tmp_path / "bad.npz").read_bytes()
    with pytest.raises(InputError, match=message) as info:
        read_animation(tmp_path / "bad.npz")
    assert str(tmp_path / "bad.npz") in str(info.value) and "\n" not in str(info.value)
    assert (tmp_path / "bad.npz").read_bytes() == before


def test_bad_obj_faces_name_the_line(tmp_path):
    points = [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)]
    (tmp_path / "f").mkdir()
    _obj(tmp_path / "f" / "frame_0.obj", points, ["f 1 2 3 4", "f 1 x 3 4"])
    with pytest.raises(InputError, match=r"frame_0.obj: line 6: face 1 has a vertex reference"):
        read_animation(tmp_path / "f")
    _obj(tmp_path / "f" / "frame_0.obj", points, ["f 1 2 3 4", "f 1 2"])
    with pytest.raises(InputError, match="face 1 has 2 corners"):
        read_animation(tmp_path / "f")
    _obj(tmp_path / "f" / "frame_0.obj", points, ["f 1 2 3 4", "f 1 2 3 0"])
    with pytest.raises(InputError, match="refers to a vertex before the first"):
        read_animation(tmp_path / "f")


def test_frames_whose_polygons_differ_are_refused(tmp_path):
    points, sizes, corners = quad_grid(3, 2)
    animation = _animation(points, sizes, corners)
    write_animation(tmp_path / "f", animation, "obj")
    text = (tmp_path / "f" / "frame_00002.obj").read_text().splitlines()
    faces = [i for i, line in enumerate(text) if line.startswith("f ")]
    words = text[faces[3]].split()
    text[faces[3]] = " ".join([words[0], *words[2:], words[1]])  # face 3 starts at its second corner
    (tmp_path / "f" / "frame_00002.obj").write_text("\n".join(text) + "\n")
    with pytest.raises(InputError, match="frame 2: face 3 is .* but in the first frame"):
        read_animation(tmp_path / "f")
    triangles = Animation(animation.vertices, animation.faces, "t")
    write_animation(tmp_path / "t", triangles, "obj")
    (tmp_path / "t" / "frame_00001.obj").write_bytes((tmp_path / "f" / "frame_00001.obj").read_bytes())
    with pytest.raises(InputError, match="frame 1 has polygons but the first frame .* has triangles only"):
        read_animation(tmp_path / "t")


def test_a_point_cache_takes_the_polygons_of_its_faces_mesh(tmp_path, mixed):
    from coddyac_batch.io import write_pc2
    write_pc2(tmp_path / "a.pc2", mixed.vertices)
    write_animation(tmp_path / "mesh", Animation(mixed.vertices[:1], mixed.faces, "m", mixed.polygons), "obj")
    with open_source(tmp_path / "a.pc2", faces=tmp_path / "mesh" / "frame_00000.obj") as source:
        _same_polygons(source, *mixed.polygons)
        np.testing.assert_array_equal(source.faces, mixed.faces)
    triangles = tmp_path / "t.obj"
    write_animation(tmp_path / "tri", Animation(mixed.vertices[:1], mixed.faces, "m"), "obj")
    (tmp_path / "tri" / "frame_00000.obj").rename(triangles)
    with open_source(tmp_path / "a.pc2", faces=triangles) as source:
        assert source.polygons is None and np.array_equal(source.faces, mixed.faces)
