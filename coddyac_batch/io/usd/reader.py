"""The USD reader: one mesh of a stage read time sample by time sample (:class:`USDSource`; see
:mod:`coddyac_batch.io.usd`).
"""

from __future__ import annotations

import math
import os
from typing import NamedTuple

import numpy as np

from coddyac_batch.errors import InputError
from coddyac_batch.io.source import DEFAULT_CHUNK_VERTICES, VertexSource, polygon_faces
from coddyac_batch.io.triangulate import reverse_winding
from coddyac_batch.io.usd.common import (
    DEFAULT_CACHE_BYTES,
    MAPPED_BYTES,
    is_crate,
    is_prim_path,
    listing,
    open_stage,
    usd_errors,
    usd_message,
)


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


def _pick_mesh(stage, name: str, prim):
    """The mesh to read: ``prim``, or the only animated mesh (one-line InputError otherwise)."""
    from pxr import Usd, UsdGeom

    meshes = [p for p in stage.Traverse(Usd.TraverseInstanceProxies()) if p.IsA(UsdGeom.Mesh)]
    paths = [str(p.GetPath()) for p in meshes]
    if prim is not None:
        text = str(prim)
        if not is_prim_path(text):
            raise InputError(f"{name}: prim={text!r} is not an absolute prim path such as /Root/Mesh")
        found = stage.GetPrimAtPath(text)
        if not found:
            held = f"the meshes are {listing(paths)}" if paths else "the stage holds no mesh"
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
            f"{name}: no animated mesh: the meshes ({listing(paths)}) have neither time-sampled "
            "points nor an animated transform; give prim=PATH to read one as a single frame"
        )
    if len(animated) > 1:
        found = [str(m.GetPath()) for m in animated]
        raise InputError(
            f"{name}: {len(found)} animated meshes ({listing(found)}); choose one with prim=PATH"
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
    """One mesh of a USD file as a :class:`~coddyac_batch.io.source.VertexSource` (see the module documentation).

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
        corner (:func:`~coddyac_batch.io.triangulate.reverse_winding`), which an output told the orientation
        undoes. ``faces`` is their triangulation, face 0's ``sizes[0] - 2`` triangles first
        (see :func:`~coddyac_batch.io.source.polygon_faces`).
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
        stage = open_stage(name)
        with usd_errors(name):
            mesh = _pick_mesh(stage, name, prim)
            self.prim = str(mesh.GetPath())
            self._where = f"{name}: prim {self.prim}"
            self.space = "world" if _transform_animated(mesh.GetPrim()) else "local"
            self.time_codes, how = _frame_times(stage, mesh, self.space == "world", fps,
                                                self._where)
            self.n_frames = len(self.time_codes)
            self._keep_stage = not is_crate(name)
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
        stage = open_stage(self.source)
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
            raise InputError(f"{at}: field 'points' cannot be read: {usd_message(exc)}") from None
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
        with usd_errors(self._where):
            for f in range(first, last):
                if mapped >= MAPPED_BYTES and not self._keep_stage:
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
        state = super().__getstate__()
        state["_held"] = None
        state["_tile"] = None
        return state


# -- writing -------------------------------------------------------------------------------
