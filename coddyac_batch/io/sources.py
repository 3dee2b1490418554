"""Vertex sources: every input kind read by vertex ranges, all frames at once.

The out-of-core path reads an animation as a stream of vertex blocks ``(F, n, 3)``: every frame of
``n`` consecutive vertices (the trajectories of those vertices), so that memory depends on the
block size and the frame count, never on the vertex count. :func:`open_source` picks the reader
from the path:

- ``NAME.pc2`` (:class:`~.pc2.PC2Source`) and ``NAME.mdd`` (:class:`~.mdd.MDDSource`): one seek
  and one read per frame; the faces come from ``faces=MESH``;
- a directory holding ``zarr.json``, the trajectory store (:class:`~.store.StoreSource`): the
  zarr chunks that overlap the range;
- ``NAME.npz`` and directories of OBJ / PLY frames (:class:`AnimationSource`): read whole into
  memory once (an ``.npz`` cannot be streamed; large frame sequences should be ingested into a
  store).

Every block a source returns is validated (NaN / infinite coordinates are an
:class:`~coddyac_batch.errors.InputError` naming the frame and the *global* vertex index), and the
faces are validated once, when the source is opened.

Sources hold no open file or memory map between reads (a memory map of a whole multi-GB file would
count its touched pages as resident memory), so they are cheap to keep and can be pickled to
worker processes.
"""

from __future__ import annotations

import os
import re
import stat
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from coddyac_batch.errors import InputError
from coddyac_batch.io.animation import Animation
from coddyac_batch.io.frames import FRAME_FORMATS, _load_frame, read_frames
from coddyac_batch.io.npz import read_npz
from coddyac_batch.validate import _one_line, validate_faces, validate_vertices

__all__ = [
    "DEFAULT_CHUNK_VERTICES",
    "AnimationSource",
    "VertexSource",
    "iter_chunks",
    "load_faces_mesh",
    "open_source",
    "validate_block",
]

#: Block size (vertices) of the sources without a natural chunking of their own, and the default
#: ``chunk_vertices`` of the trajectory store: 8192 vertices x 200 frames x 12 bytes = 19 MiB, so a
#: task holding a chunk and its float64 work stays near 100 MB.
DEFAULT_CHUNK_VERTICES = 8192

_KINDS = (
    "expected a .pc2 or .mdd point cache, a .npz file, a trajectory store (a zarr directory) or "
    "a directory of .obj or .ply frame files"
)

# The wording of validate_vertices' coordinate messages ("SOURCE: frame F, vertex V: ..."); the
# vertex it names is local to the block it was given.
_FRAME_VERTEX = re.compile(r"^: frame (\d+), vertex (\d+):")


