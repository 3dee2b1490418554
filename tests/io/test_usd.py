"""USD inputs and outputs (coddyac_batch.io.usd): stages built here with pxr, read frame range by
frame range, written back and read again; bad files give one-line errors naming file, prim,
frame and field, and are never modified."""

from __future__ import annotations

import hashlib
import os
import pickle
import sys

import numpy as np
import pytest
from pxr import Gf, Sdf, Usd, UsdGeom, UsdUtils, Vt

from coddyac_batch.errors import OutputExistsError
from coddyac_batch.io import StoreSource, USDSink, USDSource, open_sink, open_source, write_store
from coddyac_batch.io.dispatch import sink_kind
from coddyac_batch.io.triangulate import reverse_winding, triangulate
from tests.io._io_helpers import bits_equal, input_error

# Two quads sharing an edge and a triangle beside them (7 points, 4 + 4 + 3 corners).
BASE = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [0, 1, 0], [1, 1, 0], [2, 1, 0], [3, 0.5, 0]],
                dtype=np.float32)
COUNTS = [4, 4, 3]
INDICES = [0, 1, 4, 3, 1, 2, 5, 4, 2, 6, 5]
TIMES = [1.0, 3.0, 5.0, 7.0, 9.0]


def _frames(n: int = len(TIMES), seed: int = 0) -> np.ndarray:
    """(n, 7, 3) float32 frames: the base mesh moved by awkward float32 values."""
    rng = np.random.default_rng(seed)
    return (BASE + rng.standard_normal((n, 1, 1)) + rng.standard_normal((n, 7, 3)) * 0.01
            ).astype(np.float32)


def _stage(path):
    stage = Usd.Stage.CreateNew(str(path))
    stage.SetTimeCodesPerSecond(48.0)
    stage.SetFramesPerSecond(24.0)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    return stage


def _mesh(stage, prim: str, frames=None, times=TIMES, counts=COUNTS, indices=INDICES,
          points=None):
    """A mesh whose points are time-sampled (``frames`` at ``times``) or static (``points``)."""
    mesh = UsdGeom.Mesh.Define(stage, prim)
    mesh.CreateFaceVertexCountsAttr(counts)
    mesh.CreateFaceVertexIndicesAttr(indices)
    attr = mesh.CreatePointsAttr()
    if points is not None:
        attr.Set(Vt.Vec3fArray.FromNumpy(np.asarray(points, np.float32)))
    for t, frame in zip(times, [] if frames is None else frames):
        attr.Set(Vt.Vec3fArray.FromNumpy(frame), t)
    return mesh


def _quads(path, frames=None, prim="/World/Quads", **options):
    """A file holding one mesh with time-sampled points; returns its frames and the mesh (whose
    stage lives as long as it is referenced: save it again after changing the mesh)."""
    frames = _frames() if frames is None else frames
    stage = _stage(path)
    UsdGeom.Xform.Define(stage, "/World")
    _mesh(stage, prim, frames, **options)
    stage.GetRootLayer().Save()
    return frames, _Edited(stage, UsdGeom.Mesh(stage.GetPrimAtPath(prim)))


class _Edited:
    """A mesh and the stage that keeps it valid (a schema object holds its stage weakly)."""

    def __init__(self, stage, mesh) -> None:
        self.stage, self.mesh = stage, mesh

    def save(self) -> None:
        self.stage.GetRootLayer().Save()


def _opened_mesh(path, prim: str):
    """(stage, mesh) of a written file: the stage must outlive every use of the mesh."""
    stage = Usd.Stage.Open(str(path))
    return stage, UsdGeom.Mesh(stage.GetPrimAtPath(prim))


def _usdz(path, frames=None):
    """A .usdz package of a .usdc holding the quads."""
    inner = path.with_suffix(".usdc")
    frames, _ = _quads(inner, frames)
    assert UsdUtils.CreateNewUsdzPackage(Sdf.AssetPath(str(inner)), str(path))
    inner.unlink()
    return frames


def _input(tmp_path, suffix: str):
    path = tmp_path / f"input{suffix}"
    frames = _usdz(path) if suffix == ".usdz" else _quads(path)[0]
    return path, frames


