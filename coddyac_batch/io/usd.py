"""USD animations (``.usd``, ``.usda``, ``.usdc``, ``.usdz``): one mesh, read and written as time
samples, through Pixar's usd-core (``pxr``, imported only when a USD file is opened).

**Reading** (:class:`USDSource`). One ``UsdGeom.Mesh`` is read: ``prim=PATH``, or else the only
animated mesh of the stage (a mesh whose ``points`` have time samples, or whose own or an
ancestor's transform is animated; a single time sample counts). Its frames are:

- without ``fps``: the authored time samples, the union of those of ``points`` and of every
  animated transform above the mesh (the mesh's own included), in increasing order; a mesh with
  none has one frame, at the stage's start time code;
- with ``fps``: the stage's time range (``startTimeCode .. endTimeCode``, or the first and last
  authored sample when the stage has no range) sampled every ``timeCodesPerSecond / fps`` time
  codes; USD interpolates between the samples.

The space of the points: **world** when a transform of the mesh or of an ancestor is animated
(each frame's points go through ``ComputeLocalToWorldTransform`` at its time, in float64, then
float32), else **local**: the ``points`` exactly as authored, bit for bit, and the static
local-to-world matrix kept in ``metadata["transform"]`` so that an output can place the mesh
where it was.

Faces come from ``faceVertexCounts`` / ``faceVertexIndices`` (constant over time: a topology
that changes is refused). Polygons of four corners or more are cut into triangles for coding by
:func:`~.polygons.triangulate` (judged on the first frame's points), and kept in ``polygons``; a
``leftHanded`` mesh has its faces' winding reversed, so that ``faces`` and ``polygons`` are
always right-handed (the metadata's ``orientation`` lets an output wind them back).
``holeIndices`` (faces not drawn) are kept in the metadata; primvars (normals, UVs) and UsdSkel
skinning are not read.

Reading follows the rule of every source: a read returns only the frames asked for, calling
``points.Get`` once for each of them (one Get returns every point of a frame; the vertex range
is a slice of it). A read of every frame of a vertex range (:meth:`~.base.VertexSource.read`)
therefore gets every frame: to keep a pass over the vertex blocks (the one ``write_store``
makes of a short sequence) from getting every frame once for each block, the source keeps the
frames it got for the blocks ahead, up to ``cache_bytes`` (:data:`DEFAULT_CACHE_BYTES`): a pass
costs ``ceil(F x V x 12 / cache_bytes)`` gets of every frame. Between reads no file or memory map
is held for a binary (crate) file, which USD maps into memory; a text ``.usda`` file is parsed
into memory once and kept while the source is open (reparsing it for each read would cost more
than the points it holds).

**Writing** (:class:`USDSink`, ``axis == "frames"``): a stage with ``defaultPrim``, ``upAxis``,
``metersPerUnit``, ``timeCodesPerSecond``, ``framesPerSecond``, ``startTimeCode`` and
``endTimeCode``, and the mesh with its faces, a ``points`` time sample and an ``extent`` time sample
per frame. It is built as a binary crate file in a hidden temporary directory beside the output,
saved every ``save_bytes`` (:data:`DEFAULT_SAVE_BYTES`) of points so that its memory stays
bounded (USD appends each save to the crate file), and renamed into place at close (a ``.usda``
is exported from it then, holding the animation in memory while it is written as text; a
``.usdz`` is packaged from it).
"""

from __future__ import annotations

import contextlib
import math
import os
import re
import shutil
import zipfile
from pathlib import Path
from typing import NamedTuple

import numpy as np

from coddyac_batch.common.validate import one_line
from coddyac_batch.errors import InputError
from coddyac_batch.io.base import (
    DEFAULT_CHUNK_VERTICES,
    Sink,
    VertexSource,
    check_faces,
    check_polygons,
    polygon_faces,
)
from coddyac_batch.io.polygons import reverse_winding
from coddyac_batch.storage.atomic import _make_temporary_directory, prepare_file, publish_file

__all__ = [
    "DEFAULT_CACHE_BYTES",
    "DEFAULT_SAVE_BYTES",
    "DEFAULT_TIME_CODES_PER_SECOND",
    "USD_SUFFIXES",
    "USDSink",
    "USDSource",
]

