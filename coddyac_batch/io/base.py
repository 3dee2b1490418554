"""The base classes of every input and output kind: vertex sources and sinks.

**Sources.** The out-of-core path reads an animation as a stream of vertex blocks ``(F, n, 3)``:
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

**Sinks.** A sink is opened with the shape of the animation (and its faces), receives blocks, and
is then either closed (the output is renamed into place, complete) or aborted (the temporary is
removed). Every sink builds its output under a hidden temporary sibling name
(:mod:`coddyac_batch.storage.atomic`), so an interrupted decompression never leaves a complete-looking
output. ``axis`` says which blocks a sink takes: ``"frames"``: ``write(start, stop, block)`` with
``block`` (stop - start, V, 3), frames ``start .. stop - 1``; ``"vertices"``: ``block``
(F, stop - start, 3), every frame of vertices ``start .. stop - 1`` (for the store, ranges
aligned to ``sink.chunk_vertices`` are the cheapest; see :class:`~.store.StoreWriter`). Blocks
may come in any order and may be rewritten; :meth:`Sink.close` refuses (and aborts) unless every
frame / vertex was written. Sinks are not thread-safe: one writer at a time.

The kinds themselves live with their formats (:mod:`.npz`, :mod:`.frames`, :mod:`.pc2`,
:mod:`.mdd`, :mod:`.store`); :mod:`.dispatch` picks one from a path.
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from coddyac_batch.common.blocks import DEFAULT_CHUNK_VERTICES
from coddyac_batch.common.validate import one_line, shape_text, validate_faces, validate_polygons, validate_vertices
from coddyac_batch.errors import InputError
from coddyac_batch.io.animation import Animation
from coddyac_batch.io.polygons import triangulate

__all__ = [
    "AXES",
    "DEFAULT_CHUNK_VERTICES",
    "AnimationSource",
    "FrameWindow",
    "Sink",
    "Staging",
    "VertexSource",
    "check_dimensions",
    "check_faces",
    "check_polygons",
    "first_gap",
    "iter_chunks",
    "open_input",
    "polygon_faces",
    "validate_block",
]

#: The values of :attr:`Sink.axis`.
AXES = ("frames", "vertices")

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


def iter_chunks(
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


class _Aborted(Exception):
    """Thrown into a staging context manager to make it discard its temporary."""


class Staging:
    """Drives an ``atomic_file`` / ``atomic_directory`` context manager by hand.

    A sink's life spans many calls, so the ``with`` block of the atomic helpers is opened in the
    constructor and ended in :meth:`commit` (rename into place) or :meth:`discard` (remove).

    Parameters
    ----------
    manager : context manager
        ``atomic_file(...)`` or ``atomic_directory(...)``, not yet entered.

    Attributes
    ----------
    target
        What the manager's ``__enter__`` gave: the open temporary file or the temporary
        directory's path.
    """

    def __init__(self, manager) -> None:
        self._manager = manager
        self.target = manager.__enter__()
        self._open = True

    def commit(self) -> None:
        """Rename the temporary into place."""
        self._open = False
        self._manager.__exit__(None, None, None)

    def discard(self) -> None:
        """Remove the temporary. Idempotent."""
        if self._open:
            self._open = False
            # The helpers remove their temporary and re-raise what they are given; a context
            # manager re-raising the very exception passed in returns False instead.
            exc = _Aborted()
            self._manager.__exit__(_Aborted, exc, None)


#: The metadata keys that list one time a frame: glTF's seconds, USD's time codes.
TIME_LISTS = ("times", "time_codes")


def metadata_of_frames(metadata: dict | None, first: int, last: int) -> dict | None:
    """``metadata`` of frames ``first`` to ``last - 1`` only: its per-frame time lists cut."""
    if not metadata:
        return None
    return {k: (v[first:last] if k in TIME_LISTS and isinstance(v, list) else v) for k, v in metadata.items()}


def check_dimensions(n_frames, n_vertices) -> tuple[int, int]:
    """Check an output shape: positive integers (ValueError otherwise)."""
    try:
        f, v = int(n_frames), int(n_vertices)
    except (TypeError, ValueError):
        raise ValueError(f"n_frames and n_vertices must be integers, got {n_frames!r}, "
                         f"{n_vertices!r}") from None
    if f <= 0 or v <= 0:
        raise ValueError(f"an output needs at least one frame and one vertex, got {f} x {v}")
    return f, v


def check_faces(faces, n_vertices: int) -> np.ndarray:
    """Faces a caller hands a sink: (T >= 1, 3) integers within ``[0, n_vertices)``.

    Returns
    -------
    faces : (T, 3) int64, C-contiguous

    Raises
    ------
    ValueError
        Naming the shape, dtype or the first bad index.
    """
    arr = np.asarray(faces)
    if arr.ndim != 2 or arr.shape[1] != 3 or arr.shape[0] == 0 or arr.dtype.kind not in "iu":
        raise ValueError(
            f"faces must be a (T, 3) integer array with T >= 1, got shape {shape_text(arr.shape)}"
            f" and dtype {arr.dtype}"
        )
    bad = (arr < 0) | (arr >= n_vertices)
    if bad.any():
        t = int(np.argmax(bad.any(axis=1)))
        raise ValueError(
            f"faces[{t}] = {tuple(int(i) for i in arr[t])} refers to a vertex outside "
            f"[0, {n_vertices})"
        )
    return np.ascontiguousarray(arr, dtype=np.int64)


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
        (:func:`coddyac_batch.io.polygons.triangulate`: a fan where it is safe, ear clipping
        elsewhere).
    polygons : (sizes int32, corners int64), or None when every face is a triangle (which then
        codes as any triangle mesh does)
    """
    sizes, corners = validate_polygons(sizes, corners, np.shape(points)[0], source)
    faces, _ = triangulate(sizes, corners, points)
    if np.all(sizes == 3):
        return faces, None
    return faces, (sizes, corners)