def _digest(path) -> str:
    return hashlib.sha256(open(path, "rb").read()).hexdigest()


def _points_gets(monkeypatch) -> list[float]:
    """The times of every ``points`` Get from now on (Usd.Attribute.Get wrapped)."""
    times = []
    original = Usd.Attribute.Get

    def counting(attribute, *args):
        if attribute.GetName() == "points":
            times.append(float(args[0]) if args else None)
        return original(attribute, *args)

    monkeypatch.setattr(Usd.Attribute, "Get", counting)
    return times


# -- reading ------------------------------------------------------------------------------------


@pytest.mark.parametrize("suffix", [".usda", ".usdc", ".usd", ".usdz"])
def test_authored_time_samples_are_the_frames(tmp_path, suffix):
    path, frames = _input(tmp_path, suffix)
    before = _digest(path)
    with open_source(path) as source:
        assert isinstance(source, USDSource)
        assert (source.n_frames, source.n_vertices) == (5, 7)
        bits_equal(frames, source.read(0, 7))
        meta = source.metadata
    assert _digest(path) == before  # the input is never modified
    assert meta["time_codes"] == TIMES and meta["frames"] == "authored"
    assert meta["time_codes_per_second"] == 48.0 and meta["frames_per_second"] == 24.0
    assert meta["fps"] == 24.0  # a sample every 2 time codes at 48 per second
    assert (meta["prim"], meta["space"], meta["file"]) == ("/World/Quads", "local", path.name)
    assert (meta["up_axis"], meta["meters_per_unit"]) == ("Z", 1.0)
    assert meta["transform"] == [float(x) for x in np.eye(4).reshape(-1)]


def test_polygons_are_triangulated_and_kept(tmp_path):
    path, _ = _input(tmp_path, ".usda")
    source = USDSource(path)
    expected, _ = triangulate(COUNTS, INDICES, BASE)
    np.testing.assert_array_equal(source.faces, expected)
    assert source.faces.tolist() == [[0, 1, 4], [0, 4, 3], [1, 2, 5], [1, 5, 4], [2, 6, 5]]
    sizes, corners = source.polygons
    assert (sizes.dtype, corners.dtype) == (np.int32, np.int64)
    assert sizes.tolist() == COUNTS and corners.tolist() == INDICES
    assert source.metadata["triangulated"] is True


def test_triangles_as_they_came_need_no_polygons(tmp_path):
    path = tmp_path / "tris.usdc"
    _quads(path, counts=[3, 3], indices=[0, 1, 3, 1, 4, 3])
    source = USDSource(path)
    assert source.polygons is None and source.metadata["triangulated"] is False
    assert source.faces.tolist() == [[0, 1, 3], [1, 4, 3]]


@pytest.mark.parametrize("cache_bytes", [0, 12 * 5 * 3, 1 << 20])
def test_frame_range_reads_equal_the_whole(tmp_path, cache_bytes):
    path, frames = _input(tmp_path, ".usdc")
    source = USDSource(path, cache_bytes=cache_bytes)
    for first in range(5):
        for last in range(first + 1, 6):
            for start, stop in [(0, 7), (2, 5), (6, 7), (3, 3)]:
                block = source.read_frames(start, stop, first, last)
                bits_equal(frames[first:last, start:stop], block)
                block[...] = 0  # the caller owns the block: the cache must not be touched
    bits_equal(frames[:, 1:6], source.read(1, 6))


def test_a_frame_range_gets_only_its_frames(tmp_path, monkeypatch):
    path, _ = _input(tmp_path, ".usdc")
    source = USDSource(path)
    gets = _points_gets(monkeypatch)
    source.read_frames(0, 7, 2, 4)
    assert gets == [5.0, 7.0]
    gets.clear()
    source.read_frames(3, 5, 1, 2)
    assert gets == [3.0]


