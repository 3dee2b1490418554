"""glTF input and .glb output.

Generated files (node TRS animation, cubic-spline morph weights, a two-joint skin) are checked
against slow references written here with quaternion products rather than matrices; the shared
Fox and RobotExpressive files against the data sets baked from them (../shared/data, skipped when
absent); the sink by a round trip through the reader; and every bad file by its one-line error.
"""

from __future__ import annotations

import base64
import json
import math
import struct
from pathlib import Path

import numpy as np
import pygltflib
import pytest

from coddyac_batch.errors import OutputExistsError
from coddyac_batch.io import GltfSink, GltfSource, open_sink, open_source, read_gltf, write_npz
from coddyac_batch.io.animation import Animation
from coddyac_batch.io.dispatch import sink_kind
from tests.io._io_helpers import input_error
from tests.shared_data import DATA

FLOAT, BYTE, UBYTE, SHORT, USHORT, UINT = 5126, 5120, 5121, 5122, 5123, 5125
_DTYPES = {BYTE: "<i1", UBYTE: "<u1", SHORT: "<i2", USHORT: "<u2", UINT: "<u4", FLOAT: "<f4"}
_SIZES = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}


# ------------------------------------------------------------------------------------------
# Building glTF files.


class Builder:
    """A glTF document assembled by a test: accessors over one binary buffer, packed as GLB (by
    this class, not by the writer under test) or as .gltf text."""

    def __init__(self) -> None:
        self.json = {"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": []}],
                     "nodes": [], "meshes": [], "accessors": [], "bufferViews": [],
                     "buffers": [{"byteLength": 0}]}
        self.blob = bytearray()

    def view(self, data: bytes, stride: int | None = None) -> int:
        self.blob += b"\0" * (-len(self.blob) % 4)
        view = {"buffer": 0, "byteOffset": len(self.blob), "byteLength": len(data)}
        if stride:
            view["byteStride"] = stride
        self.blob += data
        self.json["bufferViews"].append(view)
        return len(self.json["bufferViews"]) - 1

    def accessor(self, values, kind: str, component: int = FLOAT, normalized: bool = False,
                 stride: int | None = None) -> int:
        array = np.asarray(values, dtype=_DTYPES[component]).reshape(-1, _SIZES[kind])
        data = array.tobytes()
        if stride:
            # Filler bytes between elements: a reader ignoring the stride reads garbage.
            pad = b"\xee" * (stride - array.itemsize * array.shape[1])
            data = b"".join(row.tobytes() + pad for row in array)
        spec = {"bufferView": self.view(data, stride), "componentType": component,
                "count": len(array), "type": kind}
        if normalized:
            spec["normalized"] = True
        return self._add("accessors", spec)

    def sparse_zeros(self, count: int, indices, values) -> int:
        """A VEC3 float accessor of ``count`` zeros but for ``values`` at ``indices`` (sparse,
        no buffer view: the way exporters store sparse morph targets)."""
        indices = np.asarray(indices, "<u2")
        spec = {"componentType": FLOAT, "count": count, "type": "VEC3", "sparse": {
            "count": len(indices),
            "indices": {"bufferView": self.view(indices.tobytes()), "componentType": USHORT},
            "values": {"bufferView": self.view(np.asarray(values, "<f4").tobytes())}}}
        return self._add("accessors", spec)

    def node(self, root: bool = True, **fields) -> int:
        index = self._add("nodes", fields)
        if root:
            self.json["scenes"][0]["nodes"].append(index)
        return index

    def mesh(self, positions, faces=None, *, targets=(), weights=None, name=None,
             index_component: int = USHORT, **attributes) -> int:
        primitive = {"attributes": {"POSITION": self.accessor(positions, "VEC3"), **attributes}}
        if faces is not None:
            primitive["indices"] = self.accessor(np.ravel(faces), "SCALAR", index_component)
        if targets:
            primitive["targets"] = [{"POSITION": t if isinstance(t, int) else
                                     self.accessor(t, "VEC3")} for t in targets]
        mesh = {"primitives": [primitive]}
        if weights is not None:
            mesh["weights"] = list(weights)
        if name:
            mesh["name"] = name
        return self._add("meshes", mesh)

    def clip(self, name: str, channels) -> int:
        """``channels``: (node, path, key times, key values, interpolation) each."""
        samplers, targets = [], []
        for node, path, times, values, interpolation in channels:
            kind = {"translation": "VEC3", "scale": "VEC3", "rotation": "VEC4"}.get(path, "SCALAR")
            samplers.append({"input": self.accessor(times, "SCALAR"),
                             "output": self.accessor(values, kind),
                             "interpolation": interpolation})
            targets.append({"sampler": len(targets), "target": {"node": node, "path": path}})
        return self._add("animations", {"name": name, "samplers": samplers, "channels": targets})

    def _add(self, collection: str, item: dict) -> int:
        self.json.setdefault(collection, []).append(item)
        return len(self.json[collection]) - 1

    def glb(self) -> bytes:
        self.json["buffers"][0]["byteLength"] = len(self.blob)
        text = json.dumps(self.json).encode()
        text += b" " * (-len(text) % 4)
        blob = bytes(self.blob) + b"\0" * (-len(self.blob) % 4)
        total = 12 + 8 + len(text) + 8 + len(blob)
        return (struct.pack("<4sII", b"glTF", 2, total) + struct.pack("<II", len(text), 0x4E4F534A)
                + text + struct.pack("<II", len(blob), 0x004E4942) + blob)

    def write(self, path) -> Path:
        Path(path).write_bytes(self.glb())
        return Path(path)

    def write_gltf(self, path, external: bool = False) -> Path:
        """A .gltf: the buffer as a data URI, or as a .bin file beside it."""
        path = Path(path)
        document = json.loads(json.dumps(self.json))
        document["buffers"][0]["byteLength"] = len(self.blob)
        if external:
            (path.parent / "data file.bin").write_bytes(bytes(self.blob))
            document["buffers"][0]["uri"] = "data%20file.bin"
        else:
            encoded = base64.b64encode(bytes(self.blob)).decode()
            document["buffers"][0]["uri"] = f"data:application/octet-stream;base64,{encoded}"
        path.write_text(json.dumps(document))
        return path


