"""decompress's output kinds through the installed ``coddyac`` console script, each read back by
something other than the project's own readers: a ``.gltf`` and a ``.glb`` by pygltflib, their
frames evaluated here from the file's accessors; OBJ and PLY frame directories by a small parser
here; and an output kind that is not written (``.abc``) refused in one line, writing nothing."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pygltflib
import pytest

from coddyac_batch.io import Animation, read_npz, write_npz
from coddyac_batch.io.triangulate import triangulate
from coddyac_batch.testing.polygons import quad_grid

COMMAND = Path(sys.executable).parent / "coddyac"
FRAMES = 6


def run(*args):
    return subprocess.run([str(COMMAND), *map(str, args)], capture_output=True, text=True, timeout=600)


@pytest.fixture(scope="module")
def archive(tmp_path_factory):
    """(input .npz, its archive, the archive decoded to .npz, the archive's max error, the input's
    polygons): a 6 x 5 quad grid waving over FRAMES frames."""
    root = tmp_path_factory.mktemp("outputs")
    points, sizes, corners = quad_grid(6, 5)
    t = np.arange(FRAMES)[:, None]
    frames = np.repeat(points[None], FRAMES, axis=0)
    frames[..., 2] = 0.3 * np.sin(0.7 * frames[..., 0] + 0.5 * t)
    frames = frames.astype(np.float32)
    source = root / "quads.npz"
    write_npz(source, Animation(frames, triangulate(sizes, corners, frames[0])[0], "test", (sizes, corners)))
    packed = root / "quads.cdy"
    assert run("compress", source, packed).returncode == 0
    decoded = root / "decoded.npz"
    assert run("decompress", packed, decoded).returncode == 0
    inspected = run("inspect", packed, "--json")
    assert inspected.returncode == 0, inspected.stderr
    max_error = json.loads(inspected.stdout)["max_error"]
    return source, packed, decoded, max_error, (sizes, corners)


def _accessor(gltf: pygltflib.GLTF2, buffer: bytes, index: int) -> np.ndarray:
    """An accessor's elements as float64 (float32 or unsigned integer components only)."""
    acc = gltf.accessors[index]
    view = gltf.bufferViews[acc.bufferView]
    dtype = {pygltflib.FLOAT: "<f4", pygltflib.UNSIGNED_SHORT: "<u2",
             pygltflib.UNSIGNED_INT: "<u4"}[acc.componentType]
    width = {"SCALAR": 1, "VEC3": 3}[acc.type]
    item = np.dtype(dtype).itemsize * width
    stride = view.byteStride or item
    start = (view.byteOffset or 0) + (acc.byteOffset or 0)
    raw = np.frombuffer(buffer, dtype=np.uint8, count=stride * (acc.count - 1) + item, offset=start)
    rows = np.lib.stride_tricks.as_strided(raw, (acc.count, item), (stride, 1))
    return np.ascontiguousarray(rows).view(dtype).reshape(acc.count, width).astype(np.float64)


def _gltf_frames(gltf: pygltflib.GLTF2, buffer: bytes) -> np.ndarray:
    """Every frame of the file's one morphed mesh: at each key time of its weights animation
    (STEP: the weights hold from their key to the next), base positions + sum of weight x target."""
    primitive = gltf.meshes[0].primitives[0]
    base = _accessor(gltf, buffer, primitive.attributes.POSITION)
    targets = np.stack([_accessor(gltf, buffer, t["POSITION"]) for t in primitive.targets])
    (animation,) = gltf.animations
    (channel,) = animation.channels
    assert channel.target.path == "weights"
    sampler = animation.samplers[channel.sampler]
    assert sampler.interpolation == "STEP"
    times = _accessor(gltf, buffer, sampler.input)[:, 0]
    weights = _accessor(gltf, buffer, sampler.output)[:, 0].reshape(len(times), len(targets))
    assert np.all(np.diff(times) > 0)
    return base[None] + np.einsum("ft,tvc->fvc", weights, targets)


def _check_frames(frames: np.ndarray, archive) -> None:
    source, _, decoded, max_error, _ = archive
    assert frames.shape == (FRAMES, *read_npz(decoded).vertices.shape[1:])
    np.testing.assert_allclose(frames, read_npz(decoded).vertices, rtol=0, atol=1e-6)
    assert np.abs(frames - read_npz(source).vertices).max() <= max_error * (1 + 1e-6)