#: The suffixes of USD files, read and written.
USD_SUFFIXES = (".usd", ".usda", ".usdc", ".usdz")
#: Bytes of frames a :class:`USDSource` keeps for the reads ahead (see the module documentation).
DEFAULT_CACHE_BYTES = 128 << 20
#: Bytes of points a :class:`USDSink` takes between two saves of its crate file.
DEFAULT_SAVE_BYTES = 64 << 20
#: The time codes per second of an output told nothing about its timing (USD's own default).
DEFAULT_TIME_CODES_PER_SECOND = 24.0
#: The prim path of an output's mesh when the metadata names none.
DEFAULT_PRIM = "/Mesh"
#: Bytes of frames got from one opening of a crate file, which USD maps into memory: the pages a
#: Get touched count as resident until the stage is closed, so a long read opens the file again
#: (an opening costs about a millisecond).
_MAPPED_BYTES = 32 << 20
#: Paths named at most in a message listing meshes.
_LISTED = 8
# The text of one error in a Tf.ErrorException: "Error in 'FUNCTION' at line N in file F : 'TEXT'".
_TF_ERROR = re.compile(r"in file \S+ : '(.*?)'(?=\s*(?:Error in|$))", re.DOTALL)
_PXR_NAMESPACE = re.compile(r"pxrInternal_\w+?__pxrReserved__::")
_CRATE_MAGIC = b"PXR-USDC"


def _usd_message(exc: BaseException) -> str:
    """The first (root-cause) error of a Tf.ErrorException on one line, without USD's source
    locations and namespaces."""
    text = str(exc)
    found = _TF_ERROR.findall(text)
    return one_line(_PXR_NAMESPACE.sub("", found[0] if found else text)) or type(exc).__name__


@contextlib.contextmanager
def _usd_errors(where: str):
    """Turn USD's errors (a corrupt value deep in a crate file, say) into a one-line InputError
    naming ``where``."""
    from pxr import Tf

    try:
        yield
    except Tf.ErrorException as exc:
        raise InputError(f"{where}: corrupt or unreadable USD data: {_usd_message(exc)}") from None


def _listing(paths: list[str]) -> str:
    shown = ", ".join(paths[:_LISTED])
    return shown if len(paths) <= _LISTED else f"{shown} and {len(paths) - _LISTED} more"


def _open_stage(name: str):
    """The stage of a USD file, or a one-line InputError naming the file."""
    from pxr import Tf, Usd

    if not os.path.exists(name):
        raise InputError(f"{name}: no such file")
    if os.path.isdir(name):
        raise InputError(f"{name}: is a directory, not a USD file")
    try:
        stage = Usd.Stage.Open(name, Usd.Stage.LoadAll)
    except Tf.ErrorException as exc:
        raise InputError(f"{name}: not a readable USD file: {_usd_message(exc)}") from None
    if stage is None:
        raise InputError(f"{name}: not a readable USD file")
    return stage


def _is_crate(name: str) -> bool:
    """Whether a USD file's root layer is binary (crate), which USD maps into memory: a
    ``.usdc`` (or ``.usd``) starting with the crate signature, or a ``.usdz`` package whose first
    file (its root layer) is a ``.usdc``."""
    try:
        with open(name, "rb") as fh:
            head = fh.read(len(_CRATE_MAGIC))
        if head.startswith(b"PK"):
            with zipfile.ZipFile(name) as package:
                names = package.namelist()
            return bool(names) and names[0].lower().endswith(".usdc")
    except (OSError, zipfile.BadZipFile):
        return False  # USD opened it: keep the stage rather than guess again
    return head == _CRATE_MAGIC


def _is_animated(mesh) -> bool:
    # One time sample counts: it is how a one-frame animation is written (by USDSink too).
    return mesh.GetPointsAttr().GetNumTimeSamples() > 0 or _transform_animated(mesh.GetPrim())


def _transform_chain(prim) -> list:
    """The Xformable prims from ``prim`` up to the root, ``prim`` first."""
    from pxr import UsdGeom

    chain = []
    while prim and not prim.IsPseudoRoot():
        if prim.IsA(UsdGeom.Xformable):
            chain.append(UsdGeom.Xformable(prim))
        prim = prim.GetParent()
    return chain


def _transform_animated(prim) -> bool:
    return any(x.TransformMightBeTimeVarying() for x in _transform_chain(prim))


def _is_prim_path(text: str) -> bool:
    """Whether ``text`` is an absolute prim path (``/Root/Mesh``)."""
    from pxr import Sdf

    return bool(Sdf.Path.IsValidPathString(text)[0]) and Sdf.Path(text).IsAbsolutePath() \
        and Sdf.Path(text).IsPrimPath()