def test_a_pass_over_vertex_blocks_gets_each_frame_once_within_the_cache(tmp_path, monkeypatch):
    path, frames = _input(tmp_path, ".usdc")
    cached, uncached = USDSource(path), USDSource(path, cache_bytes=0)
    gets = _points_gets(monkeypatch)
    for start in range(0, 7, 2):
        bits_equal(frames[:, start:start + 2], cached.read(start, min(7, start + 2)))
    assert gets == TIMES  # the first block's Gets kept the blocks ahead
    gets.clear()
    for start in range(0, 7, 2):
        uncached.read(start, min(7, start + 2))
    assert gets == TIMES * 4  # without a cache: every frame once per block


@pytest.mark.parametrize("chunk_frames", [None, 2])
def test_ingest_reads_frame_blocks(tmp_path, monkeypatch, chunk_frames):
    path, frames = _input(tmp_path, ".usdc")
    source = open_source(path)
    gets = _points_gets(monkeypatch)
    write_store(tmp_path / "store.zarr", source, chunk_vertices=3, chunk_frames=chunk_frames)
    # Frame chunks (chunk_frames=2: read_frames of 2 frames) or every frame (a version-1 store:
    # read by vertex blocks): either way each frame is got once, the cache holding its vertices.
    assert sorted(gets) == TIMES
    store = StoreSource(tmp_path / "store.zarr")
    bits_equal(frames, store.read(0, 7))
    np.testing.assert_array_equal(store.faces, source.faces)


def test_a_binary_file_is_not_held_open_between_reads(tmp_path):
    if not os.path.exists("/proc/self/maps"):
        pytest.skip("needs /proc/self/maps")
    path, _ = _input(tmp_path, ".usdc")
    source = USDSource(path)
    source.read(0, 7)
    with open("/proc/self/maps") as maps:
        assert str(path) not in maps.read()


def test_a_source_pickles_and_reads_the_same(tmp_path):
    for suffix in (".usda", ".usdc"):
        path, frames = _input(tmp_path, suffix)
        source = USDSource(path)
        source.read(0, 7)
        copy = pickle.loads(pickle.dumps(source))
        bits_equal(frames[1:3], copy.read_frames(0, 7, 1, 3))
        assert copy.metadata == source.metadata


def test_an_animated_ancestor_gives_world_space_points(tmp_path):
    path = tmp_path / "rig.usda"
    stage = _stage(path)
    rig = UsdGeom.Xform.Define(stage, "/Rig")
    translate = rig.AddTranslateOp()
    translate.Set(Gf.Vec3d(0, 0, 0), 0.0)
    translate.Set(Gf.Vec3d(10, 20, 0), 10.0)
    rig.AddRotateZOp().Set(90.0)  # applied first: (x, y, z) -> (-y, x, z), then the translation
    _mesh(stage, "/Rig/Body", points=BASE)
    stage.GetRootLayer().Save()
    source = open_source(path)
    assert source.metadata["space"] == "world" and "transform" not in source.metadata
    assert source.metadata["time_codes"] == [0.0, 10.0]
    rotated = np.stack([-BASE[:, 1], BASE[:, 0], BASE[:, 2]], axis=1)
    expected = np.stack([rotated, rotated + [10, 20, 0]]).astype(np.float32)
    np.testing.assert_allclose(source.read(0, 7), expected, atol=1e-5)


def test_frames_are_the_union_of_the_points_and_transform_samples(tmp_path):
    path = tmp_path / "union.usdc"
    stage = _stage(path)
    UsdGeom.Xform.Define(stage, "/Rig").AddTranslateOp().Set(Gf.Vec3d(1, 0, 0), 10.0)
    stage.GetPrimAtPath("/Rig").GetAttribute("xformOp:translate").Set(Gf.Vec3d(0, 0, 0), 0.0)
    frames = _frames(2)
    _mesh(stage, "/Rig/M", frames, times=[0.0, 5.0])
    stage.GetRootLayer().Save()
    source = USDSource(path)
    assert source.time_codes == [0.0, 5.0, 10.0]
    got = source.read(0, 7)
    np.testing.assert_allclose(got[1], frames[1] + [0.5, 0, 0], atol=1e-6)
    np.testing.assert_allclose(got[2], frames[1] + [1, 0, 0], atol=1e-6)  # last sample held


