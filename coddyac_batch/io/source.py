"""The base class of every input kind, :class:`VertexSource`, and what every reader shares.

The out-of-core path reads an animation as a stream of vertex blocks ``(F, n, 3)``:
every frame of ``n`` consecutive vertices (the trajectories of those vertices), so that memory
depends on the block size and the frame count, never on the vertex count. Every block a source
returns is validated (NaN / infinite coordinates are an :class:`~coddyac_batch.errors.InputError`
naming the frame and the *global* vertex index), and the faces are validated once, when the source
is opened. A source also reads a frame range of a vertex range (:meth:`VertexSource.read_frames`),
so that an encoder working on temporal segments of a long sequence holds (and, for the point
caches, reads) only that segment's frames; :class:`FrameWindow` presents such a segment as a
source of its own. Sources hold no open file or memory map between reads (a memory map of a
whole multi-GB file would count its touched pages as resident memory), so they are cheap to keep
and can be pickled to worker processes.

The kinds themselves live with their formats (:mod:`.npz`, :mod:`.frames`, :mod:`.pc2`,
:mod:`.mdd`, :mod:`.store`, :mod:`.gltf`, :mod:`.usd`); :mod:`.dispatch` picks one from a path;
:mod:`.sink` is the other side, the outputs.
"""

from __future__ import annotations

import re
from collections.abc import Iterator

import numpy as np

from coddyac_batch.common.blocks import DEFAULT_CHUNK_VERTICES
from coddyac_batch.common.validate import one_line, validate_faces, validate_polygons, validate_vertices
from coddyac_batch.errors import InputError
from coddyac_batch.io.animation import Animation
from coddyac_batch.io.triangulate import triangulate

__all__ = [
    "DEFAULT_CHUNK_VERTICES",
    "AnimationSource",
    "FrameWindow",
    "VertexSource",
    "iter_blocks",
    "open_input",
    "polygon_faces",
    "validate_block",
]

# The wording of validate_vertices' coordinate messages ("SOURCE: frame F, vertex V: ..."); the
# vertex it names is local to the block it was given.
_FRAME_VERTEX = re.compile(r"^: frame (\d+), vertex (\d+):")


def open_input(path: str, what: str, buffering: int = -1):
    """Open an input file for binary reading, or raise a one-line InputError naming it.

    Parameters
    ----------
    path : str
    what : str
        What the file should be, for the message about a directory (``"a PC2 file"``).
    buffering : int
        As for :func:`open`.
    """
    try:
        return open(path, "rb", buffering=buffering)
    except FileNotFoundError:
        raise InputError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise InputError(f"{path}: is a directory, not {what}") from None
    except OSError as exc:
        raise InputError(f"{path}: cannot open: {one_line(exc.strerror or exc)}") from None


def validate_block(block, source: str, start: int, first_frame: int = 0) -> np.ndarray:
    """Validate a vertex block read from ``source`` and return it as float32.

    The checks are those of :func:`coddyac_batch.common.validate.validate_vertices`; a message about a
    coordinate names the global vertex index ``start + i`` and the global frame index
    ``first_frame + f`` rather than the indices in the block, so that it points into the file.

    Parameters
    ----------
    block : (F, n, 3) array_like of real numbers
        Every frame of the vertices ``start .. start + n - 1``.
    source : str
        Name of the input, used in messages.
    start : int
        Global index of the block's first vertex.
    first_frame : int
        Global index of the block's first frame (0 for a block of every frame).

    Returns
    -------
    block : (F, n, 3) float32, C-contiguous
        The input object itself when it already is float32 and C-contiguous.

    Raises
    ------
    InputError
        NaN or infinite coordinate (naming frame and global vertex), wrong shape or dtype.
    """
    source = str(source)
    arr = np.asarray(block)
    if arr.ndim == 3 and arr.shape[1] == 0:
        # validate_vertices rejects zero vertices (an empty mesh); an empty range is fine here.
        return np.ascontiguousarray(arr, dtype=np.float32)
    try:
        return validate_vertices(arr, source)
    except InputError as exc:
        message = str(exc)
        rest = message[len(source) :] if message.startswith(source) else ""
        match = _FRAME_VERTEX.match(rest)
        if (start == 0 and first_frame == 0) or match is None:
            raise
        frame, vertex = int(match.group(1)) + int(first_frame), int(match.group(2)) + int(start)
        raise InputError(f"{source}: frame {frame}, vertex {vertex}:{rest[match.end():]}") from None


