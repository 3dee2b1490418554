"""The base class of every output kind, :class:`Sink`, and what every writer shares.

A sink is opened with the shape of the animation (and its faces), receives blocks, and
is then either closed (the output is renamed into place, complete) or aborted (the temporary is
removed). Every sink builds its output under a hidden temporary sibling name
(:mod:`coddyac_batch.storage.atomic`), so an interrupted decompression never leaves a complete-looking
output. ``axis`` says which blocks a sink takes: ``"frames"``: ``write(start, stop, block)`` with
``block`` (stop - start, V, 3), frames ``start .. stop - 1``; ``"vertices"``: ``block``
(F, stop - start, 3), every frame of vertices ``start .. stop - 1`` (for the store, ranges
aligned to ``sink.chunk_vertices`` are the cheapest; see :class:`~.store.StoreWriter`). Blocks
may come in any order and may be rewritten; :meth:`Sink.close` refuses (and aborts) unless every
frame / vertex was written. Sinks are not thread-safe: one writer at a time.

The kinds themselves live with their formats; :mod:`.dispatch` picks one from a path;
:mod:`.source` is the other side, the inputs.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from coddyac_batch.common.validate import shape_text, validate_polygons
from coddyac_batch.errors import InputError

__all__ = [
    "AXES",
    "TIME_LISTS",
    "Sink",
    "Staging",
    "WriteBehind",
    "check_dimensions",
    "check_faces",
    "check_polygons",
    "first_gap",
    "metadata_of_frames",
]

#: The values of :attr:`Sink.axis`.
AXES = ("frames", "vertices")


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
