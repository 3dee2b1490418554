"""Sinks: outputs written block by block, for decompression of large animations.

A sink is opened with the shape of the animation (and its faces), receives blocks, and is then
either closed (the output is renamed into place, complete) or aborted (the temporary is removed).
Every sink builds its output under a hidden temporary sibling name (:mod:`coddyac_batch.atomic`), so an
interrupted decompression never leaves a complete-looking output. :func:`open_sink` picks the kind
from the output path:

- ``NAME.pc2`` (:class:`~.pc2.PC2Writer`) and ``NAME.mdd`` (:class:`~.mdd.MDDWriter`): point
  caches (faces are not stored), ``axis == "frames"``;
- ``NAME.npz`` (:class:`NpzSink`): gathered in memory and written at :meth:`~Sink.close`,
  ``axis == "frames"``;
- ``NAME.zarr`` (:class:`~.store.StoreWriter`): a trajectory store (docs/format/store.md),
  ``axis == "vertices"``;
- any other path (:class:`FramesSink`): a directory of OBJ (default) or PLY frame files,
  ``axis == "frames"``.

``axis`` says which blocks a sink takes: ``"frames"``: ``write(start, stop, block)`` with
``block`` (stop - start, V, 3), frames ``start .. stop - 1``; ``"vertices"``: ``block``
(F, stop - start, 3), every frame of vertices ``start .. stop - 1`` (for the store, ranges
aligned to ``sink.chunk_vertices`` are the cheapest; see :class:`~.store.StoreWriter`). Blocks
may come in any order and may be rewritten; :meth:`Sink.close` refuses (and aborts) unless every
frame / vertex was written. Sinks are not thread-safe: one writer at a time.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from coddyac_batch.errors import OutputExistsError
from coddyac_batch.atomic import _prepare, atomic_directory
from coddyac_batch.io.animation import Animation
from coddyac_batch.io.frames import (
    FRAME_FORMATS,
    _check_replaceable,
    _FrameFileWriter,
    frame_file_names,
)
from coddyac_batch.io.npz import write_npz
from coddyac_batch.validate import _shape_text

__all__ = ["AXES", "FramesSink", "NpzSink", "Sink", "open_sink", "sink_kind"]

#: The values of :attr:`Sink.axis`.
AXES = ("frames", "vertices")


class _Aborted(Exception):
    """Thrown into a staging context manager to make it discard its temporary."""


class _Staging:
    """Drives an ``atomic_file`` / ``atomic_directory`` context manager by hand.

    A sink's life spans many calls, so the ``with`` block of the atomic helpers is opened in the
    constructor and ended in :meth:`commit` (rename into place) or :meth:`discard` (remove).
    """

    def __init__(self, manager) -> None:
        self._manager = manager
        self.target = manager.__enter__()
        self._open = True

    def commit(self) -> None:
        self._open = False
        self._manager.__exit__(None, None, None)

    def discard(self) -> None:
        if self._open:
            self._open = False
            # The helpers remove their temporary and re-raise what they are given; a context
            # manager re-raising the very exception passed in returns False instead.
            exc = _Aborted()
            self._manager.__exit__(_Aborted, exc, None)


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
            f"faces must be a (T, 3) integer array with T >= 1, got shape {_shape_text(arr.shape)}"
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
                f"{_shape_text(self._block_shape(b - a))}, got shape {_shape_text(arr.shape)} "
                f"and dtype {arr.dtype}"
            )
        self._write(a, b, np.ascontiguousarray(arr, dtype=np.float32))
        self._written.append((a, b))

    def _missing(self) -> tuple[int, int] | None:
        # Coverage from the list of written ranges: O(blocks), not O(vertices), in memory.
        covered = 0
        for a, b in sorted(self._written):
            if a > covered:
                return covered, a
            covered = max(covered, b)
        return None if covered >= self._length else (covered, self._length)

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
        missing = self._missing()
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


class NpzSink(Sink):
    """An ``.npz`` output (see :func:`~coddyac_batch.io.npz.write_npz`), gathered in memory.

    ``.npz`` cannot be written by parts, so the whole ``(F, V, 3)`` float32 array is held until
    :meth:`close`: only for outputs that fit in memory.
    """

    axis = "frames"

    def __init__(self, path, n_frames, n_vertices, faces, *, overwrite: bool = False) -> None:
        super().__init__(path, n_frames, n_vertices)
        self.faces = check_faces(faces, self.n_vertices)
        self._overwrite = bool(overwrite)
        _prepare(Path(self.path), self._overwrite)  # OutputExistsError now, not at the end
        if os.path.isdir(self.path):
            raise OutputExistsError(f"{self.path}: output exists and is a directory, not a file")
        self._vertices = np.zeros((self.n_frames, self.n_vertices, 3), dtype=np.float32)

    def _write(self, start, stop, block) -> None:
        self._vertices[start:stop] = block

    def _finish(self) -> None:
        write_npz(self.path, Animation(self._vertices, self.faces, self.path),
                  overwrite=self._overwrite)
        self._vertices = None

    def _discard(self) -> None:
        self._vertices = None


class FramesSink(Sink):
    """A directory of OBJ or PLY frame files (as :func:`~coddyac_batch.io.frames.write_frames`).

    Each frame file is written as soon as its frame arrives; the directory is renamed into place
    by :meth:`close`. With ``overwrite``, an existing directory is only replaced when it holds
    nothing but frame files.
    """

    axis = "frames"

    def __init__(self, path, n_frames, n_vertices, faces, fmt: str = "obj", *,
                 overwrite: bool = False) -> None:
        super().__init__(path, n_frames, n_vertices)
        self.faces = check_faces(faces, self.n_vertices)
        self._writer = _FrameFileWriter(fmt, self.faces, self.n_vertices)
        self.fmt = self._writer.fmt
        self._names = frame_file_names(self.n_frames, self.fmt)
        if overwrite:
            _check_replaceable(Path(self.path))
        self._staging = _Staging(atomic_directory(self.path, overwrite=overwrite))

    def _write(self, start, stop, block) -> None:
        for i in range(start, stop):
            self._writer.write(self._staging.target / self._names[i], block[i - start])

    def _finish(self) -> None:
        self._staging.commit()

    def _discard(self) -> None:
        self._staging.discard()


_SUFFIX_KINDS = {".pc2": "pc2", ".mdd": "mdd", ".npz": "npz", ".zarr": "zarr"}


def sink_kind(path, fmt: str | None = None) -> str:
    """The kind of output :func:`open_sink` writes at ``path``: pc2, mdd, npz, zarr, obj or ply.

    Raises
    ------
    ValueError
        ``fmt`` is unknown or contradicts the path's suffix, or the path ends in ``.obj`` /
        ``.ply`` (a single mesh file cannot hold an animation).
    """
    name = os.fspath(path)
    suffix = Path(name.rstrip("/\\") or name).suffix.lower()
    by_path = _SUFFIX_KINDS.get(suffix, "frames")
    if by_path == "frames" and suffix[1:] in FRAME_FORMATS:
        raise ValueError(
            f"{name}: a single {suffix} file cannot hold an animation; give a directory for the "
            f"frames (fmt={suffix[1:]!r})"
        )
    if fmt is None:
        return "obj" if by_path == "frames" else by_path
    kind = str(fmt).lower()
    if kind in FRAME_FORMATS:
        if by_path != "frames":
            raise ValueError(f"{name}: format {kind!r} writes a directory of frames, but the "
                             f"path ends in {suffix}")
        return kind
    if kind in _SUFFIX_KINDS.values():
        if by_path != kind:
            raise ValueError(f"{name}: format {kind!r} needs a path ending in .{kind}")
        return kind
    raise ValueError(
        f"unknown output format {fmt!r}, expected one of pc2, mdd, npz, zarr, obj, ply"
    )


def open_sink(
    path,
    n_frames: int,
    n_vertices: int,
    faces,
    fmt: str | None = None,
    overwrite: bool = False,
    *,
    chunk_vertices: int | None = None,
    source: str = "<memory>",
) -> Sink:
    """Open an output to be written block by block, choosing its kind from the path.

    Parameters
    ----------
    path : str or path-like
        ``.pc2``, ``.mdd``, ``.npz``, ``.zarr`` (a trajectory store), or any other path: a
        directory of frame files. Missing parents are created.
    n_frames, n_vertices : int
        Shape ``(F, V, 3)`` of the animation to write.
    faces : (T, 3) array_like of integers, or None
        Triangles; ignored (may be None) for point caches, which store none.
    fmt : {None, "obj", "ply", "pc2", "mdd", "npz", "zarr"}
        For a frame directory, ``"obj"`` (default) or ``"ply"``; other values must agree with
        the path.
    overwrite : bool
        Replace an existing output (only once the new one is complete).
    chunk_vertices : int, optional
        Store outputs only: vertices per chunk (default 8192).
    source : str
        Store outputs only: the ``source`` recorded in the store's attributes.

    Returns
    -------
    Sink
        Use as a context manager (close on success, abort on an exception) or call
        :meth:`Sink.close` / :meth:`Sink.abort`.

    Raises
    ------
    OutputExistsError
        ``path`` exists and ``overwrite`` is false (raised here, before anything is written).
    ValueError
        Bad shape, faces, ``fmt`` or ``chunk_vertices``.
    """
    kind = sink_kind(path, fmt)
    if kind in ("pc2", "mdd"):
        if kind == "pc2":
            from coddyac_batch.io.pc2 import PC2Writer

            writer = PC2Writer
        else:
            from coddyac_batch.io.mdd import MDDWriter

            writer = MDDWriter
        return writer(path, n_frames, n_vertices, overwrite=overwrite)
    if kind == "npz":
        return NpzSink(path, n_frames, n_vertices, faces, overwrite=overwrite)
    if kind == "zarr":
        from coddyac_batch.io.store import DEFAULT_CHUNK_VERTICES, StoreWriter

        return StoreWriter(
            path, n_frames, n_vertices, faces,
            chunk_vertices=DEFAULT_CHUNK_VERTICES if chunk_vertices is None else chunk_vertices,
            source=source, overwrite=overwrite,
        )
    return FramesSink(path, n_frames, n_vertices, faces, kind, overwrite=overwrite)