def _pick_mesh(stage, name: str, prim):
    """The mesh to read: ``prim``, or the only animated mesh (one-line InputError otherwise)."""
    from pxr import Usd, UsdGeom

    meshes = [p for p in stage.Traverse(Usd.TraverseInstanceProxies()) if p.IsA(UsdGeom.Mesh)]
    paths = [str(p.GetPath()) for p in meshes]
    if prim is not None:
        text = str(prim)
        if not _is_prim_path(text):
            raise InputError(f"{name}: prim={text!r} is not an absolute prim path such as /Root/Mesh")
        found = stage.GetPrimAtPath(text)
        if not found:
            held = f"the meshes are {_listing(paths)}" if paths else "the stage holds no mesh"
            raise InputError(f"{name}: prim {text}: no such prim; {held}")
        if not found.IsA(UsdGeom.Mesh):
            kind = found.GetTypeName() or "typeless prim"
            raise InputError(f"{name}: prim {text} is a {kind}, not a Mesh")
        return UsdGeom.Mesh(found)
    if not meshes:
        raise InputError(f"{name}: no animated mesh: the stage holds no UsdGeom.Mesh")
    animated = [UsdGeom.Mesh(p) for p in meshes if _is_animated(UsdGeom.Mesh(p))]
    if not animated:
        raise InputError(
            f"{name}: no animated mesh: the meshes ({_listing(paths)}) have neither time-sampled "
            "points nor an animated transform; give prim=PATH to read one as a single frame"
        )
    if len(animated) > 1:
        found = [str(m.GetPath()) for m in animated]
        raise InputError(
            f"{name}: {len(found)} animated meshes ({_listing(found)}); choose one with prim=PATH"
        )
    return animated[0]


def _constant_ints(attr, field: str, where: str, required: bool = True) -> np.ndarray | None:
    """An int[] topology attribute as int64, the same at every time sample (InputError when
    it changes, is missing or has another type)."""
    from pxr import Vt

    times = attr.GetTimeSamples()
    value = attr.Get(times[0]) if times else attr.Get()
    if value is None:
        if required:
            raise InputError(f"{where}: field '{field}' has no value")
        return None
    if not isinstance(value, Vt.IntArray):
        raise InputError(f"{where}: field '{field}' holds {_value_type(value)} values, "
                         "expected int[]")
    first = np.array(value, dtype=np.int64)
    for t in times[1:]:
        other = attr.Get(t)
        if not isinstance(other, Vt.IntArray) or not np.array_equal(np.asarray(other), first):
            raise InputError(
                f"{where}: field '{field}' changes over time (time {t:g} differs from time "
                f"{times[0]:g}): the topology must be the same in every frame"
            )
    return first


def _value_type(value) -> str:
    from pxr import Sdf

    found = Sdf.GetValueTypeNameForValue(value) if value is not None else None
    return str(found) if found else type(value).__name__


def _topology(mesh, where: str, n_points: int) -> tuple[np.ndarray, np.ndarray, list[int]]:
    """(faceVertexCounts, faceVertexIndices, holeIndices) of a mesh, checked."""
    counts = _constant_ints(mesh.GetFaceVertexCountsAttr(), "faceVertexCounts", where)
    corners = _constant_ints(mesh.GetFaceVertexIndicesAttr(), "faceVertexIndices", where)
    if counts.size == 0:
        raise InputError(f"{where}: field 'faceVertexCounts' is empty: the mesh has no faces")
    small = counts < 3
    if small.any():
        f = int(np.argmax(small))
        raise InputError(f"{where}: field 'faceVertexCounts' [{f}] is {int(counts[f])}: a face "
                         "needs at least 3 corners")
    if int(counts.sum()) != corners.size:
        raise InputError(f"{where}: field 'faceVertexCounts' adds up to {int(counts.sum())} "
                         f"corners but field 'faceVertexIndices' has {corners.size}")
    outside = (corners < 0) | (corners >= n_points)
    if outside.any():
        c = int(np.argmax(outside))
        raise InputError(f"{where}: field 'faceVertexIndices' [{c}] is {int(corners[c])}, "
                         f"outside the {n_points} points")
    holes = _constant_ints(mesh.GetHoleIndicesAttr(), "holeIndices", where, required=False)
    holes = np.zeros(0, np.int64) if holes is None else holes
    wrong = (holes < 0) | (holes >= counts.size)
    if wrong.any():
        h = int(np.argmax(wrong))
        raise InputError(f"{where}: field 'holeIndices' [{h}] is {int(holes[h])}, outside the "
                         f"{counts.size} faces")
    return counts, corners, sorted(set(holes.tolist()))


