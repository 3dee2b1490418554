"""Tested against a real client (issue 15): Blender animates a quad mesh, exports it to USD, the
installed ``coddyac`` compresses and decompresses it, and Blender imports what decompress wrote.

Blender is here as a Python module (``bpy`` 5.2, Python 3.13 only), in an environment of its
own that ``make test-blender`` builds; elsewhere (``make test``, Python 3.11) this module is
skipped. The scene: a cube subdivided into 1536 quads (the Subdivision Surface modifier applied,
so that the exported mesh is quads and not a subdivision cage), a Simple Deform twist whose angle
is keyframed and a Wave modifier deforming it, over frames 1 to 48; the object either moves
(keyframed location and rotation: coddyac reads the points in world space and writes them so)
or stays where it was put (rotated, scaled and moved once: coddyac reads the points as authored
and writes the transform back on the mesh). Every comparison is in world space
(``matrix_world``), which is where the two must agree.

What is compared, frame by frame, is what Blender itself evaluates: the original scene's mesh,
Blender's import of its own export (``scene.usdc``, which shows Blender's export and import add
no axis or unit conversion here) and Blender's import of the decompressed file (``back.usdc``,
read through the Mesh Sequence Cache modifier Blender gives time-sampled points). Blender runs in
this process; coddyac and Pixar's ``pxr`` run in subprocesses of this environment, as a user
runs them (Blender carries a USD library of its own, which is not mixed with usd-core's here).
"""

from __future__ import annotations

import contextlib
import ctypes
import json
import os
import re
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

bpy = pytest.importorskip(
    "bpy", reason="Blender's bpy module is not installed here (Python 3.13 only): run `make test-blender`")

#: The console script of the environment under test (the one bpy is installed in).
COMMAND = Path(sys.executable).parent / "coddyac"
FORMATS_DOC = Path(__file__).resolve().parents[2] / "docs" / "formats.md"
FRAME_START, FRAME_END = 1, 48
FRAMES = FRAME_END - FRAME_START + 1
#: A cube's 6 faces after 4 levels of Catmull-Clark: 6 x 4^4 quads on 6 x 4^4 + 2 vertices.
SUBDIVISION_LEVELS = 4
QUADS = 6 * 4 ** SUBDIVISION_LEVELS
VERTICES = QUADS + 2
#: Distances (scene units, metres; the scene is about 3 m across) that float32 rounding of the
#: points and of the world transforms may add between two evaluations of the same data.
ROUNDING = 1e-5
#: A line of Blender's own log or of an operator's report that says something went wrong.
_PROBLEM = re.compile(r"\b(ERROR|WARNING|Error|Warning)\b")
#: docs/formats.md's Blender command line for Alembic input, and the Python expression it runs.
_BLENDER_LINE = re.compile(r'(blender -b[^`\n]*?--python-expr "([^"`\n]+)")')

#: What a USD file holds, read by Pixar's usd-core in a subprocess (argument: the file): the
#: stage's timing and axes, the animated mesh's time samples, faces, and how far its authored
#: points move (the modifiers' deformation, before any transform).
_USD_FACTS = r"""
import json, sys
import numpy as np
from pxr import Usd, UsdGeom
stage = Usd.Stage.Open(sys.argv[1])
meshes = [UsdGeom.Mesh(p) for p in stage.Traverse()
          if p.IsA(UsdGeom.Mesh) and UsdGeom.Mesh(p).GetPointsAttr().GetNumTimeSamples()]
if not meshes:
    print(json.dumps({"animated_meshes": []}))
    sys.exit()
points = meshes[0].GetPointsAttr()
times = points.GetTimeSamples()
first = np.asarray(points.Get(times[0]), dtype=np.float64)
print(json.dumps({
    "animated_meshes": [str(m.GetPath()) for m in meshes],
    "time_samples": list(times),
    "start": stage.GetStartTimeCode(), "end": stage.GetEndTimeCode(),
    "time_codes_per_second": stage.GetTimeCodesPerSecond(),
    "frames_per_second": stage.GetFramesPerSecond(),
    "up_axis": str(UsdGeom.GetStageUpAxis(stage)),
    "meters_per_unit": UsdGeom.GetStageMetersPerUnit(stage),
    "face_vertex_counts": sorted(set(meshes[0].GetFaceVertexCountsAttr().Get())),
    "faces": len(meshes[0].GetFaceVertexCountsAttr().Get()),
    "points_motion": max(float(np.abs(np.asarray(points.Get(t), dtype=np.float64) - first).max())
                         for t in times),
}))
"""