# ------------------------------------------------------------------------------------------
# Slow references: quaternion products, one point and one time at a time.


def q_mul(a, b):
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array([aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz])


def q_conj(q):
    return np.array([-q[0], -q[1], -q[2], q[3]])


def q_rotate(q, v):
    q = np.asarray(q, float) / np.linalg.norm(q)
    return q_mul(q_mul(q, [*v, 0.0]), q_conj(q))[:3]


def q_axis_angle(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.array([*(axis * math.sin(angle / 2)), math.cos(angle / 2)])


def ref_slerp(q0, q1, s):
    """q0 (q0^-1 q1)^s along the shorter arc."""
    q0, q1 = np.asarray(q0, float), np.asarray(q1, float)
    if np.dot(q0, q1) < 0:
        q1 = -q1
    r = q_mul(q_conj(q0), q1)
    sine = np.linalg.norm(r[:3])
    if sine < 1e-12:
        return q0
    return q_mul(q0, q_axis_angle(r[:3] / sine, s * 2 * math.atan2(sine, r[3])))


def ref_sample(times, values, interpolation, t, rotation=False):
    """A sampler at time t; for CUBICSPLINE ``values[k]`` is (in-tangent, value, out-tangent)."""
    times = [float(x) for x in times]
    point = [np.asarray(v, float)[1] if interpolation == "CUBICSPLINE" else np.asarray(v, float)
             for v in values]
    if t <= times[0]:
        return point[0]
    if t >= times[-1]:
        return point[-1]
    k = max(i for i in range(len(times)) if times[i] <= t)
    if interpolation == "STEP":
        return point[k]
    interval = times[k + 1] - times[k]
    s = (t - times[k]) / interval
    if interpolation == "CUBICSPLINE":
        out_tangent, in_tangent = np.asarray(values[k][2]), np.asarray(values[k + 1][0])
        return ((2 * s**3 - 3 * s**2 + 1) * point[k] + interval * (s**3 - 2 * s**2 + s) * out_tangent
                + (-2 * s**3 + 3 * s**2) * point[k + 1] + interval * (s**3 - s**2) * in_tangent)
    if rotation:
        return ref_slerp(point[k], point[k + 1], s)
    return (1 - s) * point[k] + s * point[k + 1]


def ref_local(translation, rotation, scale, p):
    """T R S applied to a point."""
    return np.asarray(translation, float) + q_rotate(rotation, np.asarray(scale, float) * p)


def ref_matrix(translation, rotation, scale):
    """T R S as a 4 x 4 matrix, its columns the images of the basis vectors."""
    m = np.eye(4)
    for axis in range(3):
        m[:3, axis] = q_rotate(rotation, np.eye(3)[axis] * scale[axis])
    m[:3, 3] = translation
    return m


def f32(values):
    """Values as the file stores them (float32), back in float64 for the references."""
    return np.asarray(values, np.float32).astype(np.float64)


def assert_close(frames, reference, scale=1.0):
    reference = np.asarray(reference)
    assert frames.shape == reference.shape
    np.testing.assert_allclose(frames, reference, rtol=0, atol=2e-6 * scale)


# ------------------------------------------------------------------------------------------
# A node TRS animation through a hierarchy, a matrix node, two clips.

KEYS = f32([0.0, 0.25, 0.5, 0.625])  # on a 1/8 s grid: the default rate is 8 fps
PARENT_T = f32([[0, 0, 0], [1, 2, 0], [1, 2, 3], [-1, 0, 0.5]])
PARENT_R = f32([q_axis_angle([0, 0, 1], 0), q_axis_angle([0, 0, 1], 2.0),
                -q_axis_angle([0, 1, 1], 1.0),  # the other hemisphere: slerp must flip it
                q_axis_angle([1, 0, 0], 3.0)])
CHILD_T, CHILD_R = f32([0, 1, 0]), f32(q_axis_angle([1, 0, 0], math.pi / 6))
STEP_KEYS, CHILD_S = f32([0.0, 0.375]), f32([[1, 1, 1], [2, 0.5, 1]])
CHILD_POINTS = f32([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0], [0, 1, 1]])
MATRIX_POINTS = f32([[0, 0, 0], [1, 0, 0], [0, 1, 0]])
MATRIX = np.array([[2, 0, 0, 5], [0, 1, 0, 0], [0, 0, 1, -1], [0, 0, 0, 1]], float)


def trs_file(path) -> Path:
    b = Builder()
    parent = b.node(name="parent", children=[1])
    b.node(root=False, name="child", mesh=b.mesh(CHILD_POINTS, name="pair"),
           translation=CHILD_T.tolist(), rotation=CHILD_R.tolist())
    b.node(name="fixed", mesh=b.mesh(MATRIX_POINTS, [[0, 1, 2]], name="triangle"),
           matrix=MATRIX.T.ravel().tolist())  # column-major
    b.clip("move", [(parent, "translation", KEYS, PARENT_T, "LINEAR"),
                    (parent, "rotation", KEYS, PARENT_R, "LINEAR"),
                    (1, "scale", STEP_KEYS, CHILD_S, "STEP")])
    b.clip("idle", [(parent, "translation", f32([0.5]), f32([[0, 0, 7]]), "LINEAR")])
    return b.write(path)


def trs_reference(times):
    frames = []
    for t in times:
        pt = ref_sample(KEYS, PARENT_T, "LINEAR", t)
        pr = ref_sample(KEYS, PARENT_R, "LINEAR", t, rotation=True)
        cs = ref_sample(STEP_KEYS, CHILD_S, "STEP", t)
        child = [ref_local(pt, pr, [1, 1, 1], ref_local(CHILD_T, CHILD_R, cs, p))
                 for p in CHILD_POINTS]
        fixed = [(MATRIX @ [*p, 1.0])[:3] for p in MATRIX_POINTS]
        frames.append(child + fixed)
    return np.array(frames)