def _frame_times(stage, mesh, world: bool, fps, where: str) -> tuple[list[float], str]:
    """The time codes of the frames (see the module documentation) and how they were chosen
    (``"authored"`` or ``"resampled"``)."""
    authored = set(mesh.GetPointsAttr().GetTimeSamples())
    if world:
        for xformable in _transform_chain(mesh.GetPrim()):
            if xformable.TransformMightBeTimeVarying():
                authored.update(xformable.GetTimeSamples())
    authored = sorted(authored)
    if fps is None:
        return ([float(t) for t in authored] or [float(stage.GetStartTimeCode())]), "authored"
    try:
        rate = float(fps)
    except (TypeError, ValueError):
        rate = math.nan
    if not math.isfinite(rate) or rate <= 0:
        raise InputError(f"{where}: fps={fps!r}; expected a positive number of frames per second")
    if stage.HasAuthoredTimeCodeRange():
        start, end = float(stage.GetStartTimeCode()), float(stage.GetEndTimeCode())
    elif authored:
        start, end = float(authored[0]), float(authored[-1])
    else:
        start = end = float(stage.GetStartTimeCode())
    if end < start:
        raise InputError(f"{where}: the stage's endTimeCode {end:g} is before its startTimeCode "
                         f"{start:g}")
    step = float(stage.GetTimeCodesPerSecond()) / rate
    count = int(math.floor((end - start) / step + 1e-9)) + 1
    return [start + k * step for k in range(count)], "resampled"


def _sequence_fps(times: list[float], time_codes_per_second: float, stage_fps: float) -> float:
    """Frames per second of authored frames: time codes per second over their spacing (the
    median spacing when uneven), or the stage's framesPerSecond for a single frame."""
    if len(times) < 2:
        return stage_fps
    return time_codes_per_second / float(np.median(np.diff(times)))


class _Opened(NamedTuple):
    """A stage open for reading, and what the reads use of it."""

    stage: object
    points: object
    xformable: object


class _Tile(NamedTuple):
    """Frames ``first .. last - 1`` of vertices ``start .. stop - 1``, as got."""

    first: int
    last: int
    start: int
    stop: int
    block: np.ndarray

    def covers(self, start: int, stop: int, first: int, last: int) -> bool:
        return (self.first <= first and last <= self.last and self.start <= start
                and stop <= self.stop)