def check_polygons(polygons, faces: np.ndarray, n_vertices: int) -> tuple | None:
    """Polygons a caller hands a sink with its triangles ``faces`` (None, or (sizes, corners):
    each face's corners in its cyclic order, cut into those triangles).

    Returns
    -------
    None, or (sizes (P,) int32, corners (sum(sizes),) int64)

    Raises
    ------
    ValueError
        Naming the first bad face or size.
    """
    if polygons is None:
        return None
    try:
        sizes, corners = validate_polygons(*polygons, n_vertices, "polygons")
    except InputError as exc:
        raise ValueError(str(exc)) from None
    except (TypeError, ValueError):
        raise ValueError("polygons must be None or (sizes, corners), two 1-D integer arrays") from None
    if int(sizes.astype(np.int64).sum()) - 2 * sizes.size != faces.shape[0]:
        raise ValueError(f"{sizes.size} polygons of {corners.size} corners are not cut into the "
                         f"{faces.shape[0]} triangles given")
    return sizes, corners


def first_gap(spans, length: int) -> tuple[int, int] | None:
    """The first range of ``[0, length)`` that no span covers, or None when they cover it all.

    Parameters
    ----------
    spans : iterable of (int, int)
        Half-open ranges ``[a, b)``, in any order, possibly overlapping.
    length : int

    Notes
    -----
    O(spans) in memory, not O(length): a sink tracks what was written as a list of ranges.
    """
    covered = 0
    for a, b in sorted(spans):
        if a > covered:
            return covered, a
        covered = max(covered, b)
    return None if covered >= length else (covered, length)