# -- Blender -----------------------------------------------------------------------------------


@dataclass
class Evaluated:
    """A mesh as Blender evaluated it at every frame of the scene's range."""

    frames: np.ndarray          # (F, V, 3) float64, world space
    matrices: np.ndarray        # (F, 4, 4) float64, the object's matrix_world (column vectors)
    polygons: list[tuple]       # each polygon's vertex indices, from its first corner
    constant_topology: bool     # whether every frame had those polygons
    frame_range: tuple[int, int]
    fps: float
    modifiers: list[str]        # the object's modifier types
    messages: list[str]         # problems Blender logged or reported while importing


@contextlib.contextmanager
def _blender_output(lines: list[str]):
    """Collect what Blender prints (its C log on stderr, operator reports on stdout) into
    ``lines``: file descriptors 1 and 2 go to a temporary file meanwhile, and the C streams are
    flushed on either side so that nothing buffered lands in the wrong place."""
    libc = ctypes.CDLL(None)
    with tempfile.TemporaryFile(mode="w+b") as sink:
        sys.stdout.flush()
        sys.stderr.flush()
        libc.fflush(None)
        saved = [os.dup(1), os.dup(2)]
        os.dup2(sink.fileno(), 1)
        os.dup2(sink.fileno(), 2)
        try:
            yield
        finally:
            sys.stdout.flush()
            sys.stderr.flush()
            libc.fflush(None)
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            for fd in saved:
                os.close(fd)
            sink.seek(0)
            text = sink.read().decode("utf-8", "replace")
            sys.stdout.write(text)  # still shown by pytest on a failure
            lines.extend(text.splitlines())


#: How the object is placed: keyframed ("moving": coddyac reads the points in world space and
#: writes them so) or put somewhere once ("placed": coddyac reads the authored points and writes
#: the object's transform back on the mesh).
PLACEMENTS = ("moving", "placed")


def build_scene(placement: str = "moving"):
    """A fresh scene (factory settings, nothing in it) with the animated quad mesh; returns its
    object. Deterministic: the Alembic test builds it again and gets the same frames."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = FRAME_START, FRAME_END
    scene.render.fps = 24
    bpy.ops.mesh.primitive_cube_add(size=2.0)
    obj = bpy.context.active_object
    subdivision = obj.modifiers.new("Subdivision", "SUBSURF")
    subdivision.levels = subdivision.render_levels = SUBDIVISION_LEVELS
    bpy.ops.object.modifier_apply(modifier=subdivision.name)
    twist = obj.modifiers.new("Twist", "SIMPLE_DEFORM")
    twist.deform_method, twist.deform_axis = "TWIST", "Z"
    for frame, degrees in ((FRAME_START, 0.0), (FRAME_END, 120.0)):
        twist.angle = np.radians(degrees)
        twist.keyframe_insert("angle", frame=frame)
    wave = obj.modifiers.new("Wave", "WAVE")
    wave.height, wave.width, wave.speed = 0.2, 0.8, 0.1
    if placement == "moving":
        for frame, location, turn in ((FRAME_START, (0, 0, 0), 0.0), (FRAME_END, (1.5, -0.5, 0.75), 90.0)):
            obj.location = location
            obj.rotation_euler = (0.0, 0.0, np.radians(turn))
            obj.keyframe_insert("location", frame=frame)
            obj.keyframe_insert("rotation_euler", frame=frame)
    else:
        obj.location = (0.5, -1.0, 2.0)
        obj.rotation_euler = (np.radians(30.0), 0.0, np.radians(45.0))
        obj.scale = (1.5, 1.5, 1.5)
    return obj


def evaluate(obj, messages: list[str] | None = None) -> Evaluated:
    """``obj``'s evaluated mesh at every frame of the scene (modifiers, caches and transform
    applied), in world space."""
    scene = bpy.context.scene
    frames, matrices, polygons, constant = [], [], None, True
    for frame in range(scene.frame_start, scene.frame_end + 1):
        scene.frame_set(frame)
        evaluated = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
        mesh = evaluated.to_mesh()
        try:
            local = np.empty(3 * len(mesh.vertices), np.float32)
            mesh.vertices.foreach_get("co", local)
            matrix = np.array(evaluated.matrix_world, dtype=np.float64)
            frames.append(local.reshape(-1, 3).astype(np.float64) @ matrix[:3, :3].T + matrix[:3, 3])
            matrices.append(matrix)
            these = [tuple(p.vertices) for p in mesh.polygons]
        finally:
            evaluated.to_mesh_clear()
        if polygons is None:
            polygons = these
        constant = constant and these == polygons
    return Evaluated(np.stack(frames), np.stack(matrices), polygons, constant, (scene.frame_start, scene.frame_end),
                     scene.render.fps / scene.render.fps_base,
                     [m.type for m in obj.modifiers], list(messages or []))


def import_usd(path: Path) -> Evaluated:
    """Blender's import of a USD file into an empty scene (the importer's defaults: the scene
    takes the stage's frame range), evaluated at every frame."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    lines: list[str] = []
    with _blender_output(lines):
        result = bpy.ops.wm.usd_import(filepath=str(path))
    assert result == {"FINISHED"}, f"Blender's USD import of {path.name}: {result}"
    meshes = [o for o in bpy.context.scene.objects if o.type == "MESH"]
    assert len(meshes) == 1, f"{path.name}: Blender imported {len(meshes)} meshes"
    return evaluate(meshes[0], [line for line in lines if _PROBLEM.search(line)])


