"""NPZ reader and writer: round trip, every InputError, atomic writes."""

from __future__ import annotations

import os
import zipfile

import numpy as np
import pytest

from coddyac_batch.errors import InputError, OutputExistsError
from coddyac_batch.io import Animation, read_npz, write_npz
from coddyac_batch.io import npz as npz_module
from tests.io._io_helpers import DATA, assert_same_animation, messy_animation


def _input_error(path, *fragments) -> str:
    with pytest.raises(InputError) as info:
        read_npz(path)
    msg = str(info.value)
    assert "\n" not in msg, msg
    assert msg.startswith(f"{os.fspath(path)}: "), msg
    for fragment in fragments:
        assert fragment in msg, msg
    return msg


def _savez(path, **arrays):
    with open(path, "wb") as fh:
        np.savez(fh, **arrays)
    return path


def test_round_trip_exact(tmp_path, messy):
    out = tmp_path / "anim.npz"
    write_npz(out, messy)
    back = read_npz(out)
    assert_same_animation(messy, back)
    assert back.source == os.fspath(out)
    with np.load(out) as z:  # the evaluation-data layout
        assert z["vertices"].dtype == np.float32
        assert z["faces"].dtype == np.int32


def test_write_compressed(tmp_path, messy):
    out = tmp_path / "anim.npz"
    write_npz(out, messy, compress=True)
    assert_same_animation(messy, read_npz(out))


def test_path_used_as_given(tmp_path, messy):
    out = tmp_path / "sub" / "dir" / "anim.data"  # no .npz appended, parents created
    write_npz(out, messy)
    assert sorted(os.listdir(out.parent)) == ["anim.data"]
    assert_same_animation(messy, read_npz(out))


def test_read_does_not_modify(tmp_path, messy):
    out = tmp_path / "anim.npz"
    write_npz(out, messy)
    before = (out.read_bytes(), os.stat(out).st_mtime_ns)
    read_npz(out)
    assert (out.read_bytes(), os.stat(out).st_mtime_ns) == before
    assert sorted(os.listdir(tmp_path)) == ["anim.npz"]


def test_float64_and_int32_inputs_canonicalised(tmp_path):
    v = np.random.default_rng(0).standard_normal((2, 3, 3))
    path = _savez(tmp_path / "a.npz", vertices=v, faces=np.array([[0, 1, 2]], np.int32))
    anim = read_npz(path)
    assert anim.vertices.dtype == np.float32 and anim.faces.dtype == np.int64
    np.testing.assert_array_equal(anim.vertices, v.astype(np.float32))


def test_extra_arrays_ignored(tmp_path, messy):
    path = _savez(tmp_path / "a.npz", vertices=messy.vertices, faces=messy.faces,
                  times=np.arange(4.0))
    assert_same_animation(messy, read_npz(path))


# ---------------------------------------------------------------------------------------------
# input errors


def test_missing_file(tmp_path):
    _input_error(tmp_path / "nope.npz", "no such file")


def test_directory(tmp_path):
    _input_error(tmp_path, "is a directory")


def test_not_a_zip(tmp_path):
    path = tmp_path / "a.npz"
    path.write_text("v 0 0 0\n")
    _input_error(path, "not an .npz (zip) archive")


def test_empty_file(tmp_path):
    path = tmp_path / "a.npz"
    path.write_bytes(b"")
    _input_error(path, "not an .npz (zip) archive")


def test_npy_file(tmp_path):
    path = tmp_path / "a.npz"
    with open(path, "wb") as fh:
        np.save(fh, np.zeros((2, 3, 3), np.float32))
    _input_error(path, "single .npy array", "'vertices'", "'faces'")


def test_truncated_archive(tmp_path, messy):
    path = tmp_path / "a.npz"
    write_npz(path, messy)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    _input_error(path, "not a readable .npz archive")


def test_corrupt_member(tmp_path, messy):
    path = tmp_path / "a.npz"
    write_npz(path, messy)
    data = bytearray(path.read_bytes())
    with zipfile.ZipFile(path) as z:
        info = z.getinfo("vertices.npy")
    # Flip a byte inside the stored member data (past its local header and the .npy header).
    data[info.header_offset + 30 + len(info.filename) + 200] ^= 0xFF
    path.write_bytes(bytes(data))
    _input_error(path, "field 'vertices' cannot be read")


@pytest.mark.parametrize("missing", ["vertices", "faces"])
def test_missing_field(tmp_path, messy, missing):
    arrays = {"vertices": messy.vertices, "faces": messy.faces, "other": np.zeros(1)}
    del arrays[missing]
    path = _savez(tmp_path / "a.npz", **arrays)
    msg = _input_error(path, f"field '{missing}' is missing")
    assert "'other'" in msg  # says what the archive does hold


def test_empty_archive(tmp_path):
    path = tmp_path / "a.npz"
    zipfile.ZipFile(path, "w").close()
    _input_error(path, "field 'vertices' is missing", "holds nothing")


