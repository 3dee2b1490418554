"""PC2 point caches (Blender / 3ds Max "POINTCACHE2"), read and written as streams.

Layout (all little-endian)::

    offset  size  type       field
    0       12    char[12]   signature    b"POINTCACHE2\\0"
    12      4     int32      version      1
    16      4     int32      points       P >= 1
    20      4     float32    start_frame  (kept, not used)
    24      4     float32    sample_rate  (kept, not used)
    28      4     int32      samples      F >= 1 (frames)
    32      12PF  float32    x y z of point 0 .. P-1 of sample 0, then sample 1, ...

The file size must be exactly ``32 + 12 * P * F``. A point cache holds no faces: the connectivity
comes from a mesh file (``faces=`` of :class:`PC2Source`, ``--faces MESH`` on the command line).
The frame-major reading and writing machinery is shared with :mod:`.mdd`
(:mod:`.frame_major`).
"""

from __future__ import annotations

import math
import os
import struct
from dataclasses import dataclass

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

__all__ = ["PC2_MAGIC", "PC2_VERSION", "PC2Info", "PC2Source", "PC2Writer", "read_pc2_header",
           "write_pc2"]

PC2_MAGIC = b"POINTCACHE2\x00"
PC2_VERSION = 1
_HEADER = struct.Struct("<12siiffi")


@dataclass(frozen=True)
class PC2Info:
    """The header of a PC2 file, checked against the file size.

    Attributes
    ----------
    path : str
    n_points : int
        ``points``: vertices per frame.
    n_frames : int
        ``samples``.
    start_frame, sample_rate : float
        As stored; informative only.
    data_offset : int
        Byte offset of the first coordinate (32).
    """

    path: str
    n_points: int
    n_frames: int
    start_frame: float
    sample_rate: float
    data_offset: int = _HEADER.size


def read_pc2_header(path: str | os.PathLike) -> PC2Info:
    """Read and check the header of a PC2 file (without reading the coordinates).

    Raises
    ------
    InputError
        Missing / unreadable file, short header, wrong ``signature`` or ``version``, ``points``
        or ``samples`` below 1, non-finite ``start_frame`` / ``sample_rate``, or a file size
        other than ``32 + 12 * points * samples`` (truncated or trailing bytes); the one-line
        message names the file and the field.
    """
    name = os.fspath(path)
    with open_input(name, "a PC2 file", buffering=0) as fh:
        raw = read_exactly(fh, _HEADER.size)
        size = os.fstat(fh.fileno()).st_size
    if len(raw) < _HEADER.size:
        if not PC2_MAGIC.startswith(raw[: len(PC2_MAGIC)]):
            raise InputError(f"{name}: field 'signature' is {raw[:12]!r}, expected "
                             f"{PC2_MAGIC!r}: not a PC2 point cache")
        raise InputError(
            f"{name}: truncated header: {len(raw)} bytes, a PC2 header has {_HEADER.size}"
        )
    magic, version, points, start_frame, sample_rate, samples = _HEADER.unpack(raw)
    if magic != PC2_MAGIC:
        raise InputError(
            f"{name}: field 'signature' is {magic!r}, expected {PC2_MAGIC!r}: not a PC2 point cache"
        )
    if version != PC2_VERSION:
        raise InputError(f"{name}: field 'version' is {version}, expected {PC2_VERSION}")
    if points < 1:
        raise InputError(f"{name}: field 'points' is {points}, expected at least 1")
    if samples < 1:
        raise InputError(f"{name}: field 'samples' is {samples}, expected at least 1 (frames)")
    for field, value in (("start_frame", start_frame), ("sample_rate", sample_rate)):
        if not math.isfinite(value):
            raise InputError(f"{name}: field '{field}' is {value!r}, expected a finite number")
    expected = _HEADER.size + POINT_BYTES * points * samples
    check_data_size(name, size, expected,
                    f"fields 'samples' ({samples}) x 'points' ({points}) x 12 + header 32")
    return PC2Info(name, int(points), int(samples), float(start_frame), float(sample_rate))


class PC2Source(FrameMajorSource):
    """A PC2 file as a :class:`~coddyac_batch.io.source.VertexSource`.

    Parameters
    ----------
    path : str or path-like
        The ``.pc2`` file (header checked at once, see :func:`read_pc2_header`).
    faces : str or path-like, or (T, 3) array_like of integers
        An ``.obj`` / ``.ply`` mesh with the cache's points as vertices, in the same order
        (see :func:`~.frame_major.load_faces_mesh`).

    Attributes
    ----------
    info : PC2Info
    """

    def __init__(self, path, faces) -> None:
        self.info = read_pc2_header(path)
        super().__init__(self.info.path, self.info.n_frames, self.info.n_points,
                         self.info.data_offset, "<f4", faces)


class PC2Writer(FrameMajorWriter):
    """A PC2 output written frame block by frame block (a sink with ``axis == "frames"``), or
    vertex block by vertex block (``axis="vertices"``).

    Parameters
    ----------
    path : str or path-like
    n_frames, n_points : int
        ``samples`` and ``points`` of the header (each must fit int32).
    start_frame, sample_rate : float
        Header fields, informative.
    overwrite : bool
    axis : {"frames", "vertices"}

    Raises
    ------
    OutputExistsError
        ``path`` exists and ``overwrite`` is false.
    """

    def __init__(self, path, n_frames: int, n_points: int, *, start_frame: float = 0.0,
                 sample_rate: float = 1.0, overwrite: bool = False, axis: str = "frames") -> None:
        name = os.fspath(path)
        check_int32(name, int(n_frames), "frame count")
        check_int32(name, int(n_points), "point count")
        header = _HEADER.pack(PC2_MAGIC, PC2_VERSION, int(n_points), float(start_frame),
                              float(sample_rate), int(n_frames))
        super().__init__(name, n_frames, n_points, header, "<f4", overwrite, axis)


def write_pc2(path, vertices, *, start_frame: float = 0.0, sample_rate: float = 1.0,
              overwrite: bool = False) -> None:
    """Write an in-memory ``(F, P, 3)`` array as a PC2 file (frame by frame, atomically).

    Parameters
    ----------
    path : str or path-like
    vertices : (F, P, 3) array_like of real numbers
        Converted to float32.
    start_frame, sample_rate : float
    overwrite : bool
    """
    write_array(lambda f, p: PC2Writer(path, f, p, start_frame=start_frame,
                                       sample_rate=sample_rate, overwrite=overwrite), vertices)