class USDSource(VertexSource):
    """One mesh of a USD file as a :class:`~.base.VertexSource` (see the module documentation).

    Parameters
    ----------
    path : str or path-like
        A ``.usd``, ``.usda``, ``.usdc`` or ``.usdz`` file; opened read-only, never modified.
    prim : str, optional
        Absolute path of the mesh (``/Root/Geo/Mesh``); by default the only animated mesh.
    fps : float, optional
        Resample the stage's time range at this many frames per second, instead of reading the
        authored time samples.
    cache_bytes : int
        Frames kept for the reads ahead (0: none).

    Attributes
    ----------
    prim : str
        The mesh's path.
    time_codes : list of float
        The time code of each frame.
    space : {"local", "world"}
        Whether the points are the authored ones or went through the world transform.
    polygons : (sizes (P,) int32, corners (sum(sizes),) int64), or None
        ``faceVertexCounts`` and ``faceVertexIndices`` as they came in when a face has 4 corners
        or more (None: every face is a triangle, and ``faces`` are they), right-handed like
        ``faces``: a ``leftHanded`` mesh's faces have their winding reversed from the first
        corner (:func:`~.polygons.reverse_winding`), which an output told the orientation
        undoes. ``faces`` is their triangulation, face 0's ``sizes[0] - 2`` triangles first
        (see :func:`~.base.polygon_faces`).
    metadata : dict
        JSON-ready facts an output needs to give the animation back as it came:
        ``format`` ("usd"), ``file`` (the file name), ``prim``, ``space``, ``frames``
        ("authored" or "resampled"), ``time_codes``, ``time_codes_per_second`` and
        ``frames_per_second`` (the stage's), ``fps`` (the frame rate of the frames read: ``fps=``,
        or time codes per second over the spacing of the authored samples), ``up_axis``,
        ``meters_per_unit``, ``orientation``, ``subdivision_scheme``, ``holes`` (the hole
        faces, indices into the faces as they came in), ``triangulated`` (whether ``polygons``
        is set: the triangles are not the input's faces), and in local space ``transform``
        (the mesh's static local-to-world matrix, 16 numbers row by row, USD's row-vector
        convention).

    Raises
    ------
    InputError
        Missing, unreadable or corrupt file; no animated mesh, several without ``prim``, an
        unknown or non-mesh ``prim``; ``points`` that are not point3f[] or whose count changes;
        a face of fewer than 3 corners, counts that do not add up to the indices, an index
        outside the points, a topology changing over time, or a bad ``fps``; one line naming the
        file, the prim, the frame and the field. Non-finite points are reported by the reads
        (naming frame and vertex), like every source.
    """

    def __init__(self, path, prim: str | None = None, fps: float | None = None, *,
                 cache_bytes: int = DEFAULT_CACHE_BYTES) -> None:
        from pxr import UsdGeom

        name = os.fspath(path)
        self.source = name
        self.cache_bytes = max(0, int(cache_bytes))
        # Any vertex block costs the same Gets (each returns whole frames): the usual size.
        self.chunk_vertices = DEFAULT_CHUNK_VERTICES
        stage = _open_stage(name)
        with _usd_errors(name):
            mesh = _pick_mesh(stage, name, prim)
            self.prim = str(mesh.GetPath())
            self._where = f"{name}: prim {self.prim}"
            self.space = "world" if _transform_animated(mesh.GetPrim()) else "local"
            self.time_codes, how = _frame_times(stage, mesh, self.space == "world", fps,
                                                self._where)
            self.n_frames = len(self.time_codes)
            self._keep_stage = not _is_crate(name)
            opened = _Opened(stage, mesh.GetPointsAttr(), UsdGeom.Xformable(mesh.GetPrim()))
            local = self._authored_points(opened, 0, None)
            self.n_vertices = int(local.shape[0])
            if self.n_vertices == 0:
                raise InputError(f"{self._where}, frame 0 (time {self.time_codes[0]:g}): field "
                                 "'points' is empty")
            orientation, scheme, holes = self._read_faces(mesh, local)
            self.metadata = self._describe(stage, opened, how, fps, orientation, scheme, holes)
        self._held = opened if self._keep_stage else None
        self._tile: _Tile | None = None

    def _read_faces(self, mesh, points: np.ndarray) -> tuple[str, str, list[int]]:
        """Set ``faces`` and ``polygons`` from the mesh's topology (triangulated on ``points``);
        return its orientation, subdivision scheme and holes."""
        from pxr import UsdGeom

        counts, corners, holes = _topology(mesh, self._where, self.n_vertices)
        orientation = str(mesh.GetOrientationAttr().Get() or UsdGeom.Tokens.rightHanded)
        if orientation == UsdGeom.Tokens.leftHanded:
            # Right-handed, as every kind's faces: the triangles and the polygons they are cut
            # from wind the same way (an output winds them back, told the orientation).
            corners = reverse_winding(counts, corners)
        self.faces, self.polygons = polygon_faces(counts, corners, points, self.source)
        return orientation, str(mesh.GetSubdivisionSchemeAttr().Get()), holes

    def _describe(self, stage, opened: _Opened, how: str, fps, orientation: str, scheme: str,
                  holes: list[int]) -> dict:
        from pxr import UsdGeom

        per_second = float(stage.GetTimeCodesPerSecond())
        stage_fps = float(stage.GetFramesPerSecond())
        metadata = {
            "format": "usd",
            "file": os.path.basename(self.source),
            "prim": self.prim,
            "space": self.space,
            "frames": how,
            "time_codes": [float(t) for t in self.time_codes],
            "time_codes_per_second": per_second,
            "frames_per_second": stage_fps,
            "fps": float(fps) if how == "resampled" else _sequence_fps(self.time_codes,
                                                                         per_second, stage_fps),
            "up_axis": str(UsdGeom.GetStageUpAxis(stage)),
            "meters_per_unit": float(UsdGeom.GetStageMetersPerUnit(stage)),
            "orientation": orientation,
            "subdivision_scheme": scheme,
            "holes": holes,
            "triangulated": self.polygons is not None,
        }
        if self.space == "local":
            matrix = opened.xformable.ComputeLocalToWorldTransform(self.time_codes[0])
            metadata["transform"] = [float(x) for x in np.array(matrix).reshape(-1)]
        return metadata

    # -- reading ---------------------------------------------------------------------------

    def _open(self) -> _Opened:
        """The stage: the one held (text files), else opened again (crate files)."""
        from pxr import UsdGeom

        if self._held is not None:
            return self._held
        stage = _open_stage(self.source)
        prim = stage.GetPrimAtPath(self.prim)
        if not prim or not prim.IsA(UsdGeom.Mesh):
            raise InputError(f"{self._where}: the mesh is gone (the file changed after it was "
                             "opened)")
        opened = _Opened(stage, UsdGeom.Mesh(prim).GetPointsAttr(), UsdGeom.Xformable(prim))
        if self._keep_stage:
            self._held = opened
        return opened

    def _authored_points(self, opened: _Opened, frame: int, expected: int | None) -> np.ndarray:
        """The points of one frame as authored, a read-only (V, 3) float32 view of USD's array."""
        from pxr import Tf, Vt

        time = self.time_codes[frame]
        at = f"{self._where}, frame {frame} (time {time:g})"
        try:
            value = opened.points.Get(time)
        except Tf.ErrorException as exc:
            raise InputError(f"{at}: field 'points' cannot be read: {_usd_message(exc)}") from None
        if value is None:
            raise InputError(f"{at}: field 'points' has no value")
        if not isinstance(value, Vt.Vec3fArray):
            raise InputError(f"{at}: field 'points' holds {_value_type(value)} values, expected "
                             "point3f[]")
        points = np.asarray(value)
        if expected is not None and points.shape[0] != expected:
            raise InputError(f"{at}: field 'points' has {points.shape[0]} points, frame 0 has "
                             f"{expected}: the point count must not change")
        return points

    def _frame(self, opened: _Opened, frame: int, start: int, stop: int) -> np.ndarray:
        """Points ``start .. stop - 1`` of one frame, in the source's space."""
        part = self._authored_points(opened, frame, self.n_vertices)[start:stop]
        if self.space == "local":
            return part
        matrix = np.array(opened.xformable.ComputeLocalToWorldTransform(self.time_codes[frame]))
        with np.errstate(over="ignore", invalid="ignore"):  # overflow: caught as non-finite
            return (part @ matrix[:3, :3] + matrix[3, :3]).astype(np.float32)

    def _get(self, start: int, stop: int, first: int, last: int) -> np.ndarray:
        """Get frames ``first .. last - 1`` and keep vertices ``start .. stop - 1`` of each."""
        block = np.empty((last - first, stop - start, 3), np.float32)
        opened, mapped = self._open(), 0
        with _usd_errors(self._where):
            for f in range(first, last):
                if mapped >= _MAPPED_BYTES and not self._keep_stage:
                    # The old stage first: opened while it lives, the file would be its layer
                    # again.
                    opened = None
                    opened, mapped = self._open(), 0
                block[f - first] = self._frame(opened, f, start, stop)
                mapped += 12 * self.n_vertices
        return block

    def _read(self, start: int, stop: int) -> np.ndarray:
        return self._read_frames(start, stop, 0, self.n_frames)

    def _read_frames(self, start: int, stop: int, first: int, last: int) -> np.ndarray:
        tile = self._tile
        if tile is not None and tile.covers(start, stop, first, last):
            return np.array(tile.block[first - tile.first : last - tile.first,
                                       start - tile.start : stop - tile.start], order="C")
        # The vertices after the range too, as many as the cache holds: the next block of a pass
        # over the vertices is then a slice of this one instead of another Get of every frame.
        ahead = self.cache_bytes // (12 * (last - first))
        end = min(self.n_vertices, max(stop, start + ahead))
        if end == stop:
            self._tile = None
            return self._get(start, stop, first, last)
        self._tile = _Tile(first, last, start, end, self._get(start, end, first, last))
        return np.array(self._tile.block[:, : stop - start], order="C")

    def close(self) -> None:
        """Drop the cached frames and the stage (a later read opens the file again)."""
        self._tile = None
        self._held = None

    def __getstate__(self) -> dict:
        # A stage cannot be pickled; a worker opens the file again on its first read.
        state = dict(self.__dict__)
        state["_held"] = None
        state["_tile"] = None
        return state