def _check_range(start, stop, n_vertices: int) -> tuple[int, int]:
    try:
        a, b = int(start), int(stop)
    except (TypeError, ValueError):
        raise ValueError(f"vertex range must be two integers, got {start!r}, {stop!r}") from None
    if not 0 <= a <= b <= n_vertices:
        raise ValueError(
            f"vertex range [{a}, {b}) is not within [0, {n_vertices}] with start <= stop"
        )
    return a, b


def _check_frames(first, last, n_frames: int) -> tuple[int, int]:
    # Unlike a vertex range, a frame range may not be empty: a block needs at least one frame.
    try:
        a, b = int(first), int(last)
    except (TypeError, ValueError):
        raise ValueError(f"frame range must be two integers, got {first!r}, {last!r}") from None
    if not 0 <= a < b <= n_frames:
        raise ValueError(
            f"frame range [{a}, {b}) is not within [0, {n_frames}] with first < last"
        )
    return a, b


class FacesLeftBehind:
    """What a pickled source holds in place of its faces (or polygons): their count, for
    ``n_faces`` and messages; any other use is a bug of the task that made it, named here."""

    def __init__(self, source: str, field: str, count: int) -> None:
        self.source, self.field, self.count = source, field, count

    def __len__(self) -> int:
        return self.count

    @property
    def shape(self) -> tuple[int, int]:
        return self.count, 3

    def _refuse(self, *args, **kwargs):
        raise RuntimeError(f"{self.source}: the {self.field} stay with the driver; a task must "
                           f"be given the faces it needs")

    __getitem__ = __array__ = __iter__ = _refuse