def test_a_static_parent_transform_is_kept_in_the_metadata(tmp_path):
    path = tmp_path / "placed.usdc"
    stage = _stage(path)
    UsdGeom.Xform.Define(stage, "/Placed").AddTranslateOp().Set(Gf.Vec3d(5, 6, 7))
    frames = _frames()
    _mesh(stage, "/Placed/M", frames)
    stage.GetRootLayer().Save()
    source = USDSource(path)
    bits_equal(frames, source.read(0, 7))  # local space: the points as authored
    matrix = np.array(source.metadata["transform"]).reshape(4, 4)
    np.testing.assert_array_equal(matrix[3, :3], [5, 6, 7])
    out = tmp_path / "out.usdc"
    _write_all(source, out)
    _, mesh = _opened_mesh(out, "/Placed/M")
    placed = mesh.ComputeLocalToWorldTransform(1.0)
    np.testing.assert_array_equal(np.array(placed), matrix)


def test_fps_resamples_the_stage_time_range(tmp_path):
    path = tmp_path / "resample.usda"
    stage = _stage(path)
    stage.SetStartTimeCode(0.0)
    stage.SetEndTimeCode(8.0)
    frames = _frames(3)
    _mesh(stage, "/M", frames, times=[0.0, 4.0, 8.0])
    stage.GetRootLayer().Save()
    source = open_source(path, fps=12)  # 48 time codes per second: a frame every 4
    assert source.time_codes == [0.0, 4.0, 8.0]
    source = open_source(path, fps=24)
    assert source.time_codes == [0.0, 2.0, 4.0, 6.0, 8.0]
    meta = source.metadata
    assert (meta["frames"], meta["fps"]) == ("resampled", 24.0)
    got = source.read(0, 7)
    bits_equal(frames[1], got[2])
    np.testing.assert_allclose(got[1], (frames[0] + frames[1]) / 2, atol=1e-6)


def test_fps_without_a_time_range_spans_the_samples(tmp_path):
    path, _ = _input(tmp_path, ".usda")
    assert USDSource(path, fps=48).time_codes == [1.0 + k for k in range(9)]


@pytest.mark.parametrize("fps", [0, -24, float("nan"), "fast"])
def test_a_bad_fps_is_refused(tmp_path, fps):
    path, _ = _input(tmp_path, ".usda")
    input_error(lambda: USDSource(path, fps=fps), path, "fps=", "positive")


def test_prim_picks_one_of_several_animated_meshes(tmp_path):
    path = tmp_path / "two.usda"
    stage = _stage(path)
    first, second = _frames(seed=1), _frames(seed=2)
    _mesh(stage, "/A", first)
    _mesh(stage, "/B", second)
    stage.GetRootLayer().Save()
    input_error(lambda: open_source(path), path, "2 animated meshes", "/A, /B", "prim=PATH")
    bits_equal(second, open_source(path, prim="/B").read(0, 7))


def test_a_static_mesh_is_read_only_when_named(tmp_path):
    path = tmp_path / "static.usda"
    stage = _stage(path)
    _mesh(stage, "/Still", points=BASE)
    stage.GetRootLayer().Save()
    input_error(lambda: open_source(path), path, "no animated mesh", "/Still", "prim=PATH")
    source = open_source(path, prim="/Still")
    assert source.n_frames == 1 and source.time_codes == [0.0]
    bits_equal(BASE[None], source.read(0, 7))


def test_holes_are_kept_and_written_back(tmp_path):
    path = tmp_path / "holes.usda"
    _, edited = _quads(path)
    edited.mesh.CreateHoleIndicesAttr([1])
    edited.save()
    source = USDSource(path)
    assert source.metadata["holes"] == [1]
    assert source.n_faces == 5  # the hole's triangles are coded: its corners move like the rest
    out = tmp_path / "out.usda"
    _write_all(source, out)
    _, written = _opened_mesh(out, "/World/Quads")
    assert list(written.GetHoleIndicesAttr().Get()) == [1]
    assert USDSource(out).metadata["holes"] == [1]


def _normals(faces, points):
    a, b, c = (points[faces[:, k]] for k in range(3))
    return np.cross(b - a, c - a)