# -- writing -------------------------------------------------------------------------------


def _output_times(metadata: dict, n_frames: int, path: str) -> tuple[list[float], float, float]:
    """(time code of each frame, timeCodesPerSecond, framesPerSecond) of an output."""
    fps = metadata.get("fps")
    per_second = float(metadata.get("time_codes_per_second") or fps or
                       DEFAULT_TIME_CODES_PER_SECOND)
    stage_fps = float(metadata.get("frames_per_second") or fps or per_second)
    key = next((k for k in ("time_codes", "times") if metadata.get(k) is not None), None)
    if key is None:
        step = per_second / float(fps) if fps else 1.0
        times = [k * step for k in range(n_frames)]
    else:
        # "times": seconds (another kind's timing, glTF's say), as time codes.
        scale = 1.0 if key == "time_codes" else per_second
        times = [float(t) * scale for t in metadata[key]]
    if len(times) != n_frames:
        raise ValueError(f"{path}: metadata '{key}' has {len(times)} times for {n_frames} "
                         "frames")
    if not all(math.isfinite(t) for t in times) or any(b <= a for a, b in zip(times, times[1:])):
        raise ValueError(f"{path}: metadata '{key}' must be finite and increasing")
    if not (math.isfinite(per_second) and per_second > 0 and math.isfinite(stage_fps)
            and stage_fps > 0):
        raise ValueError(f"{path}: metadata 'time_codes_per_second' / 'fps' must be positive")
    return times, per_second, stage_fps