def test_node_trs_animation_matches_the_reference(tmp_path):
    source = read_gltf(trs_file(tmp_path / "trs.glb"), animation="move")
    assert isinstance(source, GltfSource)
    times = np.array(source.metadata["times"])
    np.testing.assert_allclose(times, np.arange(6) / 8)  # key grid: 8 fps, 0 .. 0.625 s
    assert source.metadata["fps"] == 8.0
    assert_close(source.read(0, source.n_vertices), trs_reference(times), scale=4)
    # The non-indexed pair of triangles first (node 1), then the matrix node's triangle.
    np.testing.assert_array_equal(source.faces, [[0, 1, 2], [3, 4, 5], [6, 7, 8]])


def test_frames_between_keys_and_step_keys(tmp_path):
    # 20 fps puts frames between keys; 0.375 s (a STEP key) is one of them, 0.65 s is past the end.
    source = read_gltf(trs_file(tmp_path / "trs.glb"), animation=0, fps=20)
    times = np.array(source.metadata["times"])
    assert len(times) == 14 and times[-1] == pytest.approx(0.65)  # ceil(0.625 * 20) = 13
    assert_close(source.read(0, source.n_vertices), trs_reference(times), scale=4)


def test_metadata(tmp_path):
    source = read_gltf(trs_file(tmp_path / "trs.glb"), animation="move")
    meta = source.metadata
    assert meta["source_file"] == "trs.glb"
    assert (meta["animation"], meta["animation_index"], meta["mesh"]) == ("move", 0, None)
    assert meta["parts"] == [
        {"node": 1, "name": "child", "mesh": 0, "vertices": 6, "faces": 2},
        {"node": 2, "name": "fixed", "mesh": 1, "vertices": 3, "faces": 1},
    ]
    json.dumps(meta)  # JSON types only: it is stored in archives


def test_choosing_the_clip(tmp_path):
    path = trs_file(tmp_path / "trs.glb")
    input_error(lambda: read_gltf(path), path, "several clips", "'move'", "'idle'",
                "animation=NAME or INDEX")
    input_error(lambda: read_gltf(path, animation="walk"), path, "no clip named 'walk'",
                "animations[0] 'move', animations[1] 'idle'")
    input_error(lambda: read_gltf(path, animation=2), path, "no clip 2")
    for choice in ("idle", 1, "1"):
        idle = read_gltf(path, animation=choice)
        # One key time: one frame at it, at the default rate.
        assert idle.metadata["times"] == [0.5] and idle.metadata["fps"] == 30.0
        assert idle.metadata["animation"] == "idle"
        np.testing.assert_allclose(idle.read(0, 6)[0], CHILD_POINTS @ ref_matrix(
            CHILD_T, CHILD_R, [1, 1, 1])[:3, :3].T + CHILD_T + [0, 0, 7], atol=1e-6)


def test_choosing_the_mesh(tmp_path):
    path = trs_file(tmp_path / "trs.glb")
    everything = read_gltf(path, animation="move").read(0, 9)
    for choice, part in (("child", slice(0, 6)), ("pair", slice(0, 6)), (0, slice(0, 6)),
                         ("1", slice(6, 9)), ("fixed", slice(6, 9)), ("triangle", slice(6, 9))):
        source = read_gltf(path, animation="move", mesh=choice)
        np.testing.assert_array_equal(source.read(0, source.n_vertices), everything[:, part])
    assert read_gltf(path, animation="move", mesh="fixed").metadata["mesh"] == "fixed"
    assert read_gltf(path, animation="move", mesh=1).metadata["mesh"] == "triangle"
    assert read_gltf(path, animation="move", mesh="0").metadata["mesh"] == "pair"
    np.testing.assert_array_equal(read_gltf(path, animation="move", mesh="fixed").faces,
                                  [[0, 1, 2]])
    input_error(lambda: read_gltf(path, animation="move", mesh="tail"), path,
                "no mesh or mesh node named 'tail'", "nodes[1] 'child' (meshes[0] 'pair')")
    input_error(lambda: read_gltf(path, animation="move", mesh=5), path,
                "no node of the scene has mesh 5")


def _spinning_triangle(path, rotation_accessor, interpolation) -> Path:
    b = Builder()
    node = b.node(name="spinner", mesh=b.mesh(MATRIX_POINTS, [[0, 1, 2]]))
    b.json["animations"] = [{"name": "spin", "channels": [
        {"sampler": 0, "target": {"node": node, "path": "rotation"}}], "samplers": [
        {"input": b.accessor(f32([0, 1]), "SCALAR"), "output": rotation_accessor(b),
         "interpolation": interpolation}]}]
    return b.write(path)


def test_normalized_short_rotations(tmp_path):
    keys = f32([q_axis_angle([0, 0, 1], 0.0), q_axis_angle([1, 1, 0], 1.5)])
    as_float = read_gltf(_spinning_triangle(
        tmp_path / "float.glb", lambda b: b.accessor(keys, "VEC4"), "LINEAR"), fps=4)
    as_short = read_gltf(_spinning_triangle(
        tmp_path / "short.glb", lambda b: b.accessor(np.round(keys * 32767), "VEC4", SHORT, True),
        "LINEAR"), fps=4)
    np.testing.assert_allclose(as_short.read(0, 3), as_float.read(0, 3), atol=1e-4)
    assert np.abs(as_short.read(0, 3) - as_float.read(0, 3)).max() > 0  # the shorts were read


def test_cubic_spline_rotations(tmp_path):
    # The spline runs on the quaternion's components; the result is normalized into a rotation.
    q0, q1 = f32(q_axis_angle([0, 0, 1], 0.0)), f32(q_axis_angle([0, 0, 1], 2.0))
    tangents = f32([[0, 0, 0.5, 0], [0, 0, -0.5, 0]])
    keys = np.stack([[tangents[0], q0, tangents[1]], [tangents[1], q1, tangents[0]]])
    source = read_gltf(_spinning_triangle(
        tmp_path / "cubic.glb", lambda b: b.accessor(keys.reshape(-1, 4), "VEC4"), "CUBICSPLINE"),
        fps=5)
    for frame, t in zip(source.read(0, 3), source.metadata["times"]):
        q = ref_sample(f32([0, 1]), keys, "CUBICSPLINE", t)
        expected = [q_rotate(q / np.linalg.norm(q), p) for p in MATRIX_POINTS]
        np.testing.assert_allclose(frame, expected, atol=2e-6)


