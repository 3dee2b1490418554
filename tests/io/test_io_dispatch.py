"""read_animation / write_animation: choosing the format from the path."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from coddyac_batch.errors import InputError, OutputExistsError
from coddyac_batch.io import read_animation, write_animation
from tests.io._io_helpers import DATA, assert_same_animation


def _input_error(path, *fragments) -> str:
    with pytest.raises(InputError) as info:
        read_animation(path)
    msg = str(info.value)
    assert "\n" not in msg and msg.startswith(f"{os.fspath(path)}: "), msg
    for fragment in fragments:
        assert fragment in msg, msg
    return msg


@pytest.mark.parametrize(
    "name,fmt,kind",
    [
        ("a.npz", None, "file"),
        ("A.NPZ", None, "file"),
        ("frames", None, "obj"),
        ("frames", "ply", "ply"),
        ("frames", "OBJ", "obj"),
        ("archive", "npz", "file"),
    ],
)
def test_dispatch_round_trip(tmp_path, messy, name, fmt, kind):
    out = tmp_path / name
    write_animation(out, messy, fmt)
    if kind == "file":
        assert out.is_file()
    else:
        assert out.is_dir() and all(n.endswith("." + kind) for n in os.listdir(out))
    assert os.listdir(tmp_path) == [name]  # written exactly where asked, nothing beside it
    if kind == "file" and out.suffix.lower() != ".npz":
        # read_animation only takes .npz files: the same bytes under a .npz name
        (tmp_path / "read").mkdir()
        out = Path(shutil.copyfile(out, tmp_path / "read" / "copy.npz"))
    assert_same_animation(messy, read_animation(out))


def test_write_bad_format(tmp_path, messy):
    with pytest.raises(ValueError, match="unknown animation format"):
        write_animation(tmp_path / "x", messy, "stl")
    with pytest.raises(ValueError, match="ends in .npz"):
        write_animation(tmp_path / "x.npz", messy, "obj")
    assert os.listdir(tmp_path) == []


def test_write_exists(tmp_path, messy):
    write_animation(tmp_path / "a.npz", messy)
    with pytest.raises(OutputExistsError):
        write_animation(tmp_path / "a.npz", messy)
    write_animation(tmp_path / "a.npz", messy, overwrite=True)


def test_read_missing(tmp_path):
    _input_error(tmp_path / "nope.npz", "no such file or directory")


def test_read_single_mesh_file(tmp_path):
    path = tmp_path / "frame.obj"
    path.write_text("v 0 0 0\n")
    _input_error(path, "single .obj mesh is not an animation", "directory")


@pytest.mark.parametrize("name", ["anim.pc2", "anim", "anim.zip"])
def test_read_unknown_kind(tmp_path, name):
    path = tmp_path / name
    path.write_bytes(b"POINTCACHE2\x00")
    _input_error(path, "unknown", "expected a .npz file or a directory")


def test_read_directory_errors_come_through(tmp_path):
    _input_error(tmp_path, "no .obj or .ply frame files")


def test_real_data_frames_round_trip(tmp_path):
    path = DATA / "fox_walk" / "fox_walk.npz"
    if not path.is_file():
        pytest.skip(f"real data absent: {path} (../shared/data is not mounted here)")
    anim = read_animation(path)
    assert anim.vertices.shape == (18, 290, 3)
    for fmt in ("obj", "ply"):
        out = tmp_path / fmt  # derived files stay in pytest's tmp_path, never in the repo
        write_animation(out, anim, fmt)
        back = read_animation(out)
        assert_same_animation(anim, back)
    assert anim.faces.dtype == np.int64 and anim.faces.max() < anim.n_vertices
