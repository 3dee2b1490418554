"""``coddyac compress --any-order``: the vertices numbered as the traversal decodes them (format
versions 12 to 15), through the real command: the decoded mesh is the input renumbered, faces
and polygons alike, to the same error, in fewer bits, and the header and inspect say so."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from coddyac_batch.archive import read_archive
from coddyac_batch.codec.encoder import renumbered_numbering
from coddyac_batch.connectivity import traversal_numbering
from coddyac_batch.errors import FormatError
from coddyac_batch.metrics import kg_error
from coddyac_batch.testing import strategies as s
from coddyac_batch.testing.compare import same_oriented_faces
from tests.archive.header_edit import with_header

COMMAND = Path(sys.executable).parent / "coddyac"
FIXTURES = Path(__file__).resolve().parents[1] / "fixtures"


def _run(*args):
    return subprocess.run([str(COMMAND), *map(str, args)], capture_output=True, text=True, timeout=600)


def _inspect(archive) -> dict:
    done = _run("inspect", archive, "--json")
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


def _shuffled_mesh(frames: int = 30):
    """A torus and an open grid with a fin, an isolated vertex and shuffled numbers, moving:
    an input whose own order costs many bits."""
    rng = np.random.default_rng(7)
    faces, n = s.concat(s.grid_torus(14, 9), s.grid(9, 7))
    faces, n = s.add_fins(np.asarray(faces), n, rng, 1)
    faces, n = s.add_isolated(faces, n, rng, 1)
    faces, n = s.shuffle_vertices(faces, n, rng)
    t = np.linspace(0, 2, frames)[:, None, None]
    rest = rng.normal(size=(1, n, 3))
    return (rest + 0.3 * np.sin(2 * t + rest)).astype(np.float32), np.asarray(faces, dtype=np.int64)


@pytest.fixture(scope="module")
def compressed(tmp_path_factory):
    """The shuffled mesh compressed with and without --any-order, and both decoded."""
    folder = tmp_path_factory.mktemp("any-order")
    vertices, faces = _shuffled_mesh()
    source = folder / "in.npz"
    np.savez(source, vertices=vertices, faces=faces)
    out = {}
    for name, extra in (("input", []), ("any", ["--any-order"])):
        archive = folder / f"{name}.zarr"
        done = _run("compress", source, archive, "--target-kg", "1.0", "--quiet", *extra)
        assert done.returncode == 0, done.stderr
        decoded = folder / f"{name}.npz"
        assert _run("decompress", archive, decoded, "--quiet").returncode == 0
        with np.load(decoded) as d:
            out[name] = (archive, d["vertices"], d["faces"])
    return vertices, faces, out


def test_the_decoded_mesh_is_the_input_renumbered(compressed):
    vertices, faces, out = compressed
    _, decoded, decoded_faces = out["any"]
    order = renumbered_numbering(faces, vertices.shape[1])
    new_id = np.empty_like(order)
    new_id[order] = np.arange(len(order))
    assert decoded.shape == vertices.shape
    # The same faces (as the decoder restores them), renumbered consistently.
    _, input_faces = out["input"][1], out["input"][2]
    assert same_oriented_faces(decoded_faces, new_id[input_faces])
    # The same error as without the option, measured against the renumbered input.
    assert kg_error(vertices[:, order], decoded) <= 1.0 + 1e-3
    assert kg_error(vertices, out["input"][1]) <= 1.0 + 1e-3


def test_fewer_bits_and_the_header_and_inspect_say_so(compressed):
    _, _, out = compressed
    plain, renumbered = _inspect(out["input"][0]), _inspect(out["any"][0])
    assert plain["vertex_order"] == "input" and plain["format_version"] == 7
    assert renumbered["vertex_order"] == "traversal" and renumbered["format_version"] == 12
    assert read_archive(out["any"][0]).header["vertex_order"] == "traversal"
    assert renumbered["bits"]["order"] * 10 < plain["bits"]["order"]
    assert renumbered["total_bits"] < plain["total_bits"]
    table = _run("inspect", out["any"][0]).stdout
    assert "vertex order       traversal (--any-order: not the input's)" in table


def test_polygons_and_segments_are_renumbered_alike(tmp_path):
    from coddyac_batch.io import Animation, write_animation
    from coddyac_batch.io.triangulate import triangulate
    from coddyac_batch.testing.polygons import quad_grid

    points, sizes, corners = quad_grid(9, 6)
    rng = np.random.default_rng(3)
    shuffle = rng.permutation(len(points))  # input number of each point
    points, corners = points[np.argsort(shuffle)], shuffle[corners]
    frames = np.stack([points * (1 + 0.02 * k) + 0.01 * np.sin(k) for k in range(40)]).astype(np.float32)
    triangles = triangulate(sizes, corners, frames[0])[0]
    source = tmp_path / "quads.npz"
    write_animation(source, Animation(frames, triangles, "quads", (sizes, corners)))
    archive, decoded = tmp_path / "q.zarr", tmp_path / "q.npz"
    done = _run("compress", source, archive, "--any-order", "--segment-frames", "24", "--quiet")
    assert done.returncode == 0, done.stderr
    assert _inspect(archive)["format_version"] == 15
    assert _run("decompress", archive, decoded, "--quiet").returncode == 0
    order = renumbered_numbering(triangles, len(points))
    new_id = np.empty_like(order)
    new_id[order] = np.arange(len(order))
    with np.load(decoded) as d:
        got_sizes, got_faces = d["face_sizes"], d["faces"]
        assert kg_error(frames[:, order], d["vertices"]) <= 0.5 + 1e-3
    # Each decoded polygon is an input polygon renumbered (the same cyclic corners).
    bounds = np.concatenate([[0], np.cumsum(got_sizes)])
    want = {_cycle(new_id[corners[a:b]]) for a, b in zip(np.r_[0, np.cumsum(sizes)][:-1], np.cumsum(sizes))}
    assert {_cycle(got_faces[a:b]) for a, b in zip(bounds[:-1], bounds[1:])} == want


def _cycle(corners) -> tuple:
    """A polygon's corners from its smallest, keeping their cyclic order."""
    corners = [int(c) for c in corners]
    k = corners.index(min(corners))
    return tuple(corners[k:] + corners[:k])