# ------------------------------------------------------------------------------------------
# Morph targets: cubic-spline weights, a sparse target, default weights.

BASE = f32([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]])
TARGET_0 = f32([[0, 0, 1], [0, 0, 2], [0.5, 0, 0], [0, 0, 0]])
TARGET_1 = np.zeros((4, 3))
TARGET_1[[1, 3]] = f32([[0, 3, 0], [-1, 0, 1]])
MORPH_KEYS = f32([0.0, 0.4, 1.0])
# Per key: in-tangents (2 weights), values, out-tangents.
MORPH_WEIGHTS = f32([[[0, 0], [0, 0], [1, -2]],
                     [[3, 1], [1, 0.5], [-1, 2]],
                     [[0.5, 0], [0.25, 1], [0, 0]]])
NODE_R = f32(q_axis_angle([0, 0, 1], 0.7))


def morph_file(path, node_weights=None) -> Path:
    b = Builder()
    sparse = b.sparse_zeros(4, [1, 3], TARGET_1[[1, 3]])
    mesh = b.mesh(BASE, [[0, 1, 2], [2, 1, 3]], targets=[TARGET_0, sparse], weights=[1.0, 1.0])
    extra = {} if node_weights is None else {"weights": list(node_weights)}
    node = b.node(name="face", mesh=mesh, rotation=NODE_R.tolist(), **extra)
    if node_weights is None:
        b.clip("talk", [(node, "weights", MORPH_KEYS, MORPH_WEIGHTS.reshape(-1), "CUBICSPLINE")])
    else:
        b.clip("still", [(node, "translation", f32([0, 1]), f32([[0, 0, 0], [0, 0, 2]]), "LINEAR")])
    return b.write(path)


def test_cubic_spline_morph_weights_match_the_reference(tmp_path):
    source = read_gltf(morph_file(tmp_path / "morph.glb"), fps=10)
    times = np.array(source.metadata["times"])
    assert len(times) == 11
    reference = []
    for t in times:
        w = ref_sample(MORPH_KEYS, MORPH_WEIGHTS, "CUBICSPLINE", t)
        reference.append([q_rotate(NODE_R, BASE[v] + w[0] * TARGET_0[v] + w[1] * TARGET_1[v])
                          for v in range(4)])
    assert_close(source.read(0, 4), reference, scale=10)


def test_default_rate_off_the_grid_is_30(tmp_path):
    # Keys 0, 0.4, 1.0 s lie on no common grid: 30 fps, ceil(30 - 0.01) + 1 = 31 frames.
    source = read_gltf(morph_file(tmp_path / "morph.glb"))
    assert source.metadata["fps"] == 30.0 and source.n_frames == 31
    np.testing.assert_allclose(source.metadata["times"], np.arange(31) / 30)


def test_node_weights_override_mesh_weights(tmp_path):
    source = read_gltf(morph_file(tmp_path / "still.glb", node_weights=[0.25, 0.5]), fps=2)
    for frame, t in zip(source.read(0, 4), source.metadata["times"]):
        expected = [q_rotate(NODE_R, BASE[v] + 0.25 * TARGET_0[v] + 0.5 * TARGET_1[v])
                    + [0, 0, 2 * t] for v in range(4)]
        np.testing.assert_allclose(frame, expected, atol=1e-6)


# ------------------------------------------------------------------------------------------
# A two-joint skin, with JOINTS_1 / WEIGHTS_1, normalized weights and a strided POSITION.

ROOT_T, ROOT_R = f32([0, 0.5, 0]), f32(q_axis_angle([0, 1, 0], 0.2))
TIP_T, TIP_S = f32([0, 1, 0]), f32([1, 1.5, 1])
SKIN_KEYS = f32([0.0, 0.5, 1.0])
ROOT_ROTATIONS = f32([ROOT_R, q_axis_angle([0, 1, 0], 1.2), q_axis_angle([1, 0, 0], -0.5)])
TIP_ROTATIONS = f32([[0, 0, 0, 1], q_axis_angle([0, 0, 1], 1.0), q_axis_angle([0, 0, 1], -0.8)])
SKIN_POINTS = f32([[0.2, 0.5, 0], [-0.2, 1.0, 0.1], [0.1, 1.5, 0], [0, 2.0, 0.3], [0.3, 1.2, -0.2]])
# Joint sets 0 and 1, their weights as normalized bytes (255 = 1).
JOINTS_0 = [[0, 1, 0, 0], [0, 1, 0, 0], [1, 0, 0, 0], [1, 0, 0, 0], [0, 0, 0, 0]]
WEIGHTS_0 = [[255, 0, 0, 0], [128, 127, 0, 0], [0, 255, 0, 0], [51, 0, 0, 0], [100, 0, 0, 0]]
JOINTS_1 = [[0, 0, 0, 0]] * 4 + [[1, 0, 0, 0]]
WEIGHTS_1 = [[0, 0, 0, 0], [0, 0, 0, 0], [0, 0, 0, 0], [0, 0, 0, 0], [155, 0, 0, 0]]
WEIGHTS_0[3][1], JOINTS_0[3][1] = 204, 0  # vertex 3: 0.2 on the tip, 0.8 on the root