def export_usd(path: Path) -> None:
    """The scene to USD as an animator would export it: the operator's defaults (modifiers
    evaluated, render settings), with the animation and without materials."""
    result = bpy.ops.wm.usd_export(filepath=str(path), export_animation=True, export_materials=False)
    assert result == {"FINISHED"}, f"Blender's USD export: {result}"


# -- coddyac and usd-core, in subprocesses ------------------------------------------------------


def coddyac(*args) -> str:
    """Run the installed console script; its standard output, or a failure naming what it said."""
    done = subprocess.run([str(COMMAND), *map(str, args)], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, f"coddyac {' '.join(map(str, args))}: {done.stderr.strip()}"
    return done.stdout


def usd_facts(path: Path) -> dict:
    done = subprocess.run([sys.executable, "-c", _USD_FACTS, str(path)], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, f"reading {path.name} with usd-core: {done.stderr.strip()}"
    return json.loads(done.stdout)


def round_trip(usd: Path, root: Path, name: str) -> tuple[Path, dict]:
    """Compress ``usd`` (as issue 15 names it: KG 0.5) and decompress it to ``NAME.usdc``;
    returns the decompressed file and the archive's ``inspect --json``."""
    archive, back = root / f"{name}.cdy", root / f"{name}.usdc"
    coddyac("compress", usd, archive, "--target-kg", "0.5", "--quiet")
    coddyac("decompress", archive, back, "--quiet")
    return back, json.loads(coddyac("inspect", archive, "--json"))


def world_distances(a: Evaluated, b: Evaluated) -> np.ndarray:
    """(F, V) distance of each vertex of ``b`` from the same vertex of ``a``, frame by frame."""
    assert a.frames.shape == b.frames.shape, f"{a.frames.shape} frames x vertices x 3 vs {b.frames.shape}"
    return np.linalg.norm(a.frames - b.frames, axis=2)


# -- the round trip of a Blender scene through USD ----------------------------------------------


@dataclass
class RoundTrip:
    placement: str            # PLACEMENTS
    original: Evaluated       # the scene Blender animated
    scene: Evaluated          # Blender's import of its export, scene.usdc
    back: Evaluated           # Blender's import of what coddyac decompressed, back.usdc
    scene_usd: dict           # usd_facts of scene.usdc
    back_usd: dict            # usd_facts of back.usdc
    inspect: dict             # coddyac inspect --json of the archive


@pytest.fixture(scope="module", params=PLACEMENTS)
def usd_round_trip(request, tmp_path_factory) -> RoundTrip:
    root = tmp_path_factory.mktemp(f"blender-{request.param}")
    obj = build_scene(request.param)
    original = evaluate(obj)
    export_usd(root / "scene.usdc")
    back, inspect = round_trip(root / "scene.usdc", root, "back")
    return RoundTrip(request.param, original, import_usd(root / "scene.usdc"), import_usd(back),
                     usd_facts(root / "scene.usdc"), usd_facts(back), inspect)


def test_blender_exports_an_animated_quad_mesh(usd_round_trip):
    """The input is what the issue asks for, so that the other tests test something: Blender
    wrote 48 time-sampled frames of a quad mesh whose own points move (the modifiers), and
    coddyac read it in the space the placement calls for."""
    facts, original = usd_round_trip.scene_usd, usd_round_trip.original
    space = {"moving": "world", "placed": "local"}[usd_round_trip.placement]
    assert usd_round_trip.inspect["source"]["space"] == space
    assert facts["time_samples"] == [float(f) for f in range(FRAME_START, FRAME_END + 1)]
    assert (facts["faces"], facts["face_vertex_counts"]) == (QUADS, [4])
    assert facts["points_motion"] > 0.1
    assert original.frames.shape == (FRAMES, VERTICES, 3)
    assert original.constant_topology
    steps = np.linalg.norm(np.diff(original.frames, axis=0), axis=2).max(axis=1)
    assert steps.min() > 1e-3, f"frames {np.argmin(steps) + FRAME_START} and next are the same"


def test_blender_reads_its_own_export_unchanged(usd_round_trip):
    """Blender's export and import of the scene add no axis or unit conversion here (Z up,
    metres, no scale), so that what Blender imports can be compared with what it animated."""
    scene, original = usd_round_trip.scene, usd_round_trip.original
    assert (usd_round_trip.scene_usd["up_axis"], usd_round_trip.scene_usd["meters_per_unit"]) == ("Z", 1.0)
    assert scene.polygons == original.polygons
    assert world_distances(original, scene).max() <= ROUNDING


def test_decompressed_polygons_are_blenders(usd_round_trip):
    """Blender imports the same quads: every polygon's corners in the same cyclic order from the
    same first corner (the decoder may put the polygons in another order, so they are compared
    as sorted lists of tuples), in every frame."""
    run = usd_round_trip
    assert (run.inspect["polygons"], run.inspect["vertices"]) == (QUADS, VERTICES)
    assert (run.back_usd["faces"], run.back_usd["face_vertex_counts"]) == (QUADS, [4])
    assert run.back.constant_topology
    assert sorted(run.back.polygons) == sorted(run.original.polygons)


def coded_space(run: RoundTrip, evaluated: Evaluated) -> np.ndarray:
    """``evaluated``'s points in the space coddyac coded them in, and measured max_error in:
    world space for the moving object; the object's own space (its authored points) for the
    placed one, whose transform is the same at every frame."""
    if run.inspect["source"]["space"] == "world":
        return evaluated.frames
    inverse = np.linalg.inv(run.original.matrices[0])
    return evaluated.frames @ inverse[:3, :3].T + inverse[:3, 3]


def test_decompressed_points_are_within_the_codec_error(usd_round_trip):
    """Every vertex Blender evaluates from back.usdc is within the archive's max_error of the
    original scene's (scaled by the object's transform, where that was coded apart from the
    points), and the largest distance, in the space coddyac coded, is that max_error up to
    rounding: Blender sees exactly the decoded points, in the right place. The codec is lossy
    here and its error far smaller than the motion, so neither an exact copy nor a still frame
    would pass."""
    run = usd_round_trip
    reported = run.inspect["max_error"]
    coded = np.linalg.norm(coded_space(run, run.scene) - coded_space(run, run.back), axis=2)
    from_original = world_distances(run.original, run.back)
    # The world transform stretches a coded error by at most its largest singular value (1 for
    # the moving object's rotations, 1.5 for the placed one's scale).
    stretch = 1.0 if run.inspect["source"]["space"] == "world" else \
        float(np.linalg.svd(run.original.matrices[0][:3, :3], compute_uv=False).max())
    motion = np.linalg.norm(run.original.frames - run.original.frames[:1], axis=2).max()
    print(f"{run.placement}: max_error {reported:.6g}; Blender measures {coded.max():.6g} from its "
          f"import of scene.usdc, {from_original.max():.6g} (world) from the scene; motion {motion:.4g}")
    assert 0 < reported < motion / 10
    assert abs(coded.max() - reported) <= ROUNDING
    assert from_original.max() <= stretch * reported + ROUNDING
    assert (coded.max(axis=1) > 0).all(), "a frame came back exactly: nothing was coded?"


def test_time_codes_and_frame_range_round_trip(usd_round_trip):
    """back.usdc has scene.usdc's time samples, range and rates, and Blender plays it over the
    same 48 frames, from a Mesh Sequence Cache (time-sampled points, not a still mesh)."""
    scene, back = usd_round_trip.scene_usd, usd_round_trip.back_usd
    for key in ("time_samples", "start", "end", "time_codes_per_second", "frames_per_second", "up_axis",
                "meters_per_unit"):
        assert back[key] == scene[key], key
    assert usd_round_trip.inspect["frames"] == FRAMES
    imported = usd_round_trip.back
    assert (imported.frame_range, imported.fps) == ((FRAME_START, FRAME_END), 24.0)
    assert "MESH_SEQUENCE_CACHE" in imported.modifiers


def test_blender_reports_no_problem_importing(usd_round_trip):
    """Blender's importer logs nothing wrong (invalid faces, say, which it would 'correct')
    about the decompressed file, nor about its own export."""
    assert usd_round_trip.back.messages == []
    assert usd_round_trip.scene.messages == []


def test_import_problems_are_seen(tmp_path):
    """The check above can fail: Blender's complaint about a mesh whose faces name a missing
    point is caught from its output."""
    broken = tmp_path / "broken.usda"
    broken.write_text(
        '#usda 1.0\n(\n    startTimeCode = 1\n    endTimeCode = 2\n    upAxis = "Z"\n)\n'
        'def Mesh "M"\n{\n    int[] faceVertexCounts = [4, 4]\n'
        "    int[] faceVertexIndices = [0, 1, 2, 3, 1, 2, 3, 9]\n"
        "    point3f[] points.timeSamples = { 1: [(0,0,0), (1,0,0), (1,1,0), (0,1,0)],\n"
        "                                     2: [(0,0,1), (1,0,1), (1,1,1), (0,1,1)] }\n}\n")
    assert import_usd(broken).messages, "Blender said nothing about a face naming point 9 of 4"


# -- Alembic, converted to USD by the Blender line docs/formats.md gives ---------------------


def test_alembic_through_the_documented_blender_line(tmp_path):
    """coddyac reads no Alembic; docs/formats.md tells users to convert it with a Blender command.
    That command's Python expression, run in a fresh Blender (the bpy module starts from the
    factory startup file, default cube included, as ``blender -b`` does), turns Blender's
    Alembic export of the scene into a USD that compresses, decompresses and imports back with
    the scene's polygons and points within the codec's error, over the 48 frames."""
    found = _BLENDER_LINE.search(FORMATS_DOC.read_text(encoding="utf-8"))
    assert found, f"{FORMATS_DOC.name} has no `blender -b ... --python-expr \"...\"` line for Alembic"
    line, expression = found.groups()
    assert "in.abc" in expression and "out.usdc" in expression, line
    original = evaluate(build_scene())
    result = bpy.ops.wm.alembic_export(filepath=str(tmp_path / "in.abc"), start=FRAME_START, end=FRAME_END,
                                       as_background_job=False)
    assert result == {"FINISHED"}, f"Blender's Alembic export: {result}"
    done = subprocess.run([sys.executable, "-c", expression], cwd=tmp_path, capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, f"{line}: {done.stderr.strip()[-2000:]}"
    assert (tmp_path / "out.usdc").is_file(), f"{line} wrote no out.usdc"
    facts = usd_facts(tmp_path / "out.usdc")
    assert len(facts["animated_meshes"]) == 1, f"{line} wrote no mesh with time-sampled points"
    assert facts["time_samples"] == [float(f) for f in range(FRAME_START, FRAME_END + 1)], line
    try:
        back, inspect = round_trip(tmp_path / "out.usdc", tmp_path, "back")
    except AssertionError as exc:
        raise AssertionError(f"the output of the documented line ({line}): {exc}") from None
    imported = import_usd(back)
    assert imported.messages == []
    assert sorted(imported.polygons) == sorted(original.polygons)
    error = world_distances(original, imported).max()
    print(f"Alembic path: max_error {inspect['max_error']:.6g}, Blender measures {error:.6g}")
    assert 0 < error <= inspect["max_error"] + ROUNDING