class VertexSource:
    """An animation read by vertex ranges (base class of every source).

    Attributes
    ----------
    n_frames : int
        Frames ``F``.
    n_vertices : int
        Vertices ``V`` per frame.
    faces : (T, 3) int64, C-contiguous
        Triangles, validated against ``n_vertices``: what is coded.
    polygons : None, or (sizes (P,) int32, corners (sum(sizes),) int64)
        The input's faces where some have 4 or more corners, each in its cyclic order (None:
        every face is a triangle); ``faces`` is then their triangulation, face 0's
        ``sizes[0] - 2`` triangles first (:func:`polygon_faces`).
    source : str
        Where the animation comes from (a path), used in messages.
    chunk_vertices : int
        The natural block size: the store's chunk size, else :data:`DEFAULT_CHUNK_VERTICES`.
        Reads aligned to multiples of it are the cheapest.
    metadata : dict or None
        What the file says of itself beyond the frames, JSON-ready (USD and glTF: the frame
        rate, each frame's time in :data:`TIME_LISTS`, the file, the prim or clip read), kept
        in the archive (FORMAT.md section 11); None for the other kinds.

    Notes
    -----
    Subclasses set the attributes and implement ``_read(start, stop)``, returning the raw
    ``(F, stop - start, 3)`` block; :meth:`read` checks the range and validates the block.
    Those that can read part of the frames without reading all of them also override
    ``_read_frames(start, stop, first, last)`` (raw ``(last - first, stop - start, 3)``).
    """

    n_frames: int
    n_vertices: int
    faces: np.ndarray
    source: str
    chunk_vertices: int = DEFAULT_CHUNK_VERTICES
    polygons: tuple | None = None
    metadata: dict | None = None

    @property
    def n_faces(self) -> int:
        """Number of triangles ``T``."""
        return int(self.faces.shape[0])

    def read(self, start: int, stop: int) -> np.ndarray:
        """Read every frame of the vertices ``start .. stop - 1``.

        Only the bytes of that range are read (except for the in-memory kinds).

        Parameters
        ----------
        start, stop : int
            ``0 <= start <= stop <= n_vertices``.

        Returns
        -------
        block : (F, stop - start, 3) float32, C-contiguous
            A new array the caller owns.

        Raises
        ------
        ValueError
            The range is out of bounds.
        InputError
            The data is unreadable, or has a NaN / infinite coordinate (the message names the
            frame and the global vertex index).
        """
        start, stop = _check_range(start, stop, self.n_vertices)
        return validate_block(self._read(start, stop), self.source, start)

    def read_frames(self, start: int, stop: int, first: int, last: int) -> np.ndarray:
        """Read the frames ``first .. last - 1`` of the vertices ``start .. stop - 1``.

        What an encoder of one temporal segment needs: memory is that segment's frames only,
        and the kinds that can (the point caches) read only their bytes.

        Parameters
        ----------
        start, stop : int
            ``0 <= start <= stop <= n_vertices``.
        first, last : int
            ``0 <= first < last <= n_frames``.

        Returns
        -------
        block : (last - first, stop - start, 3) float32, C-contiguous
            A new array the caller owns.

        Raises
        ------
        ValueError
            A range is out of bounds (the message names it).
        InputError
            The data is unreadable, or has a NaN / infinite coordinate (the message names the
            global frame and the global vertex index).
        """
        start, stop = _check_range(start, stop, self.n_vertices)
        first, last = _check_frames(first, last, self.n_frames)
        return validate_block(self._read_frames(start, stop, first, last), self.source, start,
                              first)

    def _read(self, start: int, stop: int) -> np.ndarray:
        raise NotImplementedError

    def _read_frames(self, start: int, stop: int, first: int, last: int) -> np.ndarray:
        # Correct for any kind, at the cost of reading every frame; copied, so that the frames
        # outside the range are not kept alive by the returned block.
        return np.array(self._read(start, stop)[first:last], order="C")

    def close(self) -> None:
        """Release what the source holds (nothing for most kinds; reads reopen the input)."""

    def __getstate__(self) -> dict:
        # A pickled source goes to a task, which reads vertex ranges only: the whole mesh's
        # faces stay with the driver, so that no task's input grows with the mesh (on a cluster,
        # 130 MB of faces at 2.7M vertices went into every pass's graph and every worker).
        # Faces kept on disk (a FacesFile) travel as their path: a task may read them by blocks.
        state = dict(self.__dict__)
        if "faces" in state and not hasattr(self.faces, "blocks"):
            state["faces"] = FacesLeftBehind(self.source, "faces", self.n_faces)
        if state.get("polygons") is not None:
            state["polygons"] = FacesLeftBehind(self.source, "polygons", len(self.polygons[0]))
        return state

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(frames={self.n_frames}, vertices={self.n_vertices}, "
            f"faces={self.n_faces}, source={self.source!r})"
        )


class AnimationSource(VertexSource):
    """A source over an animation held in memory (``.npz`` inputs, frame directories, tests).

    Parameters
    ----------
    animation : Animation
        Its arrays are used as they are (already validated when it came from a reader or from
        :meth:`Animation.from_arrays`; :meth:`read` validates each block again).
    """

    def __init__(self, animation: Animation) -> None:
        if not isinstance(animation, Animation):
            raise TypeError(f"AnimationSource needs an Animation, got {type(animation).__name__}")
        self.animation = animation
        self.n_frames = animation.n_frames
        self.n_vertices = animation.n_vertices
        self.faces = validate_faces(animation.faces, animation.n_vertices, animation.source)
        self.polygons = animation.polygons
        self.source = animation.source
        self.chunk_vertices = DEFAULT_CHUNK_VERTICES

    def _read(self, start: int, stop: int) -> np.ndarray:
        # A copy, so that a caller modifying the block cannot modify the animation.
        return np.array(self.animation.vertices[:, start:stop, :], dtype=np.float32, order="C")

    def _read_frames(self, start: int, stop: int, first: int, last: int) -> np.ndarray:
        # Only the frames asked for are copied (the default would copy every frame first).
        return np.array(self.animation.vertices[first:last, start:stop, :], dtype=np.float32,
                        order="C")