def test_a_left_handed_mesh_gets_right_handed_faces_and_polygons(tmp_path):
    path = tmp_path / "left.usdc"
    frames, edited = _quads(path)
    edited.mesh.CreateOrientationAttr(UsdGeom.Tokens.leftHanded)
    edited.save()
    source = USDSource(path)
    rewound = reverse_winding(COUNTS, INDICES)
    assert source.polygons[1].tolist() == rewound.tolist() == [0, 3, 4, 1, 1, 4, 5, 2, 2, 5, 6]
    as_authored, _ = triangulate(COUNTS, INDICES, frames[0])
    # Each triangle faces away from where the same corners read right-handed would face.
    assert (np.einsum("ij,ij->i", _normals(source.faces, frames[0]),
                      _normals(as_authored, frames[0])) < 0).all()
    assert source.metadata["orientation"] == "leftHanded"
    out = tmp_path / "out.usda"
    _write_all(source, out)
    _, written = _opened_mesh(out, "/World/Quads")
    assert written.GetOrientationAttr().Get() == UsdGeom.Tokens.leftHanded
    assert list(written.GetFaceVertexIndicesAttr().Get()) == INDICES  # as they came in


def test_left_handed_triangles_are_flipped_and_written_back(tmp_path):
    path = tmp_path / "left.usda"
    _, edited = _quads(path, counts=[3, 3], indices=[0, 1, 3, 1, 4, 3])
    edited.mesh.CreateOrientationAttr(UsdGeom.Tokens.leftHanded)
    edited.save()
    source = USDSource(path)
    assert source.polygons is None and source.metadata["triangulated"] is False
    assert source.faces.tolist() == [[0, 3, 1], [1, 3, 4]]
    out = tmp_path / "out.usdc"
    _write_all(source, out)
    _, written = _opened_mesh(out, "/World/Quads")
    assert written.GetOrientationAttr().Get() == UsdGeom.Tokens.leftHanded
    assert list(written.GetFaceVertexIndicesAttr().Get()) == [0, 1, 3, 1, 4, 3]


def test_a_constant_time_sampled_topology_is_accepted(tmp_path):
    path = tmp_path / "sampled.usda"
    _, edited = _quads(path)
    for t in TIMES:
        edited.mesh.GetFaceVertexIndicesAttr().Set(INDICES, t)
    edited.save()
    assert USDSource(path).polygons[1].tolist() == INDICES


# -- writing ------------------------------------------------------------------------------------


def _write_all(source, out, **options) -> None:
    with open_sink(out, source.n_frames, source.n_vertices, source.faces,
                   polygons=source.polygons, metadata=source.metadata, **options) as sink:
        sink.write(0, source.n_frames, source.read(0, source.n_vertices))


@pytest.mark.parametrize("suffix", [".usda", ".usdc", ".usd", ".usdz"])
@pytest.mark.parametrize("out_suffix", [".usdc", ".usda", ".usd", ".usdz"])
def test_round_trip(tmp_path, suffix, out_suffix):
    path, frames = _input(tmp_path, suffix)
    source = open_source(path)
    out = tmp_path / f"out{out_suffix}"
    assert sink_kind(out) == "usd"
    sink = open_sink(out, 5, 7, source.faces, polygons=source.polygons, metadata=source.metadata)
    assert isinstance(sink, USDSink) and sink.axis == "frames"
    sink.write(3, 5, source.read_frames(0, 7, 3, 5))  # frame blocks in any order
    sink.write(0, 3, source.read_frames(0, 7, 0, 3))
    assert not out.exists()
    sink.close()
    assert not [n for n in os.listdir(tmp_path) if n.startswith(".")]  # no staging left
    back = open_source(out)
    bits_equal(frames, back.read(0, 7))
    np.testing.assert_array_equal(back.faces, source.faces)
    for mine, theirs in zip(back.polygons, source.polygons):
        np.testing.assert_array_equal(mine, theirs)
    for key, value in source.metadata.items():
        if key != "file":
            assert back.metadata[key] == value, key


