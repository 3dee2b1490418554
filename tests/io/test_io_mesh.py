"""The numpy reader of plain binary triangle PLY files against trimesh, which reads every
other mesh file (and would read these the same way)."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from coddyac_batch.io import mesh as mesh_io


def _trimesh_read(path):
    scene = trimesh.load_scene(str(path), file_type="ply", process=False, maintain_order=True, fix_texture=False)
    (geometry,) = scene.geometry.values()
    return np.asarray(geometry.vertices), np.asarray(geometry.faces, dtype=np.int64)


def _ply(path, vertices, faces, *, order="<", extra=(), count="uchar", index="int", index_name="vertex_indices",
         elements_after="", comments=("made by hand",)):
    """A binary PLY written by hand: x y z float (and ``extra`` float properties), faces as one list."""
    lines = ["ply", f"format {'binary_little_endian' if order == '<' else 'binary_big_endian'} 1.0",
             *[f"comment {c}" for c in comments], f"element vertex {len(vertices)}",
             "property float x", "property float y", "property float z", *[f"property float {e}" for e in extra],
             f"element face {len(faces)}", f"property list {count} {index} {index_name}"]
    body = b""
    columns = np.column_stack([vertices, np.arange(len(vertices) * len(extra)).reshape(len(vertices), len(extra))])
    body += np.ascontiguousarray(columns, dtype=order + "f4").tobytes()
    codes = {"uchar": "u1", "int": "i4", "uint": "u4", "ushort": "u2", "char": "i1"}
    for face in faces:
        body += np.array([len(face)], dtype=order + codes[count]).tobytes()
        body += np.asarray(face, dtype=order + codes[index]).tobytes()
    header = "\n".join(lines + ([elements_after] if elements_after else []) + ["end_header"]) + "\n"
    path.write_bytes(header.encode() + body)
    return path


@pytest.fixture
def triangles():
    rng = np.random.default_rng(3)
    vertices = rng.standard_normal((40, 3)).astype(np.float32)
    faces = rng.integers(0, 40, (70, 3))
    return vertices, faces


@pytest.mark.parametrize("options", [{}, {"order": ">"}, {"extra": ("nx", "ny", "nz")}, {"count": "int"},
                                     {"index": "uint"}, {"index_name": "vertex_index"}, {"comments": ()}])
def test_plain_binary_ply_is_read_by_numpy_as_trimesh_reads_it(tmp_path, triangles, options):
    path = _ply(tmp_path / "m.ply", *triangles, **options)
    assert mesh_io._plain_binary_ply(path) is not None
    vertices, faces = mesh_io.load_mesh(path, "ply")
    want_vertices, want_faces = _trimesh_read(path)
    assert vertices.dtype == want_vertices.dtype and faces.dtype == want_faces.dtype
    np.testing.assert_array_equal(vertices, want_vertices)
    np.testing.assert_array_equal(faces, want_faces)


def test_trimeshs_own_binary_ply_takes_the_fast_path(tmp_path, triangles):
    path = tmp_path / "t.ply"
    trimesh.Trimesh(*triangles, process=False).export(path)
    assert mesh_io._plain_binary_ply(path) is not None
    for got, want in zip(mesh_io.load_mesh(path, "ply"), _trimesh_read(path)):
        np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("case", ["quads", "mixed", "ascii", "extra element", "truncated", "trailing", "no faces"])
def test_other_ply_files_go_to_trimesh(tmp_path, triangles, case):
    vertices, faces = triangles
    path = tmp_path / "m.ply"
    if case == "quads":
        _ply(path, vertices, [[0, 1, 2, 3], [4, 5, 6, 7]])
    elif case == "mixed":
        _ply(path, vertices, [[0, 1, 2], [3, 4, 5, 6], [7, 8, 9]])
    elif case == "ascii":
        trimesh.Trimesh(vertices, faces, process=False).export(path, encoding="ascii")
    elif case == "extra element":
        _ply(path, vertices, faces, elements_after="element edge 0\nproperty int vertex1\nproperty int vertex2")
    elif case in ("truncated", "trailing"):
        _ply(path, vertices, faces)
        data = path.read_bytes()
        path.write_bytes(data[:-5] if case == "truncated" else data + b"\0")
    else:
        _ply(path, vertices, [])
    assert mesh_io._plain_binary_ply(path) is None