def validate_block(block, source: str, start: int) -> np.ndarray:
    """Validate a vertex block read from ``source`` and return it as float32.

    The checks are those of :func:`coddyac_batch.validate.validate_vertices`; a message about a
    coordinate names the global vertex index ``start + i`` rather than the index in the block.

    Parameters
    ----------
    block : (F, n, 3) array_like of real numbers
        Every frame of the vertices ``start .. start + n - 1``.
    source : str
        Name of the input, used in messages.
    start : int
        Global index of the block's first vertex.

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
        if start == 0 or match is None:
            raise
        frame, vertex = int(match.group(1)), int(match.group(2)) + int(start)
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


class VertexSource:
    """An animation read by vertex ranges (base class of every source).

    Attributes
    ----------
    n_frames : int
        Frames ``F``.
    n_vertices : int
        Vertices ``V`` per frame.
    faces : (T, 3) int64, C-contiguous
        Triangles, validated against ``n_vertices``.
    source : str
        Where the animation comes from (a path), used in messages.
    chunk_vertices : int
        The natural block size: the store's chunk size, else :data:`DEFAULT_CHUNK_VERTICES`.
        Reads aligned to multiples of it are the cheapest.

    Notes
    -----
    Subclasses set the attributes and implement ``_read(start, stop)``, returning the raw
    ``(F, stop - start, 3)`` block; :meth:`read` checks the range and validates the block.
    """

    n_frames: int
    n_vertices: int
    faces: np.ndarray
    source: str
    chunk_vertices: int = DEFAULT_CHUNK_VERTICES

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

    def _read(self, start: int, stop: int) -> np.ndarray:
        raise NotImplementedError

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
        self.source = animation.source
        self.chunk_vertices = DEFAULT_CHUNK_VERTICES

    def _read(self, start: int, stop: int) -> np.ndarray:
        # A copy, so that a caller modifying the block cannot modify the animation.
        return np.array(self.animation.vertices[:, start:stop, :], dtype=np.float32, order="C")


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


def load_faces_mesh(mesh, n_points: int, cache: str) -> np.ndarray:
    """The connectivity of a point cache, from a mesh file (``--faces MESH``).

    The mesh is read like a frame file (trimesh with ``process=False, maintain_order=True``, so
    that no vertex is merged, dropped or reordered); only its faces are kept, and its vertex count
    must equal the cache's point count.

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

    Raises
    ------
    InputError
        Not an OBJ/PLY file, unreadable, no faces, or a vertex count other than ``n_points``
        (naming both files and both counts).
    """
    if not isinstance(mesh, (str, os.PathLike)):
        return validate_faces(mesh, n_points, cache)
    name = os.fspath(mesh)
    suffix = Path(name).suffix.lower()
    if suffix[1:] not in FRAME_FORMATS:
        raise InputError(
            f"{name}: the faces mesh must be an .obj or .ply file, got '{suffix or name}'"
        )
    if not os.path.isfile(name):
        raise InputError(f"{name}: no such faces mesh file")
    vertices, faces = _load_frame(Path(name), suffix[1:])
    if vertices.shape[0] != n_points:
        raise InputError(
            f"{name}: the faces mesh has {vertices.shape[0]} vertices but the point cache "
            f"{cache} has {n_points} points; they must be equal"
        )
    return validate_faces(faces, n_points, name)


def stat_input(path) -> tuple[str, int]:
    """(path as str, st_mode) of an input, or a one-line InputError naming it."""
    name = os.fspath(path)
    try:
        return name, os.stat(name).st_mode
    except FileNotFoundError:
        raise InputError(f"{name}: no such file or directory") from None
    except OSError as exc:
        raise InputError(f"{name}: cannot access: {_one_line(exc.strerror or exc)}") from None


def open_source(path: str | os.PathLike, faces=None, storage_options: dict | None = None) -> VertexSource:
    """Open any supported input as a :class:`VertexSource`, choosing the reader from the path.

    Parameters
    ----------
    path : str or path-like
        A ``.pc2`` or ``.mdd`` point cache, a trajectory store (a directory holding
        ``zarr.json``, see docs/format/store.md), a ``.npz`` file, or a directory of ``.obj`` or
        ``.ply`` frames. The last two are read whole into memory (``.npz`` cannot be streamed;
        mesh text formats are slow to parse): ingest large frame sequences into a store once
        (:func:`~coddyac_batch.io.store.write_store`) and read that.
    faces : str or path-like, optional
        Required for point caches (which hold no faces), refused for the kinds that carry their
        own: an ``.obj`` or ``.ply`` mesh whose vertices are the cache's points, in the same order.
        An integer ``(T, 3)`` array is also accepted.

    Returns
    -------
    VertexSource

    Raises
    ------
    InputError
        Missing or unknown input (naming it), ``faces`` missing for a point cache or given for
        another kind, or any error of the kind's reader (one line, naming the file and field).
    """
    from ..remote import is_url
    if is_url(path):
        # Only trajectory stores are read through fsspec: they are the chunked, streamable kind.
        from .store import StoreSource
        if faces is not None:
            raise InputError(f"{path}: --faces is for point caches, a trajectory store has its faces")
        return StoreSource(path, storage_options)
    name, mode = stat_input(path)
    suffix = Path(name).suffix.lower()
    if stat.S_ISDIR(mode):
        if os.path.exists(os.path.join(name, "zarr.json")) or suffix == ".zarr":
            kind = "trajectory store"
        else:
            kind = "directory of frame files"
    elif stat.S_ISREG(mode) and suffix in (".pc2", ".mdd"):
        kind = suffix[1:].upper()
    elif stat.S_ISREG(mode) and suffix == ".npz":
        kind = ".npz file"
    elif stat.S_ISREG(mode) and suffix in (".obj", ".ply"):
        raise InputError(
            f"{name}: a single {suffix} mesh is not an animation; give the directory holding "
            "one such file per frame (or use it as --faces of a point cache)"
        )
    else:
        what = f"'{suffix}' file" if stat.S_ISREG(mode) and suffix else "input"
        raise InputError(f"{name}: unknown {what}; {_KINDS}")

    if kind in ("PC2", "MDD"):
        if faces is None:
            raise InputError(
                f"{name}: a {kind} point cache holds no faces; give the connectivity with "
                "--faces MESH (an .obj or .ply file with the same vertices)"
            )
        if kind == "PC2":
            from coddyac_batch.io.pc2 import PC2Source

            return PC2Source(name, faces)
        from coddyac_batch.io.mdd import MDDSource

        return MDDSource(name, faces)
    if faces is not None:
        raise InputError(
            f"{name}: a {kind} carries its own faces; --faces is only for .pc2 and .mdd "
            "point caches"
        )
    if kind == "trajectory store":
        from coddyac_batch.io.store import StoreSource

        return StoreSource(name)
    if kind == ".npz file":
        return AnimationSource(read_npz(name))
    return AnimationSource(read_frames(name))
