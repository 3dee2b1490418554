"""Polygon meshes through the installed ``coddyac`` console script: compress an .npz with
``face_sizes``, a directory of OBJ or PLY polygon frames; decompress to OBJ frames, PLY frames
and an .npz, each of which gives back exactly the input's polygons (every polygon's corners from
its first, in its orientation); inspect counts them and their bits; ingest takes them; bad
polygon input is one line and exit status 2."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from coddyac_batch.io import Animation, read_animation, write_animation
from coddyac_batch.io.triangulate import triangulate
from coddyac_batch.testing.polygons import mixed_grid, quad_sphere, with_defects

COMMAND = Path(sys.executable).parent / "coddyac"


def run(*args):
    return subprocess.run([str(COMMAND), *map(str, args)], capture_output=True, text=True, timeout=600)


def _animation(points, sizes, corners, frames: int) -> Animation:
    rng = np.random.default_rng(6)
    t = np.linspace(0, 1, frames)[:, None, None]
    vertices = (points[None] + 0.1 * np.sin(4 * t + rng.normal(size=(1, len(points), 3)))).astype(np.float32)
    return Animation(vertices, triangulate(sizes, corners, vertices[0])[0], "test", (sizes, corners))


def polygon_set(sizes, corners) -> list:
    offsets = np.concatenate([[0], np.cumsum(sizes)])
    return sorted(tuple(int(c) for c in corners[offsets[k]:offsets[k + 1]]) for k in range(len(sizes)))


def triangle_set(faces) -> list:
    """Triangles as a sorted list, each from its smallest corner in its orientation."""
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    turn = (np.argmin(f, axis=1)[:, None] + np.arange(3)) % 3
    return sorted(map(tuple, np.take_along_axis(f, turn, axis=1).tolist()))


@pytest.fixture(scope="module")
def mixed(tmp_path_factory):
    rng = np.random.default_rng(9)
    animation = _animation(*with_defects(*mixed_grid(8, 6, rng, "random"), rng), frames=8)
    root = tmp_path_factory.mktemp("polygons")
    write_animation(root / "mixed.npz", animation)
    return root, animation


@pytest.mark.parametrize("input_kind", ["npz", "obj", "ply"])
def test_compress_then_decompress_gives_back_the_polygons(mixed, tmp_path, input_kind):
    root, animation = mixed
    source = root / "mixed.npz"
    if input_kind != "npz":
        source = tmp_path / "in"
        write_animation(source, animation, input_kind)
    proc = run("compress", source, tmp_path / "a.zarr", "--quiet", "--target-kg", "1.0")
    assert proc.returncode == 0, proc.stderr
    want = polygon_set(*animation.polygons)
    for output, options in (("out-obj", ()), ("out-ply", ("--format", "ply")), ("out.npz", ())):
        proc = run("decompress", tmp_path / "a.zarr", tmp_path / output, "--quiet", *options)
        assert proc.returncode == 0, proc.stderr
        assert f"{len(animation.polygons[0])} polygons" in proc.stdout
        back = read_animation(tmp_path / output)
        assert polygon_set(*back.polygons) == want, output
        assert back.vertices.shape == animation.vertices.shape


def test_inspect_shows_the_polygons_and_their_bits(mixed, tmp_path):
    root, animation = mixed
    assert run("compress", root / "mixed.npz", tmp_path / "a.zarr", "--quiet").returncode == 0
    info = json.loads(run("inspect", tmp_path / "a.zarr", "--json").stdout)
    assert info["format_version"] == 9 and info["polygons"] == len(animation.polygons[0])
    assert 0 < info["polygon_bits"] <= info["bits"]["connectivity"]
    assert set(info["bits"]) == {"basis", "mean", "residuals", "connectivity", "order", "other"}
    table = run("inspect", tmp_path / "a.zarr").stdout
    assert f"polygons           {info['polygons']}," in table and "bits/polygon" in table


def test_triangle_outputs_and_a_frame_range(mixed, tmp_path):
    """A store and a point cache hold the triangles; --frames keeps the polygons."""
    root, animation = mixed
    assert run("compress", root / "mixed.npz", tmp_path / "a.zarr", "--quiet").returncode == 0
    proc = run("decompress", tmp_path / "a.zarr", tmp_path / "out.zarr", "--quiet")
    assert proc.returncode == 0 and "polygons" not in proc.stdout, proc.stderr
    proc = run("decompress", tmp_path / "a.zarr", tmp_path / "part.npz", "--frames", "2:5", "--quiet")
    assert proc.returncode == 0, proc.stderr
    part = read_animation(tmp_path / "part.npz")
    assert part.n_frames == 3 and polygon_set(*part.polygons) == polygon_set(*animation.polygons)


def test_a_long_quad_sequence_is_segmented_with_its_polygons(tmp_path):
    animation = _animation(*quad_sphere(4), frames=40)
    write_animation(tmp_path / "long.npz", animation)
    proc = run("compress", tmp_path / "long.npz", tmp_path / "a.zarr", "--segment-frames", "24", "--quiet", "--json")
    assert proc.returncode == 0, proc.stderr
    info = json.loads(proc.stdout)
    assert info["format_version"] == 10 and len(info["segments"]) == 2 and info["polygons"] == 96
    assert run("decompress", tmp_path / "a.zarr", tmp_path / "out", "--quiet").returncode == 0
    assert polygon_set(*read_animation(tmp_path / "out").polygons) == polygon_set(*animation.polygons)


def test_ingest_takes_polygon_frames(mixed, tmp_path):
    root, animation = mixed
    write_animation(tmp_path / "in", animation, "ply")
    proc = run("ingest", tmp_path / "in", tmp_path / "s.zarr")
    assert proc.returncode == 0 and "Traceback" not in proc.stderr, proc.stderr
    assert f"{len(animation.faces)} triangles (a store holds triangles: the input's " \
        f"{len(animation.polygons[0])} polygons are not kept)" in proc.stdout
    # The store (a plain zarr group, docs/format/store.md) holds the input's positions exactly and
    # the triangles of its polygons.
    import zarr
    store = zarr.open_group(tmp_path / "s.zarr", mode="r")
    assert np.array_equal(store["vertices"][:], animation.vertices)
    assert triangle_set(store["faces"][:]) == triangle_set(animation.faces)


@pytest.mark.parametrize("case, fragment", [("npz", "face 1 has 2 corners"),
                                            ("obj", "face 0 refers to vertex 9 but the mesh has 4 vertices")])
def test_bad_polygon_input_is_one_line_and_status_2(tmp_path, case, fragment):
    if case == "npz":
        np.savez(tmp_path / "bad.npz", vertices=np.zeros((2, 4, 3), np.float32), faces=np.array([0, 1, 2, 3, 0, 1]),
                 face_sizes=np.array([4, 2]))
        source = tmp_path / "bad.npz"
    else:
        (tmp_path / "f").mkdir()
        (tmp_path / "f" / "frame_0.obj").write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 10\n")
        source = tmp_path / "f"
    for command in ("compress", "ingest"):
        proc = run(command, source, tmp_path / f"{command}.zarr")
        assert proc.returncode == 2, proc.stderr
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and "Traceback" not in proc.stderr and fragment in lines[0], proc.stderr