def test_a_mesh_coded_in_standalone_patches_is_refused(tmp_path, compressed):
    source = tmp_path / "in.npz"
    vertices, faces, _ = compressed
    np.savez(source, vertices=vertices, faces=faces)
    done = _run("compress", source, tmp_path / "a.zarr", "--any-order", "--patch-meshes-from", "10")
    assert done.returncode == 2
    assert len(done.stderr.strip().splitlines()) == 1 and "--any-order" in done.stderr
    assert not (tmp_path / "a.zarr").exists()


@pytest.mark.parametrize("value", ["input", "", 3])
def test_a_header_naming_another_order_is_refused(tmp_path, value):
    archive = with_header(FIXTURES / "v12" / "messy-any-order.zarr", tmp_path, vertex_order=value)
    with pytest.raises(FormatError, match="vertex_order"):
        read_archive(archive)


def test_the_numbering_puts_vertices_in_first_decoded_order_and_unreached_ones_last():
    decoded_to_original = np.array([4, -1, 2, 4, 0, -1, 2])  # dummies, and a split vertex 4 twice
    assert traversal_numbering(decoded_to_original, 6).tolist() == [4, 2, 0, 1, 3, 5]
    faces, n = s.grid(4, 3)
    order = renumbered_numbering(np.asarray(faces), n + 2)  # two vertices in no face
    assert sorted(order.tolist()) == list(range(n + 2)) and order[-2:].tolist() == [n, n + 1]