def skin_builder() -> tuple[Builder, np.ndarray]:
    """The skinned file's builder, and its inverse bind matrices (J, 4, 4)."""
    b = Builder()
    rest_root = ref_matrix(ROOT_T, ROOT_R, [1, 1, 1])
    rest_tip = rest_root @ ref_matrix(TIP_T, [0, 0, 0, 1], TIP_S)
    binds = np.stack([np.linalg.inv(rest_root), np.linalg.inv(rest_tip)])
    root = b.node(name="root", translation=ROOT_T.tolist(), rotation=ROOT_R.tolist(), children=[1])
    b.node(root=False, name="tip", translation=TIP_T.tolist(), scale=TIP_S.tolist())
    b.json["skins"] = [{"joints": [root, 1], "inverseBindMatrices": b.accessor(
        binds.transpose(0, 2, 1).reshape(-1), "MAT4")}]  # column-major
    attributes = {
        "JOINTS_0": b.accessor(JOINTS_0, "VEC4", UBYTE),
        "WEIGHTS_0": b.accessor(WEIGHTS_0, "VEC4", UBYTE, normalized=True),
        "JOINTS_1": b.accessor(JOINTS_1, "VEC4", UBYTE),
        "WEIGHTS_1": b.accessor(WEIGHTS_1, "VEC4", UBYTE, normalized=True),
    }
    mesh = b.mesh(np.zeros((5, 3)), [[0, 1, 2], [1, 3, 2], [2, 3, 4]], **attributes)
    positions = b.json["meshes"][mesh]["primitives"][0]["attributes"]
    positions["POSITION"] = b.accessor(SKIN_POINTS, "VEC3", stride=16)
    # The skinned mesh's own transform must be ignored.
    b.node(name="body", mesh=mesh, skin=0, translation=[100, 0, 0], scale=[3, 3, 3])
    b.clip("bend", [(root, "rotation", SKIN_KEYS, ROOT_ROTATIONS, "LINEAR"),
                    (1, "rotation", SKIN_KEYS, TIP_ROTATIONS, "LINEAR")])
    return b, binds


def skin_file(path) -> tuple[Path, np.ndarray]:
    b, binds = skin_builder()
    return b.write(path), binds


def test_skin_matches_the_reference(tmp_path):
    path, binds = skin_file(tmp_path / "skin.glb")
    source = read_gltf(path, fps=8)
    joints = np.concatenate([JOINTS_0, JOINTS_1], axis=1)
    weights = np.concatenate([WEIGHTS_0, WEIGHTS_1], axis=1) / 255.0
    reference = []
    for t in source.metadata["times"]:
        root_r = ref_sample(SKIN_KEYS, ROOT_ROTATIONS, "LINEAR", t, rotation=True)
        tip_r = ref_sample(SKIN_KEYS, TIP_ROTATIONS, "LINEAR", t, rotation=True)
        worlds = [lambda p, r=root_r: ref_local(ROOT_T, r, [1, 1, 1], p),
                  lambda p, r=root_r, q=tip_r: ref_local(ROOT_T, r, [1, 1, 1],
                                                         ref_local(TIP_T, q, TIP_S, p))]
        frame = []
        for v, point in enumerate(SKIN_POINTS):
            blended = np.zeros(3)
            for joint, weight in zip(joints[v], weights[v]):
                bound = (binds[joint] @ [*point, 1.0])[:3]
                blended += weight * worlds[joint](bound)
            frame.append(blended)
        reference.append(frame)
    assert source.n_frames == 9
    assert_close(source.read(0, 5), reference, scale=2)


def test_skin_at_rest_is_the_bind_pose(tmp_path):
    # Frame 0 is the rest pose (the first keys are the rest rotations): G IBM = I.
    path, _ = skin_file(tmp_path / "skin.glb")
    frame = read_gltf(path).read(0, 5)[0]
    np.testing.assert_allclose(frame, SKIN_POINTS, atol=1e-6)


# ------------------------------------------------------------------------------------------
# Containers: .gltf text, external buffers, the dispatch.


@pytest.mark.parametrize("external", [False, True])
def test_gltf_text_reads_like_the_glb(tmp_path, external):
    b = Builder()
    node = b.node(name="n", mesh=b.mesh(BASE, [[0, 1, 2]]))
    b.clip("slide", [(node, "translation", f32([0, 1]), f32([[0, 0, 0], [1, 0, 0]]), "LINEAR")])
    glb = read_gltf(b.write(tmp_path / "a.glb"), fps=4)
    text = read_gltf(b.write_gltf(tmp_path / "a.gltf", external), fps=4)
    np.testing.assert_array_equal(text.read(0, 4), glb.read(0, 4))
    np.testing.assert_array_equal(text.faces, glb.faces)


def test_open_source_takes_glb_and_its_options(tmp_path):
    path = trs_file(tmp_path / "trs.glb")
    with open_source(path, animation="move", mesh="child", fps=16) as source:
        assert isinstance(source, GltfSource)
        assert source.n_vertices == 6 and source.metadata["fps"] == 16.0
    input_error(lambda: open_source(path, faces=np.zeros((1, 3), int), animation="move"), path,
                "carries its own faces")
    npz = tmp_path / "a.npz"
    write_npz(npz, Animation(np.zeros((2, 3, 3), np.float32), [[0, 1, 2]]))
    input_error(lambda: open_source(npz, animation="move", fps=24), npz,
                "animation applies only to glTF inputs, not to a .npz file")
    input_error(lambda: open_source(npz, fps=24), npz, "fps applies only to glTF and USD inputs")
    with pytest.raises(ValueError, match="fps must be a positive number"):
        read_gltf(path, animation="move", fps=0)


# ------------------------------------------------------------------------------------------
# The sink: a round trip, validity, atomic writes.


def _frames(n_frames=5, n_vertices=7, seed=1):
    rng = np.random.default_rng(seed)
    return (rng.standard_normal((n_frames, n_vertices, 3)) * 10).astype(np.float32)


FACES = np.array([[0, 1, 2], [2, 3, 4], [4, 5, 6], [6, 0, 3], [1, 1, 5]])  # one degenerate


def _round_trip_tolerance(frames):
    # Targets are float32 differences from frame 0: half a step of the difference, then of the sum.
    return float(np.spacing(np.abs(frames - frames[0]).max()) + np.spacing(np.abs(frames).max()))