class FrameWindow(VertexSource):
    """The frames ``first .. last - 1`` of another source, as a source of its own.

    Hands one temporal segment of a long sequence to code written for whole sources (an encoder,
    a dask task): every read is ``source.read_frames(start, stop, first, last)``, so only the
    window's frames are read, and a message about a coordinate names the frame of the real
    input, not of the window. The window holds no resource and does not own ``source``:
    :meth:`close` leaves it open.

    Parameters
    ----------
    source : VertexSource
    first, last : int
        ``0 <= first < last <= source.n_frames``.

    Attributes
    ----------
    parent : VertexSource
        ``source``.
    first, last : int
        The window, in frames of ``parent``.

    Notes
    -----
    ``faces`` and ``polygons`` are ``parent``'s own and ``source`` is ``parent.source``; the window pickles
    whenever ``parent`` does.
    """

    def __init__(self, source: VertexSource, first: int, last: int) -> None:
        if not isinstance(source, VertexSource):
            raise TypeError(f"FrameWindow needs a VertexSource, got {type(source).__name__}")
        self.parent = source
        self.first, self.last = _check_frames(first, last, source.n_frames)
        self.n_frames = self.last - self.first
        self.n_vertices = source.n_vertices
        self.faces = source.faces
        self.polygons = source.polygons
        self.source = source.source
        self.chunk_vertices = source.chunk_vertices

    def read(self, start: int, stop: int) -> np.ndarray:
        """Every frame of the window of the vertices ``start .. stop - 1`` (see
        :meth:`VertexSource.read`; messages name the frames of ``parent``)."""
        return self.parent.read_frames(start, stop, self.first, self.last)

    def read_frames(self, start: int, stop: int, first: int, last: int) -> np.ndarray:
        """The window's frames ``first .. last - 1`` (see :meth:`VertexSource.read_frames`),
        read as frames ``self.first + first ..`` of ``parent``, so that windows nest."""
        first, last = _check_frames(first, last, self.n_frames)
        return self.parent.read_frames(start, stop, self.first + first, self.first + last)

    def __repr__(self) -> str:
        return f"FrameWindow({self.parent!r}, first={self.first}, last={self.last})"


def iter_blocks(
    source: VertexSource, chunk_vertices: int | None = None
) -> Iterator[tuple[int, int, np.ndarray]]:
    """Read a source block by block, in vertex order.

    Parameters
    ----------
    source : VertexSource
    chunk_vertices : int, optional
        Vertices per block (the last block may be shorter); ``source.chunk_vertices`` by default.

    Yields
    ------
    start, stop : int
        The vertex range of the block.
    block : (F, stop - start, 3) float32
        ``source.read(start, stop)``.
    """
    size = int(source.chunk_vertices if chunk_vertices is None else chunk_vertices)
    if size <= 0:
        raise ValueError(f"chunk_vertices must be positive, got {size}")
    for start in range(0, source.n_vertices, size):
        stop = min(source.n_vertices, start + size)
        yield start, stop, source.read(start, stop)


def polygon_faces(sizes, corners, points, source: str) -> tuple[np.ndarray, tuple | None]:
    """The triangles a reader codes for its faces, and its polygons.

    Parameters
    ----------
    sizes : (P,) array_like of integers
        Corners of each face (validated: :func:`~coddyac_batch.common.validate.validate_polygons`).
    corners : (sum(sizes),) array_like of integers
        The faces' vertex indices, one face after the other.
    points : (V, 3) array_like of real numbers
        The first frame, which the cut of a polygon that is not convex and planar follows.
    source : str
        The input, named in messages.

    Returns
    -------
    faces : (T, 3) int64
        Every face with ``n`` corners cut into ``n - 2`` triangles, face 0's first
        (:func:`coddyac_batch.io.triangulate.triangulate`: a fan where it is safe, ear clipping
        elsewhere).
    polygons : (sizes int32, corners int64), or None when every face is a triangle (which then
        codes as any triangle mesh does)
    """
    sizes, corners = validate_polygons(sizes, corners, np.shape(points)[0], source)
    faces, _ = triangulate(sizes, corners, points)
    if np.all(sizes == 3):
        return faces, None
    return faces, (sizes, corners)
