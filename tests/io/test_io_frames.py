"""Directories of OBJ / PLY frames: exact round trips, natural order, mismatches, atomic writes."""

from __future__ import annotations

import os

import numpy as np
import pytest

from coddyac_batch.errors import InputError, OutputExistsError
from coddyac_batch.io import Animation, list_frame_files, read_frames, write_frames
from coddyac_batch.io import frames as frames_module
from coddyac_batch.io.frames import natural_sort_key
from tests.io._io_helpers import assert_same_animation, messy_animation

TRI = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 1 2 3\nf 2 4 3\n"


def _input_error(path, starts, *fragments) -> str:
    with pytest.raises(InputError) as info:
        read_frames(path)
    msg = str(info.value)
    assert "\n" not in msg, msg
    assert msg.startswith(f"{os.fspath(starts)}: "), msg
    for fragment in fragments:
        assert fragment in msg, msg
    return msg


def _obj(vertices, faces) -> str:
    lines = [f"v {x!r} {y!r} {z!r}" for x, y, z in np.asarray(vertices, dtype=float).tolist()]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces]
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------------------------------
# round trips


@pytest.mark.parametrize("fmt", ["obj", "ply"])
def test_round_trip_exact(tmp_path, messy, fmt):
    out = tmp_path / "frames"
    names = write_frames(out, messy, fmt)
    assert names == [f"frame_{i:05d}.{fmt}" for i in range(messy.n_frames)]
    assert sorted(os.listdir(out)) == names
    assert sorted(os.listdir(tmp_path)) == ["frames"]  # no temporary left behind
    back = read_frames(out)
    # Bit-exact coordinates, unreferenced vertices 7, 8 kept, degenerate and duplicate faces
    # kept, same order: trimesh is loaded so that it merges and drops nothing.
    assert_same_animation(messy, back)
    assert back.source == os.fspath(out)


@pytest.mark.parametrize("fmt", ["obj", "ply"])
def test_round_trip_random_float32_bits(tmp_path, fmt):
    rng = np.random.default_rng(3)
    bits = rng.integers(0, 2**32, size=(2, 5000, 3), dtype=np.uint64).astype(np.uint32)
    v = bits.view(np.float32)
    v = np.ascontiguousarray(np.where(np.isfinite(v), v, np.float32(0.5)))
    anim = Animation(v, np.array([[0, 1, 2]], np.int64))
    write_frames(tmp_path / "f", anim, fmt)
    assert_same_animation(anim, read_frames(tmp_path / "f"))


def test_trimesh_defaults_would_drop_vertices(tmp_path):
    # Guards the reason for process=False, maintain_order=True: with trimesh's defaults the
    # unreferenced vertex is lost and the duplicate merged, so the reader must not use them.
    import trimesh

    v = np.array([[[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 1, 0], [7, 7, 7]]], np.float32)
    anim = Animation(v, np.array([[0, 1, 2], [0, 1, 3]], np.int64))
    write_frames(tmp_path / "f", anim, "obj")
    default = trimesh.load(tmp_path / "f" / "frame_00000.obj")
    assert len(default.vertices) < anim.n_vertices
    assert_same_animation(anim, read_frames(tmp_path / "f"))


def test_obj_texture_seams_do_not_split_vertices(tmp_path):
    d = tmp_path / "seams"
    d.mkdir()
    for i in range(2):
        (d / f"f{i}.obj").write_text(
            f"v 0 0 {i}\nv 1 0 0\nv 0 1 0\nv 1 1 0\n"
            "vt 0 0\nvt 1 0\nvt 0 1\nvt 1 1\nvt 0.5 0.5\nvn 0 0 1\n"
            "f 1/1/1 2/2/1 3/3/1\nf 2/5/1 4/4/1 3/3/1\n"
        )
    anim = read_frames(d)
    assert anim.n_vertices == 4
    np.testing.assert_array_equal(anim.faces, [[0, 1, 2], [1, 3, 2]])
    assert anim.vertices[1, 0, 2] == 1.0


def test_foreign_ascii_ply(tmp_path):
    d = tmp_path / "ply"
    d.mkdir()
    header = (
        "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\n"
        "property float z\nelement face 2\nproperty list uchar int vertex_indices\nend_header\n"
    )
    for i in range(3):
        body = f"0 0 {i}\n1 0 0\n0 1 0\n9 9 9\n3 0 1 2\n3 0 0 1\n"
        (d / f"mesh{i}.PLY").write_text(header + body)
    anim = read_frames(d)
    assert (anim.n_frames, anim.n_vertices) == (3, 4)  # vertex 3 unreferenced, kept
    np.testing.assert_array_equal(anim.faces, [[0, 1, 2], [0, 0, 1]])
    np.testing.assert_array_equal(anim.vertices[:, 0, 2], [0, 1, 2])