def test_round_trip(tmp_path):
    frames = _frames()
    path = tmp_path / "out.glb"
    with open_sink(path, 5, 7, FACES, fps=12.5) as sink:
        assert isinstance(sink, GltfSink) and sink.axis == "frames"
        sink.write(3, 5, frames[3:])
        sink.write(0, 3, frames[:3])
    source = open_source(path)
    assert source.metadata["fps"] == 12.5
    np.testing.assert_allclose(source.metadata["times"], np.arange(5) / 12.5)
    np.testing.assert_array_equal(source.faces, FACES)
    assert np.abs(source.read(0, 7) - frames).max() <= _round_trip_tolerance(frames)
    np.testing.assert_array_equal(source.read(0, 7)[0], frames[0])  # the base: exact


def test_output_structure(tmp_path):
    frames = _frames()
    path = tmp_path / "out.glb"
    with open_sink(path, 5, 7, FACES) as sink:
        sink.write(0, 5, frames)
    gltf = pygltflib.GLTF2().load(str(path))  # an independent parser
    primitive = gltf.meshes[0].primitives[0]
    assert primitive.mode == 4 and len(primitive.targets) == 5
    sampler = gltf.animations[0].samplers[0]
    assert sampler.interpolation == "STEP"
    assert gltf.animations[0].channels[0].target.path == "weights"
    blob = gltf.binary_blob()

    def values(index, dtype, width):
        accessor = gltf.accessors[index]
        view = gltf.bufferViews[accessor.bufferView]
        start = view.byteOffset + (accessor.byteOffset or 0)
        return np.frombuffer(blob, dtype, accessor.count * width, start).reshape(accessor.count, width)

    np.testing.assert_allclose(values(sampler.input, "<f4", 1)[:, 0], np.arange(5) / 30.0)  # default
    np.testing.assert_array_equal(values(sampler.output, "<f4", 1).reshape(5, 5), np.eye(5))
    np.testing.assert_array_equal(values(primitive.attributes.POSITION, "<f4", 3), frames[0])
    np.testing.assert_array_equal(values(primitive.targets[2]["POSITION"], "<f4", 3),
                                  frames[2] - frames[0])
    for target in primitive.targets:  # POSITION accessors need exact bounds
        accessor = gltf.accessors[target["POSITION"]]
        data = values(target["POSITION"], "<f4", 3)
        assert accessor.min == data.min(axis=0).tolist() and accessor.max == data.max(axis=0).tolist()


def test_large_vertex_counts_take_32_bit_indices(tmp_path):
    count = 70_000
    frames = np.stack([np.arange(count * 3, dtype=np.float32).reshape(count, 3) * s
                       for s in (1, 2)])
    faces = np.array([[0, count - 1, 1], [2, 3, count - 2]])
    path = tmp_path / "big.glb"
    with open_sink(path, 2, count, faces) as sink:
        sink.write(0, 2, frames)
    assert pygltflib.GLTF2().load(str(path)).accessors[0].componentType == UINT
    source = open_source(path)
    np.testing.assert_array_equal(source.faces, faces)
    np.testing.assert_array_equal(source.read(0, count), frames)


def test_sink_writes_atomically(tmp_path):
    path = tmp_path / "out.glb"
    sink = open_sink(path, 5, 7, FACES)
    sink.write(0, 2, _frames()[:2])
    with pytest.raises(ValueError, match="never written"):
        sink.close()
    assert list(tmp_path.iterdir()) == []
    with open_sink(path, 5, 7, FACES) as sink:
        sink.write(0, 5, _frames())
    with pytest.raises(OutputExistsError):
        open_sink(path, 5, 7, FACES)
    with pytest.raises(RuntimeError), open_sink(path, 5, 7, FACES, overwrite=True) as sink:
        sink.write(0, 5, _frames(seed=2))
        raise RuntimeError("interrupted")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.glb"]
    np.testing.assert_array_equal(open_source(path).read(0, 7)[0], _frames()[0])  # the old one


def test_sink_kind_and_arguments(tmp_path):
    assert sink_kind("x.GLB") == "glb" and sink_kind("x.glb", "glb") == "glb"
    with pytest.raises(ValueError, match="needs a path ending in .glb"):
        sink_kind("x.npz", "glb")
    with pytest.raises(ValueError, match="fps must be a positive number"):
        GltfSink(tmp_path / "a.glb", 2, 3, [[0, 1, 2]], fps=-1)
    with pytest.raises(ValueError, match="exceed the 4 GiB"):
        GltfSink(tmp_path / "a.glb", 20_000, 20_000, [[0, 1, 2]])
    with pytest.raises(ValueError, match="takes frames blocks"):
        open_sink(tmp_path / "a.glb", 2, 3, [[0, 1, 2]], axis="vertices")


# ------------------------------------------------------------------------------------------
# Bad files: one-line errors naming the file and the field.


def _one_mesh(**mesh_options) -> Builder:
    b = Builder()
    node = b.node(name="n", mesh=b.mesh(BASE, [[0, 1, 2], [2, 1, 3]], name="quad", **mesh_options))
    b.clip("slide", [(node, "translation", f32([0, 1]), f32([[0, 0, 0], [1, 0, 0]]), "LINEAR")])
    return b


def _primitive(b: Builder) -> dict:
    return b.json["meshes"][0]["primitives"][0]


@pytest.mark.parametrize("cut", [6, 30, -10])
def test_truncated_glb(tmp_path, cut):
    path = tmp_path / "cut.glb"
    path.write_bytes(_one_mesh().glb()[:cut])
    input_error(lambda: read_gltf(path), path, "truncated GLB")