def test_the_output_is_a_proper_stage(tmp_path):
    path, frames = _input(tmp_path, ".usdc")
    out = tmp_path / "out.usdc"
    _write_all(open_source(path), out)
    stage = Usd.Stage.Open(str(out))
    assert stage.GetDefaultPrim().GetPath() == Sdf.Path("/World")
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    assert (stage.GetTimeCodesPerSecond(), stage.GetFramesPerSecond()) == (48.0, 24.0)
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (1.0, 9.0)
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/World/Quads"))
    assert mesh.GetExtentAttr().GetTimeSamples() == TIMES
    for t, frame in zip(TIMES, frames):
        extent = np.array(mesh.GetExtentAttr().Get(t))
        np.testing.assert_array_equal(extent, [frame.min(axis=0), frame.max(axis=0)])
    assert UsdGeom.Mesh(stage.GetPrimAtPath("/World/Quads")).GetPointsAttr().GetTimeSamples() \
        == TIMES


@pytest.mark.parametrize("suffix", [".usdc", ".usda", ".usdz"])
def test_usd_validators_find_nothing_wrong_with_an_output(tmp_path, suffix):
    validation = pytest.importorskip("pxr.UsdValidation")  # usd-core 24.11 and later
    path, _ = _input(tmp_path, ".usdc")
    out = tmp_path / f"out{suffix}"
    _write_all(open_source(path), out)
    validators = validation.ValidationRegistry().GetOrLoadAllValidators()
    errors = validation.ValidationContext(validators).Validate(Usd.Stage.Open(str(out)))
    assert [(e.GetName(), e.GetMessage()) for e in errors] == []
    bare = Usd.Stage.Open(str(path))  # the checks do check: a stage without a defaultPrim
    bare.GetRootLayer().ClearDefaultPrim()
    assert validation.ValidationContext(validators).Validate(bare)


def test_frames_go_to_disk_as_they_come(tmp_path):
    def written() -> int:
        return sum(f.stat().st_size for f in tmp_path.rglob("*") if f.is_file())

    faces = np.array([[0, 1, 2]])
    sink = USDSink(tmp_path / "out.usdc", 3, 1000, faces, save_bytes=1)
    sizes = [written()]
    rng = np.random.default_rng(5)  # distinct values: crate files compress repetitive arrays
    for f in range(3):
        sink.write(f, f + 1, rng.standard_normal((1, 1000, 3)))
        sizes.append(written())
    sink.close()
    assert all(b - a >= 12 * 1000 for a, b in zip(sizes, sizes[1:])), sizes


def test_triangles_alone_are_written_as_triangles(tmp_path):
    path, frames = _input(tmp_path, ".usda")
    source = USDSource(path)
    out = tmp_path / "tris.usda"
    with open_sink(out, 5, 7, source.faces, metadata=source.metadata) as sink:
        sink.write(0, 5, frames)
    _, mesh = _opened_mesh(out, "/World/Quads")
    assert list(mesh.GetFaceVertexCountsAttr().Get()) == [3] * 5
    assert list(mesh.GetFaceVertexIndicesAttr().Get()) == source.faces.reshape(-1).tolist()
    # A triangulated subdivision surface would be another surface: written unsubdivided.
    assert mesh.GetSubdivisionSchemeAttr().Get() == UsdGeom.Tokens.none


def test_an_output_without_time_codes_counts_frames(tmp_path):
    out = tmp_path / "plain.usdc"
    faces = np.array([[0, 1, 2]])
    with open_sink(out, 3, 3, faces) as sink:
        sink.write(0, 3, np.zeros((3, 3, 3)))
    stage = Usd.Stage.Open(str(out))
    assert stage.GetTimeCodesPerSecond() == 24.0
    assert stage.GetDefaultPrim().GetPath() == Sdf.Path("/Mesh")
    assert USDSource(out).time_codes == [0.0, 1.0, 2.0]
    with open_sink(tmp_path / "fps.usdc", 3, 3, faces, fps=30) as sink:
        sink.write(0, 3, np.zeros((3, 3, 3)))
    assert USDSource(tmp_path / "fps.usdc").metadata["time_codes_per_second"] == 30.0
    # Another kind's timing in seconds (glTF's "times"), as time codes at its rate.
    seconds = {"fps": 10.0, "times": [0.5, 0.6, 0.8]}
    with open_sink(tmp_path / "times.usdc", 3, 3, faces, metadata=seconds) as sink:
        sink.write(0, 3, np.zeros((3, 3, 3)))
    np.testing.assert_allclose(USDSource(tmp_path / "times.usdc").time_codes, [5.0, 6.0, 8.0])


