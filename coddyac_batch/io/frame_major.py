"""What the PC2 and MDD point caches share: a header, then ``F x P x 3`` float32 in one byte order.

Reading a vertex range takes one seek and one read per frame asked for, into the output block
(no memory map, no whole-file buffer); writing a frame block is one seek and one write, into a
temporary sibling renamed into place when complete. A point cache holds no faces: the
connectivity comes from a mesh file (:func:`load_faces_mesh`). The formats themselves, their
headers and their byte orders, are in :mod:`.pc2` and :mod:`.mdd`.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from coddyac_batch.common.validate import validate_faces
from coddyac_batch.errors import InputError
from coddyac_batch.io.faces_file import FacesFile, validate_face_blocks
from coddyac_batch.io.mesh import FRAME_FORMATS, read_mesh_file, read_obj_connectivity
from coddyac_batch.io.sink import Sink, Staging
from coddyac_batch.io.source import DEFAULT_CHUNK_VERTICES, VertexSource, open_input, polygon_faces
from coddyac_batch.storage.atomic import atomic_file

__all__ = [
    "INT32_MAX",
    "POINT_BYTES",
    "FrameMajorSource",
    "FrameMajorWriter",
    "check_data_size",
    "check_int32",
    "load_faces_mesh",
    "read_exactly",
    "read_frame_major",
    "write_array",
]

#: Bytes of one point: x, y, z float32.
POINT_BYTES = 12
#: The largest count an int32 header field holds.
INT32_MAX = int(np.iinfo(np.int32).max)


def read_exactly(fh, n: int) -> bytes:
    """``n`` bytes of ``fh``, fewer only where the file ends (an unbuffered read may be short)."""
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


def check_int32(name: str, value: int, what: str) -> None:
    """Raise ValueError when a count to be written does not fit an int32 header field."""
    if value > INT32_MAX:
        raise ValueError(f"{name}: {what} {value} does not fit the int32 header field")


def read_frame_major(
    path: str,
    data_offset: int,
    n_frames: int,
    n_points: int,
    dtype: str,
    start: int,
    stop: int,
    first: int = 0,
    last: int | None = None,
) -> np.ndarray:
    """The frames ``first .. last - 1`` of points ``start .. stop - 1`` of a frame-major float32
    point cache.

    One seek and one read per frame, straight into the output array: memory is the block
    itself, whatever the file size, and the frames outside the range are never read.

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
    first, last : int, optional
        Frame range, ``0 <= first <= last <= F``; every frame by default.

    Returns
    -------
    block : (last - first, stop - start, 3) float32 (native byte order), C-contiguous, not
        validated

    Raises
    ------
    InputError
        The file cannot be opened or ends early (it shrank since its header was checked).
    """
    last = n_frames if last is None else last
    row = (stop - start) * POINT_BYTES
    raw = np.empty((last - first) * row, dtype=np.uint8)
    if row:
        frame_bytes = n_points * POINT_BYTES
        view = memoryview(raw)
        with open_input(path, "a point cache file", buffering=0) as fh:
            for f in range(first, last):
                fh.seek(data_offset + f * frame_bytes + start * POINT_BYTES)
                got, end = (f - first) * row, (f - first + 1) * row
                while got < end:
                    n = fh.readinto(view[got:end])
                    if not n:
                        raise InputError(
                            f"{path}: truncated at frame {f}: the file ended while reading "
                            f"points {start}..{stop - 1} (it changed after it was opened)"
                        )
                    got += n
    out = raw.view(np.dtype(dtype)).reshape(last - first, stop - start, 3)
    if not out.dtype.isnative:
        out.byteswap(inplace=True)
        out = out.view(out.dtype.newbyteorder("="))
    return out


def load_faces_mesh(mesh, n_points: int, cache: str) -> tuple[np.ndarray, tuple | None]:
    """The connectivity of a point cache, from a mesh file (``--faces MESH``).

    A plain OBJ file of triangles is read block by block for its faces and vertex count alone
    (:func:`~.mesh.read_obj_connectivity`); any other file is read like a frame file
    (:func:`~.mesh.read_mesh_file`: no vertex is merged, dropped or reordered, polygons kept).
    Only the faces are kept, and the vertex count must equal the cache's point count. Polygons
    are cut into triangles by the mesh file's own shape
    (:func:`~coddyac_batch.io.source.polygon_faces`).

    Parameters
    ----------
    mesh : str or path-like, or (T, 3) array_like of integers
        An ``.obj`` or ``.ply`` file; an integer array is taken as the faces themselves.
    n_points : int
        Point count of the cache.
    cache : str
        The cache's path, used in messages.

    Returns
    -------
    faces : (T, 3) int64, validated against ``n_points``
    polygons : None, or (sizes, corners): the mesh's faces where some have 4 or more corners

    Raises
    ------
    InputError
        Not an OBJ/PLY file, unreadable, no faces, or a vertex count other than ``n_points``
        (naming both files and both counts).
    """
    if not isinstance(mesh, (str, os.PathLike)):
        return validate_faces(mesh, n_points, cache), None
    name = os.fspath(mesh)
    suffix = Path(name).suffix.lower()
    if suffix[1:] not in FRAME_FORMATS:
        raise InputError(
            f"{name}: the faces mesh must be an .obj or .ply file, got '{suffix or name}'"
        )
    if not os.path.isfile(name):
        raise InputError(f"{name}: no such faces mesh file")
    plain = read_obj_connectivity(Path(name)) if suffix == ".obj" else None
    read = None if plain is not None else read_mesh_file(Path(name), suffix[1:])
    n_vertices = plain[0] if plain is not None else read.vertices.shape[0]
    if n_vertices != n_points:
        raise InputError(
            f"{name}: the faces mesh has {n_vertices} vertices but the point cache "
            f"{cache} has {n_points} points; they must be equal"
        )
    if isinstance(plain, tuple) and isinstance(plain[1], FacesFile):
        return validate_face_blocks(plain[1], n_points, name), None
    if plain is not None:
        return validate_faces(plain[1], n_points, name), None
    if read.polygons is not None:
        return polygon_faces(*read.polygons, read.vertices, name)
    return validate_faces(read.faces, n_points, name), None


class FrameMajorSource(VertexSource):
    """Base of :class:`~.pc2.PC2Source` and :class:`~.mdd.MDDSource`: a frame-major float32 file.

    Reads seek per frame (see :func:`read_frame_major`); nothing is kept open between reads.

    Parameters
    ----------
    path : str
    n_frames, n_points : int
        From the header, already checked against the file size.
    data_offset : int
        Byte offset of frame 0, point 0.
    dtype : {"<f4", ">f4"}
    faces : str or path-like, or (T, 3) array_like of integers
        See :func:`load_faces_mesh`.

    Attributes
    ----------
    faces_source : str or None
        The faces mesh's path, None when the faces were given as an array.
    """

    def __init__(self, path: str, n_frames: int, n_points: int, data_offset: int, dtype: str,
                 faces) -> None:
        self.source = self.path = path  # the file read; ``source`` is what messages name
        self.n_frames = int(n_frames)
        self.n_vertices = int(n_points)
        self.chunk_vertices = DEFAULT_CHUNK_VERTICES
        self._data_offset = int(data_offset)
        self._dtype = dtype
        self.faces, self.polygons = load_faces_mesh(faces, self.n_vertices, path)
        self.faces_source = os.fspath(faces) if isinstance(faces, (str, os.PathLike)) else None

    def _read(self, start: int, stop: int) -> np.ndarray:
        return read_frame_major(self.path, self._data_offset, self.n_frames, self.n_vertices,
                                self._dtype, start, stop)

    def _read_frames(self, start: int, stop: int, first: int, last: int) -> np.ndarray:
        # The file is frame-major: each frame's part of the range is one read, the other frames
        # are skipped.
        return read_frame_major(self.path, self._data_offset, self.n_frames, self.n_vertices,
                                self._dtype, start, stop, first, last)


class FrameMajorWriter(Sink):
    """Base of :class:`~.pc2.PC2Writer` and :class:`~.mdd.MDDWriter`: header, then frame blocks,
    or (``axis="vertices"``) vertex blocks of every frame, each frame's part written at its place
    in the file, so that a writer need not hold every vertex of a frame.

    The file is built under a temporary sibling name and renamed into place by :meth:`close`.

    Parameters
    ----------
    path : str or path-like
    n_frames, n_points : int
    header : bytes
        Everything before frame 0, point 0, written at once.
    dtype : {"<f4", ">f4"}
        Byte order of the coordinates.
    overwrite : bool
    axis : {"frames", "vertices"}
        Which blocks :meth:`write` takes.
    """

    axis = "frames"

    def __init__(self, path, n_frames: int, n_points: int, header: bytes, dtype: str,
                 overwrite: bool, axis: str = "frames") -> None:
        if axis not in ("frames", "vertices"):
            raise ValueError(f"axis must be 'frames' or 'vertices', got {axis!r}")
        self.axis = axis
        super().__init__(path, n_frames, n_points)
        self._dtype = np.dtype(dtype)
        self._data_offset = len(header)
        self._staging = Staging(atomic_file(self.path, overwrite=overwrite))
        try:
            self._staging.target.write(header)
        except BaseException:
            self.abort()
            raise

    def _write(self, start: int, stop: int, block: np.ndarray) -> None:
        fh = self._staging.target
        data = block if block.dtype == self._dtype else block.astype(self._dtype)
        if self.axis == "frames":
            fh.seek(self._data_offset + start * self.n_vertices * POINT_BYTES)
            fh.write(memoryview(data).cast("B"))
            return
        # A vertex block: one positioned write per frame, past the file object's buffer.
        fh.flush()
        frame_bytes = self.n_vertices * POINT_BYTES
        for f in range(self.n_frames):
            _write_all(fh.fileno(), memoryview(data[f]).cast("B"),
                       self._data_offset + f * frame_bytes + start * POINT_BYTES)
        # Each block goes to disk while the next is computed (the writes run on a thread: see
        # WriteBehind), instead of all of them in close's fsync: 0.8 -> 0.3 s at 1.6 GB.
        getattr(os, "fdatasync", os.fsync)(fh.fileno())  # macOS has no fdatasync

    def _finish(self) -> None:
        self._staging.commit()

    def _discard(self) -> None:
        self._staging.discard()


def _write_all(fd: int, data: memoryview, offset: int) -> None:
    """``data`` at ``offset`` of ``fd``, however many writes that takes."""
    while data:
        n = os.pwrite(fd, data, offset)
        data, offset = data[n:], offset + n


def write_array(open_writer, vertices) -> None:
    """Write an in-memory ``(F, P, 3)`` array through a frame-major writer, frame by frame.

    Parameters
    ----------
    open_writer : callable
        ``open_writer(n_frames, n_points)`` returns the :class:`FrameMajorWriter`.
    vertices : (F, P, 3) array_like of real numbers
    """
    arr = np.asarray(vertices)
    if arr.ndim != 3 or arr.shape[2] != 3:
        raise ValueError(f"vertices must be (F, P, 3), got shape {arr.shape}")
    with open_writer(arr.shape[0], arr.shape[1]) as sink:
        for f in range(arr.shape[0]):
            sink.write(f, f + 1, arr[f : f + 1])
