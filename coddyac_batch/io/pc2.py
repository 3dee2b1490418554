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

This module also holds the frame-major machinery shared with :mod:`.mdd` (a header, then
``F x P x 3`` float32 in one byte order): reading a vertex range takes one seek and one read per
frame into the output block (no memory map, no whole-file buffer), and writing a frame block is
one seek and one write.
"""

from __future__ import annotations

import math
import os
import struct
from dataclasses import dataclass

import numpy as np

from coddyac_batch.errors import InputError
from coddyac_batch.atomic import atomic_file
from coddyac_batch.io.sinks import Sink, _Staging
from coddyac_batch.io.sources import DEFAULT_CHUNK_VERTICES, VertexSource, load_faces_mesh
from coddyac_batch.validate import _one_line

__all__ = ["PC2_MAGIC", "PC2_VERSION", "PC2Info", "PC2Source", "PC2Writer", "read_pc2_header",
           "write_pc2"]

PC2_MAGIC = b"POINTCACHE2\x00"
PC2_VERSION = 1
_HEADER = struct.Struct("<12siiffi")
_INT32_MAX = int(np.iinfo(np.int32).max)
_POINT_BYTES = 12  # x, y, z float32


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


def _open_input(path: str, kind: str):
    try:
        return open(path, "rb", buffering=0)
    except FileNotFoundError:
        raise InputError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise InputError(f"{path}: is a directory, not a {kind} file") from None
    except OSError as exc:
        raise InputError(f"{path}: cannot open: {_one_line(exc.strerror or exc)}") from None


def _read_exactly(fh, n: int) -> bytes:
    parts, left = [], n
    while left > 0:
        chunk = fh.read(left)
        if not chunk:
            break
        parts.append(chunk)
        left -= len(chunk)
    return b"".join(parts)


def check_data_size(path: str, size: int, expected: int, fields: str) -> None:
    """Raise a one-line InputError when a point cache's size is not the one its header implies."""
    if size < expected:
        raise InputError(
            f"{path}: truncated: {fields} need {expected} bytes, the file has {size}"
        )
    if size > expected:
        raise InputError(
            f"{path}: wrong size: {fields} need {expected} bytes, the file has {size} "
            f"({size - expected} bytes too many)"
        )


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
    with _open_input(name, "PC2") as fh:
        raw = _read_exactly(fh, _HEADER.size)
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
    expected = _HEADER.size + _POINT_BYTES * points * samples
    check_data_size(name, size, expected,
                    f"fields 'samples' ({samples}) x 'points' ({points}) x 12 + header 32")
    return PC2Info(name, int(points), int(samples), float(start_frame), float(sample_rate))


def read_frame_major(
    path: str,
    data_offset: int,
    n_frames: int,
    n_points: int,
    dtype: str,
    start: int,
    stop: int,
) -> np.ndarray:
    """Every frame of points ``start .. stop - 1`` of a frame-major float32 point cache.

    One seek and one read per frame, straight into the output array: memory is the block
    itself, whatever the file size.

    Parameters
    ----------
    path : str
    data_offset : int
        Byte offset of frame 0, point 0.
    n_frames, n_points : int
        ``F`` and ``P`` of the file.
    dtype : {"<f4", ">f4"}
        Byte order of the coordinates.
    start, stop : int
        Point range, ``0 <= start <= stop <= P``.

    Returns
    -------
    block : (F, stop - start, 3) float32 (native byte order), C-contiguous, not validated

    Raises
    ------
    InputError
        The file cannot be opened or ends early (it shrank since its header was checked).
    """
    row = (stop - start) * _POINT_BYTES
    raw = np.empty(n_frames * row, dtype=np.uint8)
    if row:
        frame_bytes = n_points * _POINT_BYTES
        view = memoryview(raw)
        with _open_input(path, "point cache") as fh:
            for f in range(n_frames):
                fh.seek(data_offset + f * frame_bytes + start * _POINT_BYTES)
                got, end = f * row, (f + 1) * row
                while got < end:
                    n = fh.readinto(view[got:end])
                    if not n:
                        raise InputError(
                            f"{path}: truncated at frame {f}: the file ended while reading "
                            f"points {start}..{stop - 1} (it changed after it was opened)"
                        )
                    got += n
    out = raw.view(np.dtype(dtype)).reshape(n_frames, stop - start, 3)
    if not out.dtype.isnative:
        out.byteswap(inplace=True)
        out = out.view(out.dtype.newbyteorder("="))
    return out