def test_bad_magic_and_json(tmp_path):
    path = tmp_path / "bad.glb"
    path.write_bytes(b"glTX" + _one_mesh().glb()[4:])
    input_error(lambda: read_gltf(path), path, "not a GLB file", "bad magic")
    data = bytearray(_one_mesh().glb())
    data[20:22] = b"{{"
    path.write_bytes(bytes(data))
    input_error(lambda: read_gltf(path), path, "JSON is not valid")
    text = tmp_path / "bad.gltf"
    text.write_text('{"asset": {"version": "2.0"}, ')
    input_error(lambda: read_gltf(text), text, "JSON is not valid")
    text.write_text('{"asset": {"version": "1.0"}}')
    input_error(lambda: read_gltf(text), text, "asset.version is '1.0'")
    missing = tmp_path / "none.glb"
    input_error(lambda: read_gltf(missing), missing, "no such file")


def _edit(b: Builder, change) -> Builder:
    change(b)
    return b


def _set_accessor(index_of, **fields):
    def change(b):
        b.json["accessors"][index_of(b)].update(fields)
    return change


def _position(b):
    return _primitive(b)["attributes"]["POSITION"]


def _nan_position(b):
    data = bytearray(b.blob)
    start = b.json["bufferViews"][b.json["accessors"][_position(b)]["bufferView"]]["byteOffset"]
    data[start + 16:start + 20] = struct.pack("<f", float("nan"))
    b.blob = data


POSITION = "meshes[0] 'quad'.primitives[0].attributes.POSITION (accessors[0])"
BAD_ACCESSORS = [
    ("position VEC2", _set_accessor(_position, type="VEC2", count=6),
     [POSITION, "is VEC2 FLOAT", "expected VEC3"]),
    ("position shorts", _set_accessor(_position, componentType=USHORT),
     [POSITION, "UNSIGNED_SHORT", "expected VEC3 of FLOAT"]),
    ("float indices", _set_accessor(lambda b: _primitive(b)["indices"], componentType=FLOAT),
     ["meshes[0] 'quad'.primitives[0].indices (accessors[1])", "is SCALAR FLOAT"]),
    ("past the view", _set_accessor(_position, count=40),
     [f"{POSITION} needs", "bytes of bufferViews[0]"]),
    ("bad view", _set_accessor(_position, bufferView=99),
     [f"{POSITION}.bufferView refers to bufferViews[99], but the file has"]),
    ("nan", _nan_position, [f"{POSITION}: element 1 is not finite"]),
]


@pytest.mark.parametrize("change, fragments", [c[1:] for c in BAD_ACCESSORS],
                         ids=[c[0] for c in BAD_ACCESSORS])
def test_bad_accessors(tmp_path, change, fragments):
    path = _edit(_one_mesh(), change).write(tmp_path / "bad.glb")
    input_error(lambda: read_gltf(path), path, *fragments)


def test_index_out_of_range(tmp_path):
    b = Builder()
    node = b.node(mesh=b.mesh(BASE, [[0, 1, 2], [2, 1, 4]], name="quad"))
    b.clip("slide", [(node, "translation", f32([0, 1]), f32([[0, 0, 0], [1, 0, 0]]), "LINEAR")])
    path = b.write(tmp_path / "bad.glb")
    input_error(lambda: read_gltf(path), path, "meshes[0] 'quad'.primitives[0].indices",
                "index 4 at position 5 is not below the primitive's 4 vertices")


def test_mismatched_counts(tmp_path):
    b = _one_mesh(targets=[TARGET_0[:3]])
    b.json["nodes"][0]["weights"] = [0.5]
    path = b.write(tmp_path / "target.glb")
    input_error(lambda: read_gltf(path), path, "primitives[0].targets[0].POSITION has 3 elements",
                "POSITION has 4")
    b = _one_mesh()
    b.json["animations"][0]["samplers"][0]["output"] = b.accessor(f32([[0, 0, 0]] * 3), "VEC3")
    path = b.write(tmp_path / "sampler.glb")
    input_error(lambda: read_gltf(path), path, "animations[0] 'slide'.samplers[0]",
                "output holds 3 elements", "2 LINEAR keys of translation need 2")


def test_joint_index_out_of_range(tmp_path):
    b, _ = skin_builder()
    joints = b.json["accessors"][_primitive(b)["attributes"]["JOINTS_0"]]
    start = b.json["bufferViews"][joints["bufferView"]]["byteOffset"]
    b.blob[start + 4 * 2] = 7  # vertex 2's first joint
    path = b.write(tmp_path / "bad.glb")
    input_error(lambda: read_gltf(path), path, "meshes[0].primitives[0] JOINTS: joint 7 (vertex 2)",
                "not below the 2 joints of skins[0]")


def test_unnormalized_byte_weights_are_refused(tmp_path):
    b = Builder()
    root = b.node(name="root")
    b.json["skins"] = [{"joints": [root]}]
    attributes = {"JOINTS_0": b.accessor([[0, 0, 0, 0]] * 4, "VEC4", UBYTE),
                  "WEIGHTS_0": b.accessor([[255, 0, 0, 0]] * 4, "VEC4", UBYTE)}
    b.node(mesh=b.mesh(BASE, [[0, 1, 2]], **attributes), skin=0)
    b.clip("turn", [(root, "rotation", f32([0, 1]), f32([[0, 0, 0, 1]] * 2), "LINEAR")])
    path = b.write(tmp_path / "bad.glb")
    input_error(lambda: read_gltf(path), path, "attributes.WEIGHTS_0", "is VEC4 UNSIGNED_BYTE;",
                "UNSIGNED_BYTE normalized")


