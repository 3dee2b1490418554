"""MDD point caches (LightWave / Blender ``.mdd``), read and written as streams.

Layout (all big-endian)::

    offset          size      type        field
    0               4         int32       frames     F >= 1
    4               4         int32       points     P >= 1
    8               4F        float32[F]  times      seconds of each frame (kept, not used)
    8 + 4F          12PF      float32     x y z of point 0 .. P-1 of frame 0, then frame 1, ...

**Rest frame.** Some exporters (Blender's among them) write one extra frame, the rest pose,
before the F frames the header counts: the file then holds ``F + 1`` frames of data,
``8 + 4F + 12P(F + 1)`` bytes. The reader tells the two layouts apart by the file size alone
(they differ by ``12P > 0`` bytes), **drops the rest frame** (the first data frame) and reports
F frames; :attr:`MDDInfo.rest_frame` says whether one was there. Any other size is an error.
The writer never writes a rest frame.

A point cache holds no faces: the connectivity comes from a mesh file (``faces=`` of
:class:`MDDSource`, ``--faces MESH`` on the command line). The frame-major reading and writing
machinery is shared with :mod:`.pc2` (:mod:`.frame_major`).
"""

from __future__ import annotations

import os
import struct
from dataclasses import dataclass

import numpy as np

from coddyac_batch.errors import InputError
from coddyac_batch.io.frame_major import (
    POINT_BYTES,
    FrameMajorSource,
    FrameMajorWriter,
    check_data_size,
    check_int32,
    read_exactly,
    write_array,
)
from coddyac_batch.io.source import open_input

__all__ = ["MDDInfo", "MDDSource", "MDDWriter", "read_mdd_header", "write_mdd"]

_COUNTS = struct.Struct(">2i")


@dataclass(frozen=True, eq=False)
class MDDInfo:
    """The header of an MDD file, checked against the file size.

    Attributes
    ----------
    path : str
    n_frames : int
        ``frames`` (the rest frame, if any, not counted).
    n_points : int
        ``points``.
    times : (F,) float32
        As stored; informative only.
    rest_frame : bool
        The file holds an extra rest frame before the F frames (dropped by the reader).
    data_offset : int
        Byte offset of frame 0 as read (after the rest frame when there is one).
    """

    path: str
    n_frames: int
    n_points: int
    times: np.ndarray
    rest_frame: bool
    data_offset: int


def read_mdd_header(path: str | os.PathLike) -> MDDInfo:
    """Read and check the header of an MDD file (without reading the coordinates).

    Raises
    ------
    InputError
        Missing / unreadable file, short header or ``times``, ``frames`` or ``points`` below 1,
        or a file size matching neither F frames nor F + 1 frames (rest frame); the one-line
        message names the file and the field.
    """
    name = os.fspath(path)
    with open_input(name, "a MDD file", buffering=0) as fh:
        raw = read_exactly(fh, _COUNTS.size)
        size = os.fstat(fh.fileno()).st_size
        if len(raw) < _COUNTS.size:
            raise InputError(
                f"{name}: truncated header: {len(raw)} bytes, the MDD fields 'frames' and "
                f"'points' need {_COUNTS.size}"
            )
        frames, points = _COUNTS.unpack(raw)
        if frames < 1:
            raise InputError(f"{name}: field 'frames' is {frames}, expected at least 1")
        if points < 1:
            raise InputError(f"{name}: field 'points' is {points}, expected at least 1")
        times_end = _COUNTS.size + 4 * frames
        if size < times_end:
            raise InputError(
                f"{name}: truncated: field 'times' needs {4 * frames} bytes for {frames} frames, "
                f"the file has {max(size - _COUNTS.size, 0)} after the header"
            )
        times = np.frombuffer(read_exactly(fh, 4 * frames), dtype=">f4").astype(np.float32)
    frame_bytes = POINT_BYTES * points
    plain = times_end + frame_bytes * frames
    rest_frame = size == plain + frame_bytes
    if not rest_frame:
        check_data_size(
            name, size, plain,
            f"fields 'frames' ({frames}) x 'points' ({points}) x 12 + header {times_end} "
            f"(or one more frame, a rest frame: {plain + frame_bytes} bytes)",
        )
    offset = times_end + (frame_bytes if rest_frame else 0)
    return MDDInfo(name, int(frames), int(points), times, bool(rest_frame), int(offset))


class MDDSource(FrameMajorSource):
    """An MDD file as a :class:`~coddyac_batch.io.source.VertexSource` (the rest frame, if any, dropped).

    Parameters
    ----------
    path : str or path-like
        The ``.mdd`` file (header checked at once, see :func:`read_mdd_header`).
    faces : str or path-like, or (T, 3) array_like of integers
        An ``.obj`` / ``.ply`` mesh with the cache's points as vertices, in the same order.

    Attributes
    ----------
    info : MDDInfo
    """

    def __init__(self, path, faces) -> None:
        self.info = read_mdd_header(path)
        super().__init__(self.info.path, self.info.n_frames, self.info.n_points,
                         self.info.data_offset, ">f4", faces)


class MDDWriter(FrameMajorWriter):
    """An MDD output written frame block by frame block (a sink with ``axis == "frames"``), or
    vertex block by vertex block (``axis="vertices"``).

    Parameters
    ----------
    path : str or path-like
    n_frames, n_points : int
        Header counts (each must fit int32).
    times : (F,) array_like of float, optional
        Frame times in seconds; by default the frame indices 0, 1, 2, ...
    overwrite : bool
    axis : {"frames", "vertices"}

    Raises
    ------
    OutputExistsError
        ``path`` exists and ``overwrite`` is false.
    """

    def __init__(self, path, n_frames: int, n_points: int, *, times=None,
                 overwrite: bool = False, axis: str = "frames") -> None:
        name = os.fspath(path)
        f, p = int(n_frames), int(n_points)
        check_int32(name, f, "frame count")
        check_int32(name, p, "point count")
        t = np.arange(max(f, 0), dtype=np.float32) if times is None else np.asarray(times)
        if t.shape != (max(f, 0),):
            raise ValueError(f"{name}: times must have shape ({f},), got {t.shape}")
        header = _COUNTS.pack(f, p) + t.astype(">f4").tobytes()
        super().__init__(name, f, p, header, ">f4", overwrite, axis)


def write_mdd(path, vertices, *, times=None, overwrite: bool = False) -> None:
    """Write an in-memory ``(F, P, 3)`` array as an MDD file (no rest frame; atomically).

    Parameters
    ----------
    path : str or path-like
    vertices : (F, P, 3) array_like of real numbers
        Converted to big-endian float32.
    times : (F,) array_like of float, optional
    overwrite : bool
    """
    write_array(lambda f, p: MDDWriter(path, f, p, times=times, overwrite=overwrite), vertices)