def test_read_does_not_modify(tmp_path, messy):
    write_frames(tmp_path / "f", messy, "ply")
    before = {p: (p.read_bytes(), p.stat().st_mtime_ns) for p in (tmp_path / "f").iterdir()}
    read_frames(tmp_path / "f")
    after = {p: (p.read_bytes(), p.stat().st_mtime_ns) for p in (tmp_path / "f").iterdir()}
    assert before == after


# ---------------------------------------------------------------------------------------------
# listing and order


def test_natural_sort_key():
    names = ["frame_10.obj", "frame_2.obj", "frame_1.obj", "Frame_3.obj", "frame_02.obj", "a.obj"]
    assert sorted(names, key=natural_sort_key) == [
        "a.obj", "frame_1.obj", "frame_02.obj", "frame_2.obj", "Frame_3.obj", "frame_10.obj",
    ]


def test_frames_read_in_natural_order(tmp_path):
    d = tmp_path / "seq"
    d.mkdir()
    for i in [1, 2, 10, 11, 100, 3]:
        v = np.array([[i, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32)
        (d / f"frame_{i}.obj").write_text(_obj(v, [[0, 1, 2]]))
    anim = read_frames(d)
    np.testing.assert_array_equal(anim.vertices[:, 0, 0], [1, 2, 3, 10, 11, 100])


def test_other_and_hidden_files_ignored(tmp_path):
    d = tmp_path / "seq"
    d.mkdir()
    for i in range(2):
        (d / f"frame_{i}.obj").write_text(TRI)
    (d / "material.mtl").write_text("newmtl x\n")
    (d / "README.txt").write_text("hi")
    (d / ".frame_9.obj").write_text("garbage")
    (d / "sub.obj").mkdir()
    files, fmt = list_frame_files(d)
    assert fmt == "obj" and [f.name for f in files] == ["frame_0.obj", "frame_1.obj"]
    assert read_frames(d).n_frames == 2


def test_many_frames_beyond_five_digits_sort():
    names = frames_module.frame_file_names(3, "obj")
    assert names == ["frame_00000.obj", "frame_00001.obj", "frame_00002.obj"]
    assert sorted(["frame_100000.obj", "frame_99999.obj"], key=natural_sort_key)[0] == (
        "frame_99999.obj"
    )


# ---------------------------------------------------------------------------------------------
# input errors


def test_missing_directory(tmp_path):
    _input_error(tmp_path / "nope", tmp_path / "nope", "no such directory")


def test_not_a_directory(tmp_path):
    (tmp_path / "x").write_text("")
    _input_error(tmp_path / "x", tmp_path / "x", "not a directory")


def test_no_frame_files(tmp_path):
    (tmp_path / "notes.txt").write_text("")
    _input_error(tmp_path, tmp_path, "no .obj or .ply frame files")


def test_mixed_formats(tmp_path):
    (tmp_path / "a.obj").write_text(TRI)
    (tmp_path / "b.ply").write_text("")
    _input_error(tmp_path, tmp_path, "mixes frame formats", "1 .obj", "1 .ply")


def test_vertex_count_differs(tmp_path):
    for i in range(3):
        extra = "v 5 5 5\n" if i == 2 else ""
        (tmp_path / f"frame_{i}.obj").write_text(TRI + extra)
    first = tmp_path / "frame_0.obj"
    _input_error(tmp_path, tmp_path / "frame_2.obj",
                 f"frame 2 has 5 vertices but the first frame {first} has 4")


def test_face_count_differs(tmp_path):
    (tmp_path / "frame_0.obj").write_text(TRI)
    (tmp_path / "frame_1.obj").write_text(TRI + "f 1 2 4\n")
    _input_error(tmp_path, tmp_path / "frame_1.obj", "frame 1 has 3 faces", "has 2")


def test_faces_differ(tmp_path):
    (tmp_path / "frame_0.obj").write_text(TRI)
    (tmp_path / "frame_10.obj").write_text(TRI)
    (tmp_path / "frame_2.obj").write_text(TRI.replace("f 2 4 3", "f 2 3 4"))
    _input_error(tmp_path, tmp_path / "frame_2.obj",
                 "frame 1: face 1 is (1, 2, 3) but in the first frame", "it is (1, 3, 2)")


def test_nan_in_a_frame_names_its_file(tmp_path):
    (tmp_path / "frame_0.obj").write_text(TRI)
    (tmp_path / "frame_1.obj").write_text(TRI.replace("v 1 1 0", "v 1 nan 0"))
    _input_error(tmp_path, tmp_path / "frame_1.obj", "frame 1, vertex 3: coordinate is NaN",
                 "axis y")


def test_face_out_of_range_in_ply(tmp_path):
    header = (
        "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
        "property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"
    )
    (tmp_path / "a.ply").write_text(header + "0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n")
    _input_error(tmp_path, tmp_path / "a.ply",
                 "face 0 refers to vertex 7 but the mesh has 3 vertices")


def test_garbage_frame_file(tmp_path):
    (tmp_path / "a.ply").write_text("this is not a ply file")
    _input_error(tmp_path, tmp_path / "a.ply", "cannot read PLY frame")


@pytest.mark.parametrize("text", ["", "# only a comment\n"])
def test_empty_frame(tmp_path, text):
    (tmp_path / "a.obj").write_text(text)
    _input_error(tmp_path, tmp_path / "a.obj", "no vertices")


def test_frame_without_faces(tmp_path):
    (tmp_path / "a.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n")
    _input_error(tmp_path, tmp_path / "a.obj", "field 'faces'", "zero faces")


def test_several_meshes_in_one_file(tmp_path):
    (tmp_path / "a.obj").write_text(
        "o one\nv 0 0 0\nv 1 0 0\nv 0 1 0\nusemtl m1\nf 1 2 3\n"
        "o two\nv 5 5 5\nv 0 0 1\nv 3 3 3\nusemtl m2\nf 4 5 6\n"
    )
    _input_error(tmp_path, tmp_path / "a.obj", "holds 2 separate meshes")


# ---------------------------------------------------------------------------------------------
# writing


def test_unknown_format(tmp_path, messy):
    with pytest.raises(ValueError, match="stl"):
        write_frames(tmp_path / "f", messy, "stl")
    assert os.listdir(tmp_path) == []


def test_output_exists_and_overwrite(tmp_path, messy):
    out = tmp_path / "f"
    out.mkdir()
    (out / "old.obj").write_text("x")
    with pytest.raises(OutputExistsError, match="exists"):
        write_frames(out, messy)
    assert os.listdir(out) == ["old.obj"]
    write_frames(out, messy, "ply", overwrite=True)
    assert sorted(os.listdir(out)) == [f"frame_{i:05d}.ply" for i in range(messy.n_frames)]
    assert sorted(os.listdir(tmp_path)) == ["f"]  # old directory removed, no temporaries
    assert_same_animation(messy, read_frames(out))


def _break_after_first_frame(monkeypatch, exc):
    real = frames_module._obj_bytes
    calls = []

    def flaky(vertices, face_text):
        calls.append(1)
        if len(calls) > 1:
            raise exc
        return real(vertices, face_text)

    monkeypatch.setattr(frames_module, "_obj_bytes", flaky)


def test_failed_write_leaves_no_output(tmp_path, messy, monkeypatch):
    _break_after_first_frame(monkeypatch, OSError("disk full"))
    with pytest.raises(OSError, match="disk full"):
        write_frames(tmp_path / "f", messy, "obj")
    assert os.listdir(tmp_path) == []


def test_interrupted_overwrite_keeps_old_output(tmp_path, monkeypatch):
    old = messy_animation(seed=1)
    write_frames(tmp_path / "f", old, "obj")
    _break_after_first_frame(monkeypatch, KeyboardInterrupt())
    with pytest.raises(KeyboardInterrupt):
        write_frames(tmp_path / "f", messy_animation(seed=2), "obj", overwrite=True)
    assert os.listdir(tmp_path) == ["f"]
    monkeypatch.undo()
    assert_same_animation(old, read_frames(tmp_path / "f"))


def test_write_needs_animation(tmp_path):
    with pytest.raises(TypeError):
        write_frames(tmp_path / "f", None)


def test_outputs_get_ordinary_permissions(tmp_path, messy):
    # The temporaries must not pass a private 0o700 / 0o600 mode on to the outputs.
    umask = os.umask(0o022)
    try:
        write_frames(tmp_path / "f", messy, "obj")
        from coddyac_batch.io import write_npz

        write_npz(tmp_path / "a.npz", messy)
    finally:
        os.umask(umask)
    assert (tmp_path / "f").stat().st_mode & 0o777 == 0o755
    assert (tmp_path / "a.npz").stat().st_mode & 0o777 == 0o644


@pytest.mark.parametrize("entry", ["notes.txt", "subdir"])
def test_overwrite_refuses_directory_with_other_content(tmp_path, messy, entry):
    out = tmp_path / "f"
    out.mkdir()
    (out / "frame_0.obj").write_text("x")
    if entry == "subdir":
        (out / entry).mkdir()
    else:
        (out / entry).write_text("keep")
    with pytest.raises(OutputExistsError, match=f"holds '{entry}'"):
        write_frames(out, messy, overwrite=True)
    assert sorted(os.listdir(out)) == sorted(["frame_0.obj", entry])
    assert os.listdir(tmp_path) == ["f"]


def test_overwrite_replaces_a_file(tmp_path, messy):
    (tmp_path / "f").write_text("x")
    write_frames(tmp_path / "f", messy, overwrite=True)
    assert_same_animation(messy, read_frames(tmp_path / "f"))