def test_gltf_output_is_json_with_its_buffer_beside_it(archive, tmp_path):
    _, packed, *_ = archive
    out = tmp_path / "anim.gltf"
    result = run("decompress", packed, out)
    assert result.returncode == 0, result.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["anim.bin", "anim.gltf"]
    gltf = pygltflib.GLTF2().load(str(out))
    (buffer,) = gltf.buffers
    assert buffer.uri == "anim.bin"
    data = (tmp_path / buffer.uri).read_bytes()
    assert len(data) == buffer.byteLength
    _check_frames(_gltf_frames(gltf, data), archive)


def test_glb_output_gives_the_frames(archive, tmp_path):
    _, packed, *_ = archive
    out = tmp_path / "anim.glb"
    result = run("decompress", packed, out)
    assert result.returncode == 0, result.stderr
    gltf = pygltflib.GLTF2().load(str(out))
    _check_frames(_gltf_frames(gltf, gltf.binary_blob()), archive)


@pytest.mark.parametrize("name", ["anim.abc", "anim.fbx"])
def test_an_output_kind_not_written_is_refused_in_one_line(archive, tmp_path, name):
    _, packed, *_ = archive
    result = run("decompress", packed, tmp_path / name)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    for kind in (".npz", ".pc2", ".mdd", ".zarr", ".usdc", ".glb", ".gltf", ".obj", ".ply"):
        assert kind in lines[0]
    if name.endswith(".abc"):
        assert "Alembic" in lines[0]
    assert list(tmp_path.iterdir()) == []


def _read_obj_faces(path: Path) -> list[list[int]]:
    return [[int(c.split("/")[0]) - 1 for c in line.split()[1:]]
            for line in path.read_text().splitlines() if line.startswith("f ")]


def _read_ply_faces(path: Path) -> list[list[int]]:
    """The faces of an ASCII or binary little-endian PLY whose vertex element is three floats
    (x, y, z) and whose face list counts are uchar and indices int or uint."""
    data = path.read_bytes()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    header = data[:end].decode().splitlines()
    n_vertices = n_faces = 0
    vertex_props, face_list = [], None
    element = None
    for line in header:
        words = line.split()
        if words[:1] == ["element"]:
            element = words[1]
            if element == "vertex":
                n_vertices = int(words[2])
            elif element == "face":
                n_faces = int(words[2])
        elif words[:1] == ["property"]:
            if element == "vertex":
                vertex_props.append(words[1])
            elif element == "face":
                face_list = words[2:4]
    body = data[end:]
    if "format ascii 1.0" in header:
        rows = body.decode().splitlines()[n_vertices:n_vertices + n_faces]
        return [[int(w) for w in row.split()[1:]] for row in rows]
    assert "format binary_little_endian 1.0" in header
    sizes = {"float": 4, "float32": 4, "double": 8, "float64": 8}
    offset = n_vertices * sum(sizes[p] for p in vertex_props)
    count_type = {"uchar": "<u1", "uint8": "<u1"}[face_list[0]]
    index_type = {"int": "<i4", "int32": "<i4", "uint": "<u4", "uint32": "<u4"}[face_list[1]]
    faces = []
    for _ in range(n_faces):
        n = int(np.frombuffer(body, count_type, 1, offset)[0])
        offset += 1
        faces.append(np.frombuffer(body, index_type, n, offset).tolist())
        offset += 4 * n
    return faces


@pytest.mark.parametrize("fmt", ["obj", "ply"])
def test_frame_directory_keeps_the_input_polygons(archive, tmp_path, fmt):
    _, packed, *_, (sizes, corners) = archive
    out = tmp_path / "frames"
    result = run("decompress", packed, out, "--format", fmt)
    assert result.returncode == 0, result.stderr
    files = sorted(out.iterdir())
    assert len(files) == FRAMES and all(f.suffix == f".{fmt}" for f in files)
    # The codec may reorder the faces, never a face's corners: each input polygon comes back
    # with the same corners in the same order from the same first corner.
    expected = sorted(tuple(face.tolist()) for face in np.split(np.asarray(corners), np.cumsum(sizes)[:-1]))
    read = _read_obj_faces if fmt == "obj" else _read_ply_faces
    for path in (files[0], files[-1]):
        assert sorted(map(tuple, read(path))) == expected