def test_an_unfinished_or_aborted_output_leaves_nothing(tmp_path):
    faces = np.array([[0, 1, 2]])
    sink = open_sink(tmp_path / "a.usdc", 3, 3, faces)
    sink.write(0, 2, np.zeros((2, 3, 3)))
    with pytest.raises(ValueError, match=r"frames \[2, 3\) were never written"):
        sink.close()
    with pytest.raises(RuntimeError), open_sink(tmp_path / "b.usda", 3, 3, faces) as sink:
        sink.write(0, 3, np.zeros((3, 3, 3)))
        raise RuntimeError("interrupted")
    assert os.listdir(tmp_path) == []


def test_an_existing_output_is_replaced_only_when_asked(tmp_path):
    out = tmp_path / "out.usdc"
    out.write_bytes(b"old")
    faces = np.array([[0, 1, 2]])
    with pytest.raises(OutputExistsError):
        open_sink(out, 1, 3, faces)
    sink = open_sink(out, 1, 3, faces, overwrite=True)
    sink.write(0, 1, np.ones((1, 3, 3)))
    assert out.read_bytes() == b"old"  # until the new one is complete
    sink.close()
    bits_equal(np.ones((1, 3, 3)), USDSource(out).read(0, 3))


def test_bad_sink_arguments_are_refused(tmp_path):
    faces = np.array([[0, 1, 2]])
    with pytest.raises(ValueError, match="time_codes"):
        USDSink(tmp_path / "a.usdc", 2, 3, faces, metadata={"time_codes": [0.0]})
    with pytest.raises(ValueError, match="increasing"):
        USDSink(tmp_path / "a.usdc", 2, 3, faces, metadata={"time_codes": [1.0, 1.0]})
    with pytest.raises(ValueError, match="polygons"):
        USDSink(tmp_path / "a.usdc", 1, 3, faces, polygons=([4], [0, 1, 2]))
    with pytest.raises(ValueError, match="prim"):
        USDSink(tmp_path / "a.usdc", 1, 3, faces, metadata={"prim": "no path"})
    with pytest.raises(ValueError, match="ends in"):
        USDSink(tmp_path / "a.obj", 1, 3, faces)
    assert os.listdir(tmp_path) == []


# -- bad files ----------------------------------------------------------------------------------