def test_bad_animations(tmp_path):
    b = _one_mesh()
    del b.json["animations"]
    path = b.write(tmp_path / "still.glb")
    input_error(lambda: read_gltf(path), path, "no animation")
    b = _one_mesh()
    b.json["animations"][0]["samplers"][0]["input"] = b.accessor(f32([1, 0.5]), "SCALAR")
    path = b.write(tmp_path / "times.glb")
    input_error(lambda: read_gltf(path), path, "samplers[0].input", "not strictly increasing (key 1)")
    b = _one_mesh()
    b.json["animations"][0]["samplers"][0]["input"] = b.accessor(f32([0, np.inf]), "SCALAR")
    path = b.write(tmp_path / "inf.glb")
    input_error(lambda: read_gltf(path), path, "samplers[0].input (accessors[", "element 1 is not finite")
    b = _one_mesh()
    b.json["animations"][0]["samplers"][0]["interpolation"] = "BEZIER"
    path = b.write(tmp_path / "interp.glb")
    input_error(lambda: read_gltf(path), path, "samplers[0].interpolation is 'BEZIER'")
    b = _one_mesh()
    b.json["animations"][0]["channels"][0]["target"]["path"] = "pointer"
    path = b.write(tmp_path / "path.glb")
    input_error(lambda: read_gltf(path), path, "channels[0].target.path is 'pointer'")
    b = _one_mesh()
    b.json["animations"][0]["channels"][0]["target"]["path"] = "weights"
    path = b.write(tmp_path / "weights.glb")
    input_error(lambda: read_gltf(path), path, "animates the weights of nodes[0]", "no morph targets")


def test_non_triangles_and_extensions(tmp_path):
    b = _one_mesh()
    _primitive(b)["mode"] = 1
    path = b.write(tmp_path / "lines.glb")
    input_error(lambda: read_gltf(path), path, "meshes[0] 'quad'.primitives[0] has mode 1 (LINES)",
                "only triangles")
    b = _one_mesh()
    del _primitive(b)["indices"]
    path = b.write(tmp_path / "four.glb")
    input_error(lambda: read_gltf(path), path, "4 vertices (no indices) is not a multiple of 3")
    b = _one_mesh()
    b.json["extensionsRequired"] = b.json["extensionsUsed"] = ["KHR_draco_mesh_compression"]
    path = b.write(tmp_path / "draco.glb")
    input_error(lambda: read_gltf(path), path, "requires the extension KHR_draco_mesh_compression")


def test_sparse_positions(tmp_path):
    b = _one_mesh()
    accessor = b.json["accessors"][_position(b)]
    accessor["sparse"] = {"count": 1,
                          "indices": {"bufferView": b.view(np.array([2], "<u1").tobytes()),
                                      "componentType": UBYTE},
                          "values": {"bufferView": b.view(f32([[5, 5, 5]]).astype("<f4").tobytes())}}
    frames = read_gltf(b.write(tmp_path / "sparse.glb"), fps=1).read(0, 4)
    np.testing.assert_array_equal(frames[0], [[0, 0, 0], [1, 0, 0], [5, 5, 5], [1, 1, 0]])
    accessor["sparse"]["indices"]["bufferView"] = b.view(np.array([9], "<u1").tobytes())
    path = b.write(tmp_path / "bad.glb")
    input_error(lambda: read_gltf(path), path, "accessors[0].sparse.indices must be strictly "
                "increasing and below the accessor's count 4")


# ------------------------------------------------------------------------------------------
# The shared Fox and RobotExpressive files against the data sets baked from them.

GLTF_DATA = DATA / "gltf"
BAKED = [("Fox.glb", "Survey", "fox_survey"), ("Fox.glb", "Walk", "fox_walk"),
         ("Fox.glb", "Run", "fox_run")] + [
    ("RobotExpressive.glb", clip, f"robot_expressive_{clip.lower()}")
    for clip in ("Dance", "Death", "Jump", "Running", "Walking", "Wave")]


def _shared_file(name: str) -> Path:
    path = GLTF_DATA / name
    if not path.is_file():
        pytest.skip(f"evaluation data {path} is absent (it is kept outside the repository)")
    return path


def weld(frames: np.ndarray, faces: np.ndarray):
    """The data sets' weld: vertices whose positions are bit-identical in every frame become one,
    in first-occurrence order; faces re-indexed."""
    count = frames.shape[1]
    trajectories = np.ascontiguousarray(frames.transpose(1, 0, 2)).reshape(count, -1)
    _, first, inverse = np.unique(trajectories.view(np.uint32), axis=0, return_index=True,
                                  return_inverse=True)
    rank = np.empty(len(first), dtype=np.int64)
    rank[np.argsort(first)] = np.arange(len(first))
    return frames[:, np.sort(first)], rank[inverse.ravel()][faces]


@pytest.mark.parametrize("file, clip, dataset", BAKED, ids=[b[2] for b in BAKED])
def test_shared_files_match_their_baked_data_sets(file, clip, dataset):
    path = _shared_file(file)
    baked = DATA / dataset / f"{dataset}.npz"
    if not baked.is_file():
        pytest.skip(f"evaluation data {baked} is absent (it is kept outside the repository)")
    with np.load(baked) as data:
        expected_vertices, expected_faces = data["vertices"], data["faces"]
    source = read_gltf(path, animation=clip, fps=24)
    assert source.metadata["animation"] == clip and source.metadata["source_file"] == file
    vertices, faces = weld(source.read(0, source.n_vertices), source.faces)
    assert vertices.shape == expected_vertices.shape
    np.testing.assert_array_equal(faces, expected_faces)
    flat = expected_vertices.reshape(-1, 3)
    diagonal = np.linalg.norm(flat.max(axis=0) - flat.min(axis=0))
    # Measured: at most 2.6e-7 of the diagonal (Fox Run, between keys), about 1 float32 step.
    error = np.abs(vertices.astype(np.float64) - expected_vertices).max()
    assert error < 1e-6 * diagonal, error / diagonal


def test_shared_files_default_rates_and_clip_list():
    fox = _shared_file("Fox.glb")
    input_error(lambda: read_gltf(fox), fox, "several clips",
                "animations[0] 'Survey', animations[1] 'Walk', animations[2] 'Run'")
    assert read_gltf(fox, animation="Survey").metadata["fps"] == 24.0
    # Run's last keys lie off the 1/24 s grid (1.0, 1.075, 1.1167, 1.1583 s): the default 30.
    assert read_gltf(fox, animation="Run").metadata["fps"] == 30.0
    robot = read_gltf(_shared_file("RobotExpressive.glb"), animation="Wave")
    assert robot.metadata["fps"] == 24.0 and robot.n_frames == 45
    assert len(robot.metadata["parts"]) == 19 and robot.metadata["mesh"] is None