def _output_faces(faces: np.ndarray, polygons,
                  metadata: dict) -> tuple[np.ndarray, np.ndarray, str, list[int], str]:
    """(faceVertexCounts, faceVertexIndices, orientation, holeIndices, subdivisionScheme).

    The faces as they came in when they are known (``polygons``, or triangles the metadata says
    are the input's own: ``triangulated`` false): wound back to the metadata's orientation, with
    its holes and subdivision scheme; else the coded triangles, right-handed, with no holes
    (they index faces that are not these) and no subdivision (a triangulated subdivision
    surface is another surface)."""
    if polygons is None:
        counts, corners = np.full(faces.shape[0], 3, np.int32), faces.reshape(-1)
    else:
        counts, corners = polygons
    if polygons is None and metadata.get("triangulated", False):
        return counts, corners, "rightHanded", [], "none"
    orientation = str(metadata.get("orientation", "rightHanded"))
    if orientation == "leftHanded":
        corners = reverse_winding(counts, corners)  # as the input had them
    holes = [int(h) for h in metadata.get("holes", []) if 0 <= int(h) < counts.size]
    return counts, corners, orientation, holes, str(metadata.get("subdivision_scheme", "none"))


def _define_mesh(stage, path, topology, transform):
    """The output's Mesh prim with its faces (and the input's placement, a matrix of 16
    numbers, when it is not the identity)."""
    from pxr import Gf, UsdGeom, Vt

    counts, corners, orientation, holes, scheme = topology
    mesh = UsdGeom.Mesh.Define(stage, path)
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(counts.astype(np.int32)))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(corners.astype(np.int32)))
    mesh.CreateOrientationAttr(orientation)
    mesh.CreateSubdivisionSchemeAttr(scheme)
    if holes:
        mesh.CreateHoleIndicesAttr(Vt.IntArray(holes))
    if transform is not None:
        matrix = Gf.Matrix4d(*[float(x) for x in transform])
        if matrix != Gf.Matrix4d(1.0):
            mesh.AddTransformOp().Set(matrix)
    return mesh