def test_pickled_field_not_loaded(tmp_path, messy):
    path = _savez(tmp_path / "a.npz", vertices=np.array([object()], dtype=object),
                  faces=messy.faces)
    _input_error(path, "field 'vertices' cannot be read")


def test_validation_errors_name_file(tmp_path, messy):
    v = messy.vertices.copy()
    v[2, 5, 1] = np.nan
    path = _savez(tmp_path / "a.npz", vertices=v, faces=messy.faces)
    _input_error(path, "frame 2, vertex 5: coordinate is NaN")

    path = _savez(tmp_path / "b.npz", vertices=messy.vertices[0], faces=messy.faces)
    _input_error(path, "field 'vertices' has shape (9, 3), expected (frames, vertices, 3)")

    path = _savez(tmp_path / "c.npz", vertices=messy.vertices, faces=np.zeros((3, 4), np.int64))
    _input_error(path, "field 'faces' has shape (3, 4)", "only triangle faces")

    bad = messy.faces.copy()
    bad[4, 2] = 9
    path = _savez(tmp_path / "d.npz", vertices=messy.vertices, faces=bad)
    _input_error(path, "face 4 refers to vertex 9 but the mesh has 9 vertices")

    path = _savez(tmp_path / "e.npz", vertices=messy.vertices, faces=messy.faces.astype(float))
    _input_error(path, "field 'faces' has dtype float64")


# ---------------------------------------------------------------------------------------------
# writing


def test_output_exists(tmp_path, messy):
    out = tmp_path / "a.npz"
    out.write_bytes(b"keep")
    with pytest.raises(OutputExistsError, match="a.npz"):
        write_npz(out, messy)
    assert out.read_bytes() == b"keep"
    write_npz(out, messy, overwrite=True)
    assert_same_animation(messy, read_npz(out))
    assert sorted(os.listdir(tmp_path)) == ["a.npz"]


def test_output_exists_as_directory(tmp_path, messy):
    (tmp_path / "a.npz").mkdir()
    with pytest.raises(OutputExistsError, match="directory"):
        write_npz(tmp_path / "a.npz", messy, overwrite=True)


def test_failed_write_leaves_nothing(tmp_path, messy, monkeypatch):
    def broken(fh, **arrays):
        fh.write(b"PK\x03\x04 partial")
        raise OSError("disk full")

    monkeypatch.setattr(npz_module.np, "savez", broken)
    out = tmp_path / "a.npz"
    with pytest.raises(OSError, match="disk full"):
        write_npz(out, messy)
    assert os.listdir(tmp_path) == []


def test_failed_overwrite_keeps_old(tmp_path, messy, monkeypatch):
    out = tmp_path / "a.npz"
    write_npz(out, messy)
    old = out.read_bytes()

    def broken(fh, **arrays):
        raise KeyboardInterrupt

    monkeypatch.setattr(npz_module.np, "savez", broken)
    with pytest.raises(KeyboardInterrupt):
        write_npz(out, messy_animation(seed=5), overwrite=True)
    assert out.read_bytes() == old
    assert os.listdir(tmp_path) == ["a.npz"]


def test_write_needs_animation(tmp_path):
    with pytest.raises(TypeError):
        write_npz(tmp_path / "a.npz", {"vertices": 1})


def test_animation_invariants():
    a = Animation(np.asfortranarray(np.ones((2, 3, 3))), np.zeros((1, 3), np.int32))
    assert a.vertices.dtype == np.float32 and a.vertices.flags.c_contiguous
    assert a.faces.dtype == np.int64 and a.faces.flags.c_contiguous
    v = np.zeros((2, 3, 3), np.float32)
    f = np.zeros((1, 3), np.int64)
    a = Animation(v, f)
    assert a.vertices is v and a.faces is f  # canonical input: no copy
    with pytest.raises(ValueError, match=r"\(F, V, 3\).*shape \(2, 3\)"):
        Animation(np.zeros((2, 3)), f)
    with pytest.raises(ValueError, match=r"\(T, 3\).*float64"):
        Animation(v, np.zeros((1, 3)))
    with pytest.raises(ValueError, match=r"\(T, 3\).*shape \(1, 4\)"):
        Animation(v, np.zeros((1, 4), np.int64))
    with pytest.raises(InputError, match="face 0 refers to vertex 5"):
        Animation.from_arrays(np.zeros((2, 3, 3)), [[0, 1, 5]])
    a = Animation.from_arrays(np.zeros((2, 3, 3)), [[0, 1, 2]], "x")
    assert (a.n_frames, a.n_vertices, a.n_faces) == (2, 3, 1)
    assert "frames=2" in repr(a)


# ---------------------------------------------------------------------------------------------
# real data


def test_real_data_set():
    path = DATA / "fox_walk" / "fox_walk.npz"
    if not path.is_file():
        pytest.skip(f"real data absent: {path} (../shared/data is not mounted here)")
    anim = read_npz(path)
    assert (anim.n_frames, anim.n_vertices, anim.n_faces) == (18, 290, 576)
    with np.load(path) as z:
        np.testing.assert_array_equal(anim.vertices, z["vertices"])
        np.testing.assert_array_equal(anim.faces, z["faces"])