def test_corrupt_files_give_one_line_errors(tmp_path):
    path, _ = _input(tmp_path, ".usdc")
    data = path.read_bytes()
    cases = {
        "truncated.usdc": (data[: len(data) // 2], "truncated"),
        "empty.usdc": (b"", "not a readable USD file"),
        "garbage.usda": (b"#usda 1.0\ndef Mesh \"M\" { point3f[] points = [(1, 2 }\n",
                         "parse error"),
        "notzip.usdz": (b"this is not a zip archive", "not a readable USD file"),
    }
    for name, (content, fragment) in cases.items():
        bad = tmp_path / name
        bad.write_bytes(content)
        message = input_error(lambda: open_source(bad), bad, fragment)
        assert "pxrInternal" not in message and "Error in" not in message
    input_error(lambda: USDSource(tmp_path / "missing.usda"), tmp_path / "missing.usda",
                "no such file")
    (tmp_path / "dir.usdc").mkdir()
    input_error(lambda: USDSource(tmp_path / "dir.usdc"), tmp_path / "dir.usdc", "directory")


def _text_stage(tmp_path, body: str, name: str = "bad.usda"):
    path = tmp_path / name
    path.write_text("#usda 1.0\n" + body)
    return path


_QUAD_TOPOLOGY = "int[] faceVertexCounts = [4]\n int[] faceVertexIndices = [0, 1, 2, 3]\n"
_QUAD_POINTS = "[(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)]"


def test_points_of_another_type_are_refused(tmp_path):
    path = _text_stage(tmp_path, f'def Mesh "M" {{ double3[] points.timeSamples = {{ '
                                 f'0: {_QUAD_POINTS}, 1: {_QUAD_POINTS} }}\n{_QUAD_TOPOLOGY} }}\n')
    input_error(lambda: open_source(path), path, "prim /M", "frame 0", "'points'", "double3[]",
                "expected point3f[]")


def test_no_mesh_and_unknown_prims_are_refused(tmp_path):
    empty = _text_stage(tmp_path, 'def Xform "X" {}\n', "empty.usda")
    input_error(lambda: open_source(empty), empty, "no animated mesh", "no UsdGeom.Mesh")
    input_error(lambda: open_source(empty, prim="/Nope"), empty, "prim /Nope", "no such prim")
    input_error(lambda: open_source(empty, prim="/X"), empty, "prim /X is a Xform, not a Mesh")
    input_error(lambda: open_source(empty, prim="X Y"), empty, "not an absolute prim path")


@pytest.mark.parametrize(("counts", "indices", "fragments"), [
    ([4, 4], [0, 1, 4, 3, 1, 2, 5], ("'faceVertexCounts' adds up to 8", "'faceVertexIndices' has 7")),
    ([4], [0, 1, 4, 9], ("'faceVertexIndices' [3] is 9", "outside the 7 points")),
    ([4, 2], [0, 1, 4, 3, 1, 2], ("'faceVertexCounts' [1] is 2", "at least 3 corners")),
    ([], [], ("'faceVertexCounts' is empty",)),
])
def test_inconsistent_topology_is_refused(tmp_path, counts, indices, fragments):
    path = tmp_path / "bad.usdc"
    _quads(path, counts=counts, indices=indices)
    input_error(lambda: USDSource(path), path, "prim /World/Quads", *fragments)


def test_a_topology_changing_over_time_is_refused(tmp_path):
    path = tmp_path / "changing.usda"
    _, edited = _quads(path)
    edited.mesh.GetFaceVertexIndicesAttr().Set(INDICES, 1.0)
    edited.mesh.GetFaceVertexIndicesAttr().Set([3, 4, 1, 0] + INDICES[4:], 5.0)
    edited.save()
    input_error(lambda: USDSource(path), path, "'faceVertexIndices' changes over time",
                "time 5")


def test_a_point_count_changing_between_samples_is_refused_at_its_frame(tmp_path):
    path = tmp_path / "count.usdc"
    _, edited = _quads(path)
    edited.mesh.GetPointsAttr().Set(Vt.Vec3fArray.FromNumpy(BASE[:6]), 5.0)
    edited.save()
    del edited  # the reader opens the file, not this stage's layer
    source = USDSource(path)
    source.read_frames(0, 7, 0, 2)  # frames before it read fine
    input_error(lambda: source.read(0, 7), path, "prim /World/Quads", "frame 2 (time 5)",
                "'points' has 6 points, frame 0 has 7")


def test_non_finite_points_name_the_frame_and_vertex(tmp_path):
    frames = _frames()
    frames[3, 4, 1] = np.nan
    frames[4, 2, 0] = np.inf
    path = tmp_path / "nan.usdc"
    _quads(path, frames)
    source = USDSource(path)
    input_error(lambda: source.read(0, 7), path, "frame 3", "vertex 4")
    input_error(lambda: source.read_frames(1, 7, 4, 5), path, "frame 4", "vertex 2")
    bits_equal(frames[:3], source.read_frames(0, 7, 0, 3))


def test_keywords_of_other_kinds_are_refused(tmp_path):
    path, _ = _input(tmp_path, ".usda")
    input_error(lambda: open_source(path, faces=np.array([[0, 1, 2]])), path, "carries its own faces")
    npz = tmp_path / "a.npz"
    np.savez(npz, vertices=np.zeros((1, 3, 3), np.float32), faces=np.array([[0, 1, 2]]))
    input_error(lambda: open_source(npz, prim="/M"), npz, "prim applies only to USD inputs")
    input_error(lambda: open_source(path, animation="run"), path,
                "animation applies only to glTF inputs, not to a USD file")


def test_importing_the_package_does_not_import_pxr():
    import subprocess

    code = "import sys, coddyac_batch.io; print('pxr' in sys.modules)"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "False"