class FrameMajorSource(VertexSource):
    """Base of :class:`PC2Source` and :class:`~.mdd.MDDSource`: a frame-major float32 file.

    Reads seek per frame (see :func:`read_frame_major`); nothing is kept open between reads.
    """

    def __init__(self, path: str, n_frames: int, n_points: int, data_offset: int, dtype: str,
                 faces) -> None:
        self.source = path
        self.n_frames = int(n_frames)
        self.n_vertices = int(n_points)
        self.chunk_vertices = DEFAULT_CHUNK_VERTICES
        self._data_offset = int(data_offset)
        self._dtype = dtype
        self.faces = load_faces_mesh(faces, self.n_vertices, path)
        self.faces_source = os.fspath(faces) if isinstance(faces, (str, os.PathLike)) else None

    def _read(self, start: int, stop: int) -> np.ndarray:
        return read_frame_major(self.source, self._data_offset, self.n_frames, self.n_vertices,
                                self._dtype, start, stop)


class PC2Source(FrameMajorSource):
    """A PC2 file as a :class:`~.sources.VertexSource`.

    Parameters
    ----------
    path : str or path-like
        The ``.pc2`` file (header checked at once, see :func:`read_pc2_header`).
    faces : str or path-like, or (T, 3) array_like of integers
        An ``.obj`` / ``.ply`` mesh with the cache's points as vertices, in the same order
        (see :func:`~.sources.load_faces_mesh`).

    Attributes
    ----------
    info : PC2Info
    """

    def __init__(self, path, faces) -> None:
        self.info = read_pc2_header(path)
        super().__init__(self.info.path, self.info.n_frames, self.info.n_points,
                         self.info.data_offset, "<f4", faces)


def check_int32(name: str, value: int, what: str) -> None:
    if value > _INT32_MAX:
        raise ValueError(f"{name}: {what} {value} does not fit the int32 header field")


class FrameMajorWriter(Sink):
    """Base of :class:`PC2Writer` and :class:`~.mdd.MDDWriter`: header, then frame blocks.

    The file is built under a temporary sibling name and renamed into place by :meth:`close`.
    """

    axis = "frames"

    def __init__(self, path, n_frames: int, n_points: int, header: bytes, dtype: str,
                 overwrite: bool) -> None:
        super().__init__(path, n_frames, n_points)
        self._dtype = np.dtype(dtype)
        self._data_offset = len(header)
        self._staging = _Staging(atomic_file(self.path, overwrite=overwrite))
        try:
            self._staging.target.write(header)
        except BaseException:
            self.abort()
            raise

    def _write(self, start: int, stop: int, block: np.ndarray) -> None:
        fh = self._staging.target
        fh.seek(self._data_offset + start * self.n_vertices * _POINT_BYTES)
        data = block if block.dtype == self._dtype else block.astype(self._dtype)
        fh.write(memoryview(data).cast("B"))

    def _finish(self) -> None:
        self._staging.commit()

    def _discard(self) -> None:
        self._staging.discard()


class PC2Writer(FrameMajorWriter):
    """A PC2 output written frame block by frame block (a sink with ``axis == "frames"``).

    Parameters
    ----------
    path : str or path-like
    n_frames, n_points : int
        ``samples`` and ``points`` of the header (each must fit int32).
    start_frame, sample_rate : float
        Header fields, informative.
    overwrite : bool

    Raises
    ------
    OutputExistsError
        ``path`` exists and ``overwrite`` is false.
    """

    def __init__(self, path, n_frames: int, n_points: int, *, start_frame: float = 0.0,
                 sample_rate: float = 1.0, overwrite: bool = False) -> None:
        name = os.fspath(path)
        check_int32(name, int(n_frames), "frame count")
        check_int32(name, int(n_points), "point count")
        header = _HEADER.pack(PC2_MAGIC, PC2_VERSION, int(n_points), float(start_frame),
                              float(sample_rate), int(n_frames))
        super().__init__(name, n_frames, n_points, header, "<f4", overwrite)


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
    arr = np.asarray(vertices)
    if arr.ndim != 3 or arr.shape[2] != 3:
        raise ValueError(f"vertices must be (F, P, 3), got shape {arr.shape}")
    with PC2Writer(path, arr.shape[0], arr.shape[1], start_frame=start_frame,
                   sample_rate=sample_rate, overwrite=overwrite) as sink:
        for f in range(arr.shape[0]):
            sink.write(f, f + 1, arr[f : f + 1])
