"""The plain OBJ connectivity reader (io.mesh.read_obj_connectivity): the faces and vertex count
trimesh reads (the general path, its reference), block by block; anything not plain goes to it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import coddyac_batch.io.frame_major as frame_major
from coddyac_batch.errors import InputError
from coddyac_batch.io.faces_file import FacesFile
from coddyac_batch.io.mesh import load_mesh, read_obj_connectivity


def _plain_obj(draw_faces: np.ndarray, n_vertices: int, style: dict) -> bytes:
    """An OBJ of ``n_vertices`` v lines and the faces, written in one of the plain styles."""
    newline = "\r\n" if style["crlf"] else "\n"
    blank = "\t" if style["tabs"] else " "
    lines = ["# written by a test", ""]
    vertices = [f"v{blank}{k}.5 {-k} {k * 0.25:.6f}" for k in range(n_vertices)]
    faces = []
    for t, face in enumerate(draw_faces):
        if style["negative"] and t % 2:
            refs = [str(int(i) - n_vertices) for i in face]  # counted back from the last vertex
        else:
            refs = [str(int(i) + 1) for i in face]
        comment = "  # a face" if style["comments"] and t % 3 == 0 else ""
        faces.append("f" + blank + blank.join(refs) + comment)
    lines += vertices + (["s 1"] if style["smoothing"] else []) + faces
    text = newline.join(lines) + (newline if style["trailing_newline"] else "")
    return text.encode()


@st.composite
def plain_meshes(draw):
    n = draw(st.integers(3, 40))
    t = draw(st.integers(0, 60))
    faces = np.array(draw(st.lists(st.lists(st.integers(0, n - 1), min_size=3, max_size=3),
                                   min_size=t, max_size=t)), dtype=np.int64).reshape(-1, 3)
    style = draw(st.fixed_dictionaries({k: st.booleans() for k in (
        "crlf", "tabs", "negative", "comments", "smoothing", "trailing_newline")}))
    return faces, n, style, draw(st.sampled_from([9, 16, 33, 1 << 20]))


def _plain_file(tmp_path_factory, faces: np.ndarray, n_vertices: int, style: dict) -> Path:
    path = tmp_path_factory.mktemp("obj") / "plain.obj"
    path.write_bytes(_plain_obj(faces, n_vertices, style))
    return path


@settings(max_examples=60)
@given(plain_meshes())
def test_a_plain_file_reads_as_trimesh_reads_it_across_block_borders(tmp_path_factory, mesh):
    faces, n, style, block = mesh
    path = _plain_file(tmp_path_factory, faces, n, style)
    got = read_obj_connectivity(path, block)
    assert got is not None
    n_vertices, read = got
    # The truth is what was written; trimesh (the general path) must agree where it reads the
    # file: it reads no tabs (0 vertices) and no comment after a face (an error), both valid OBJ.
    assert n_vertices == n
    assert read.dtype == np.int64 and read.shape == (len(faces), 3)
    np.testing.assert_array_equal(read, faces)
    if len(faces) and not style["tabs"] and not style["comments"]:
        vertices, reference = load_mesh(path, "obj")
        assert len(vertices) == n
        np.testing.assert_array_equal(read, reference)


@pytest.mark.parametrize("text", [
    "v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nf 1/1 2/1 3/1\n",   # texture coordinates
    "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1//1 2//1 3//1\n",        # normals
    "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 1 2 4 3\n",       # a quad
    "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2\n",                    # two corners
    "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n",                  # index 0
    "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 -4\n",                 # before the first vertex
    "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3.0\n",                # not an integer
    "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 99999999999\n",        # beyond int32
    "o thing\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",         # an object
    "v 0 0 0\nv 1 0 0\nv 0 1 0\nl 1 2\n",                    # a line element
    "v 0 0 0\nv 1 0 0\nv 0 1 0\nfoo 1 2 3\n",                # a word it does not know
])
def test_anything_not_plain_goes_to_the_general_reader(tmp_path, text):
    path = tmp_path / "other.obj"
    path.write_text(text)
    assert read_obj_connectivity(path) is None


def test_a_missing_file_goes_to_the_general_reader_which_names_it(tmp_path):
    assert read_obj_connectivity(tmp_path / "none.obj") is None


def _faces_both_ways(path, n_points, monkeypatch):
    fast = frame_major.load_faces_mesh(path, n_points, "cache.pc2")
    with monkeypatch.context() as m:
        m.setattr(frame_major, "read_obj_connectivity", lambda path: None)
        general = frame_major.load_faces_mesh(path, n_points, "cache.pc2")
    return fast, general


def test_the_faces_of_a_point_cache_are_the_same_either_way(tmp_path, monkeypatch):
    rng = np.random.default_rng(3)
    faces = rng.integers(0, 50, size=(80, 3))
    path = tmp_path / "faces.obj"
    path.write_bytes(_plain_obj(faces, 50, dict(crlf=True, tabs=False, negative=True, comments=False,
                                                smoothing=True, trailing_newline=True)))
    (fast, fast_polygons), (general, general_polygons) = _faces_both_ways(path, 50, monkeypatch)
    np.testing.assert_array_equal(fast, general)
    assert fast.dtype == general.dtype and fast_polygons is None and general_polygons is None
    # a wrong count is the same one-line error, naming both files and both counts
    messages = []
    for reader in (read_obj_connectivity, lambda path: None):
        monkeypatch.setattr(frame_major, "read_obj_connectivity", reader)
        with pytest.raises(InputError) as caught:
            frame_major.load_faces_mesh(path, 51, "cache.pc2")
        messages.append(str(caught.value))
    assert messages[0] == messages[1] and "has 50 vertices" in messages[0] and "51 points" in messages[0]


@settings(max_examples=200)
@given(st.text(alphabet="vfs o#0123456789-/.\t\r\n", max_size=300), st.sampled_from([5, 17, 1 << 20]))
def test_any_text_is_read_or_handed_on_never_a_crash(tmp_path_factory, text, block):
    path = tmp_path_factory.mktemp("obj") / "any.obj"
    path.write_text(text)
    got = read_obj_connectivity(path, block)
    if got is not None:
        n_vertices, faces = got
        # a line ends at "\n" only (a lone "\r" is inside a line, as for Python's binary reads)
        assert n_vertices == sum(1 for line in text.split("\n") if line.lstrip(" \t").startswith(("v ", "v\t")))
        assert faces.shape[1:] == (3,) and (faces >= 0).all()


@settings(max_examples=30)
@given(plain_meshes())
def test_a_spooled_file_reads_the_same_faces(tmp_path_factory, mesh):
    faces, n, style, block = mesh
    path = _plain_file(tmp_path_factory, faces, n, style)
    n_vertices, spooled = read_obj_connectivity(path, block, spool_bytes=0)
    assert isinstance(spooled, FacesFile) and n_vertices == n and spooled.shape == (len(faces), 3)
    np.testing.assert_array_equal(np.asarray(spooled), faces)
    np.testing.assert_array_equal(np.concatenate([b for _, b in spooled.blocks(7)] or [faces]), faces)
    np.testing.assert_array_equal(spooled[2:5], faces[2:5])


def test_a_spooled_file_that_is_not_plain_goes_to_the_general_reader(tmp_path):
    path = tmp_path / "quad.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 1 2 3\nf 1 2 4 3\n")
    assert read_obj_connectivity(path, spool_bytes=0) is None


def test_a_spooled_faces_file_is_deleted_with_its_last_owner(tmp_path):
    import gc
    import os
    import pickle

    faces = FacesFile.spool([np.array([[0, 1, 2]]), np.array([[2, 1, 0]])])
    path = faces.path
    copy = pickle.loads(pickle.dumps(faces))  # what a worker receives: reads, never deletes
    np.testing.assert_array_equal(np.asarray(copy), [[0, 1, 2], [2, 1, 0]])
    del copy
    gc.collect()
    assert os.path.exists(path)
    del faces
    gc.collect()
    assert not os.path.exists(path)


def test_an_index_out_of_range_in_a_spooled_mesh_names_the_face(tmp_path, monkeypatch):
    from coddyac_batch.io import faces_file

    monkeypatch.setattr(faces_file, "READ_BLOCK_FACES", 2)
    path = tmp_path / "bad.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n" + "f 1 2 3\n" * 4 + "f 1 2 9\n")
    monkeypatch.setattr(frame_major, "read_obj_connectivity", lambda p: read_obj_connectivity(p, spool_bytes=0))
    with pytest.raises(InputError, match=r"bad\.obj: face 4 refers to vertex 8 but the mesh has 3 vertices"):
        frame_major.load_faces_mesh(path, 3, "cache.pc2")