class Sink:
    """An output written block by block (base class of every sink).

    Attributes
    ----------
    path : str
        The final output path (nothing is there until :meth:`close`).
    n_frames, n_vertices : int
        Shape of the animation being written.
    axis : {"frames", "vertices"}
        Which blocks :meth:`write` takes (see the module documentation).

    Notes
    -----
    Subclasses set ``axis``, call ``Sink.__init__`` and implement ``_write(start, stop, block)``
    (``block`` already checked, float32 C-contiguous), ``_finish()`` (make the output complete
    and rename it into place) and ``_discard()`` (remove the temporary).
    """

    axis: str = "frames"

    def __init__(self, path, n_frames: int, n_vertices: int) -> None:
        self.path = os.fspath(path)
        self.n_frames, self.n_vertices = check_dimensions(n_frames, n_vertices)
        self._written: list[tuple[int, int]] = []
        self._state = "open"

    @property
    def _length(self) -> int:
        return self.n_frames if self.axis == "frames" else self.n_vertices

    def _block_shape(self, n: int) -> tuple[int, int, int]:
        return (n, self.n_vertices, 3) if self.axis == "frames" else (self.n_frames, n, 3)

    def write(self, start: int, stop: int, block) -> None:
        """Write one block.

        Parameters
        ----------
        start, stop : int
            Frame range (``axis == "frames"``) or vertex range (``axis == "vertices"``),
            ``0 <= start < stop <= length``.
        block : (stop - start, V, 3) or (F, stop - start, 3) array_like of real numbers
            Converted to float32.

        Raises
        ------
        ValueError
            The sink is closed, the range is out of bounds, or the block has the wrong shape.
        """
        if self._state != "open":
            raise ValueError(f"{self.path}: sink is {self._state}; no more blocks can be written")
        try:
            a, b = int(start), int(stop)
        except (TypeError, ValueError):
            raise ValueError(f"block range must be two integers, got {start!r}, {stop!r}") from None
        if not 0 <= a < b <= self._length:
            raise ValueError(
                f"{self.path}: {self.axis} range [{a}, {b}) is empty or not within "
                f"[0, {self._length}]"
            )
        arr = np.asarray(block)
        if arr.shape != self._block_shape(b - a) or arr.dtype.kind not in "fiu":
            raise ValueError(
                f"{self.path}: block for {self.axis} [{a}, {b}) must be a real array of shape "
                f"{shape_text(self._block_shape(b - a))}, got shape {shape_text(arr.shape)} "
                f"and dtype {arr.dtype}"
            )
        self._write(a, b, np.ascontiguousarray(arr, dtype=np.float32))
        self._written.append((a, b))

    def close(self) -> None:
        """Finish the output and rename it into place.

        Raises
        ------
        ValueError
            Some frames / vertices were never written: the output is aborted (nothing is left
            at ``path``) and the message names the first missing range.
        """
        if self._state == "closed":
            return
        if self._state != "open":
            raise ValueError(f"{self.path}: sink is {self._state}; it cannot be closed")
        missing = first_gap(self._written, self._length)
        if missing is not None:
            self.abort()
            raise ValueError(
                f"{self.path}: {self.axis} [{missing[0]}, {missing[1]}) were never written; "
                "output discarded"
            )
        try:
            self._finish()
        except BaseException:
            self.abort()
            raise
        self._state = "closed"

    def abort(self) -> None:
        """Remove everything written so far; nothing is left at ``path``. Idempotent."""
        if self._state == "open":
            self._state = "aborted"
            self._discard()

    def _write(self, start: int, stop: int, block: np.ndarray) -> None:
        raise NotImplementedError

    def _finish(self) -> None:
        raise NotImplementedError

    def _discard(self) -> None:
        raise NotImplementedError

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}({self.path!r}, frames={self.n_frames}, "
            f"vertices={self.n_vertices}, axis={self.axis!r}, state={self._state!r})"
        )


class WriteBehind:
    """Blocks written to a sink on a thread while the caller computes the next one.

    One write is in flight at most: :meth:`write` first waits for the one before. The blocks
    live in two buffers of ``largest`` float32 values, handed out in turn by :meth:`buffer`, so
    the one being filled is never the one being written, and no block is a fresh allocation
    (whose pages would be faulted in again for every block).

    Use as a context manager: leaving it waits for the last write and raises its error.
    """

    def __init__(self, sink: Sink, largest: int) -> None:
        self._sink = sink
        self._largest = int(largest)
        self._buffers: list[np.ndarray | None] = [None, None]
        self._turn = 0
        self._pool = ThreadPoolExecutor(1, thread_name_prefix="coddyac-write")
        self._pending = None

    def buffer(self, shape: tuple[int, ...]) -> np.ndarray:
        """A C-contiguous float32 array of ``shape`` (at most ``largest`` values), free to fill."""
        size = int(np.prod(shape))
        if size > self._largest:
            raise ValueError(f"a block of {size} values does not fit buffers of {self._largest}")
        if self._buffers[self._turn] is None:
            self._buffers[self._turn] = np.empty(self._largest, dtype=np.float32)
        flat = self._buffers[self._turn]
        self._turn ^= 1
        return flat[:size].reshape(shape)

    def write(self, start: int, stop: int, block: np.ndarray) -> None:
        """Write ``block`` (as :meth:`Sink.write`) once the write before it has finished."""
        self._wait()
        self._pending = self._pool.submit(self._sink.write, start, stop, block)

    def write_tile(self, start: int, stop: int, first: int, last: int, block: np.ndarray) -> None:
        """Write ``block`` (as ``write_tile`` of a store sink: frames ``first .. last - 1`` of
        vertices ``start .. stop - 1``) once the write before it has finished."""
        self._wait()
        self._pending = self._pool.submit(self._sink.write_tile, start, stop, first, last, block)

    def _wait(self) -> None:
        pending, self._pending = self._pending, None
        if pending is not None:
            pending.result()

    def __enter__(self) -> WriteBehind:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        try:
            if exc_type is None:
                self._wait()
            elif self._pending is not None:
                self._pending.exception()  # let it finish; the caller's error is the one raised
        finally:
            self._pool.shutdown(wait=True)
            self._buffers = [None, None]
