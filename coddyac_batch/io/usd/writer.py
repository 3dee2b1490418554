"""The USD writer: the mesh with a ``points`` and ``extent`` time sample per frame, built as a
crate file beside the output and renamed into place (:class:`USDSink`; see
:mod:`coddyac_batch.io.usd`).
"""

from __future__ import annotations

import math
import os
import shutil
from pathlib import Path

import numpy as np

from coddyac_batch.io.sink import Sink, check_faces, check_polygons
from coddyac_batch.io.triangulate import reverse_winding
from coddyac_batch.io.usd.common import (
    DEFAULT_PRIM,
    DEFAULT_SAVE_BYTES,
    DEFAULT_TIME_CODES_PER_SECOND,
    USD_SUFFIXES,
    is_prim_path,
)
from coddyac_batch.storage.atomic import make_temporary_directory, prepare_file, publish_file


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
        self._staging = make_temporary_directory(target, ".tmp")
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
        if not is_prim_path(prim_path):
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