class USDSink(Sink):
    """A USD output written frame block by frame block (``axis == "frames"``; see the module
    documentation).

    Parameters
    ----------
    path : str or path-like
        Ending in ``.usd`` (binary), ``.usdc``, ``.usda`` or ``.usdz``. Missing parents are
        created.
    n_frames, n_vertices : int
    faces : (T, 3) array_like of integers
        The coded triangles (right-handed).
    polygons : (sizes, corners), optional
        The faces as the input had them (:attr:`USDSource.polygons`): written instead of
        ``faces``, with the metadata's orientation, holes and subdivision scheme.
    metadata : dict, optional
        What :attr:`USDSource.metadata` holds (another kind's ``fps`` alone will do), for a range
        of frames ``A .. B - 1`` with ``time_codes`` cut to it: ``time_codes`` (else ``times``
        in seconds, else ``0 .. F - 1`` or every ``time_codes_per_second / fps``),
        ``time_codes_per_second`` (default ``fps``, else 24), ``frames_per_second``, ``prim``
        (default ``/Mesh``),
        ``up_axis`` ("Y"), ``meters_per_unit`` (0.01), ``transform`` (placed on the mesh),
        ``orientation``, ``holes``, ``subdivision_scheme`` and ``triangulated`` (see
        :func:`_output_faces`).
    overwrite : bool
    save_bytes : int
        Points taken between two saves of the crate file.

    Attributes
    ----------
    polygons : (sizes int32, corners int64), or None
        The polygons written (checked against ``faces``), None when the faces are triangles.

    Raises
    ------
    OutputExistsError
        ``path`` exists and ``overwrite`` is false (raised here, before anything is written).
    ValueError
        A path with another suffix, bad faces, polygons or metadata.
    """

    axis = "frames"

    def __init__(self, path, n_frames: int, n_vertices: int, faces, *, polygons=None,
                 metadata: dict | None = None, overwrite: bool = False,
                 save_bytes: int = DEFAULT_SAVE_BYTES) -> None:
        super().__init__(path, n_frames, n_vertices)
        target = Path(self.path)
        self._suffix = target.suffix.lower()
        if self._suffix not in USD_SUFFIXES:
            raise ValueError(f"{self.path}: a USD output ends in {', '.join(USD_SUFFIXES)}")
        metadata = dict(metadata or {})
        self.faces = check_faces(faces, self.n_vertices)
        try:
            self.polygons = check_polygons(polygons, self.faces, self.n_vertices)
        except ValueError as exc:
            raise ValueError(f"{self.path}: {exc}") from None
        self._times, per_second, stage_fps = _output_times(metadata, self.n_frames, self.path)
        topology = _output_faces(self.faces, self.polygons, metadata)
        self._overwrite = bool(overwrite)
        self._save_bytes = max(1, int(save_bytes))
        self._unsaved = 0
        prepare_file(target, self._overwrite)  # OutputExistsError now, not at the end
        self._staging = _make_temporary_directory(target, ".tmp")
        try:
            self._work = self._staging / f"{target.stem}.usdc"
            self._build(metadata, topology, per_second, stage_fps)
        except BaseException:
            self.abort()
            raise

    def _build(self, metadata: dict, topology, per_second: float, stage_fps: float) -> None:
        """The stage and the mesh's topology, saved once (the points come with the blocks)."""
        from pxr import Sdf, Usd, UsdGeom

        prim_path = str(metadata.get("prim") or DEFAULT_PRIM)
        if not _is_prim_path(prim_path):
            raise ValueError(f"{self.path}: metadata 'prim' is {prim_path!r}, not an absolute "
                             "prim path")
        self._layer = Sdf.Layer.CreateNew(str(self._work))
        self._stage = stage = Usd.Stage.Open(self._layer)
        path = Sdf.Path(prim_path)
        for ancestor in path.GetPrefixes()[:-1]:  # /Root, /Root/Geo of /Root/Geo/Mesh
            UsdGeom.Xform.Define(stage, ancestor)
        mesh = _define_mesh(stage, path, topology, metadata.get("transform"))
        stage.SetDefaultPrim(stage.GetPrimAtPath(path.GetPrefixes()[0]))
        UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z if str(metadata.get("up_axis")) == "Z"
                               else UsdGeom.Tokens.y)
        UsdGeom.SetStageMetersPerUnit(stage, float(metadata.get("meters_per_unit") or 0.01))
        stage.SetTimeCodesPerSecond(per_second)
        stage.SetFramesPerSecond(stage_fps)
        stage.SetStartTimeCode(self._times[0])
        stage.SetEndTimeCode(self._times[-1])
        self._points = mesh.CreatePointsAttr()
        self._extent = mesh.CreateExtentAttr()
        self._layer.Save()

    def _write(self, start: int, stop: int, block: np.ndarray) -> None:
        from pxr import Vt

        for f in range(start, stop):
            frame = block[f - start]
            time = self._times[f]
            self._points.Set(Vt.Vec3fArray.FromNumpy(frame), time)
            bounds = np.stack((frame.min(axis=0), frame.max(axis=0)))
            self._extent.Set(Vt.Vec3fArray.FromNumpy(bounds), time)
            self._unsaved += frame.nbytes
            if self._unsaved >= self._save_bytes:
                # The crate file takes the new samples and USD drops them from memory.
                self._layer.Save()
                self._unsaved = 0

    def _finish(self) -> None:
        from pxr import Sdf, UsdUtils

        self._layer.Save()
        target = Path(self.path)
        built = self._work
        if self._suffix == ".usda":
            built = self._staging / f"{target.stem}.usda"
            if not self._layer.Export(str(built)):
                raise OSError(f"{self.path}: USD could not write the .usda text")
        elif self._suffix == ".usdz":
            built = self._staging / f"{target.stem}.usdz"
            if not UsdUtils.CreateNewUsdzPackage(Sdf.AssetPath(str(self._work)), str(built)):
                raise OSError(f"{self.path}: USD could not package the .usdz")
        self._release()
        with open(built, "rb") as fh:
            os.fsync(fh.fileno())
        publish_file(built, target, overwrite=self._overwrite)
        shutil.rmtree(self._staging, ignore_errors=True)

    def _release(self) -> None:
        # The stage and the layer map the crate file: let them go before it is moved or removed.
        self._points = self._extent = self._stage = self._layer = None

    def _discard(self) -> None:
        self._release()
        shutil.rmtree(self._staging, ignore_errors=True)
