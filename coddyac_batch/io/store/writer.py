"""Writing a trajectory store chunk by chunk (:class:`StoreWriter`), and ingesting a source into
one (:func:`write_store`).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from coddyac_batch.common.validate import validate_faces
from coddyac_batch.errors import OutputExistsError
from coddyac_batch.io.sink import Sink, Staging, check_faces, first_gap
from coddyac_batch.io.source import DEFAULT_CHUNK_VERTICES, VertexSource, validate_block
from coddyac_batch.io.store.layout import (
    FACE_CHUNK_ROWS,
    STORE_ATTRIBUTE,
    ZSTD_LEVEL,
    is_store,
    store_chunk_frames,
    store_codecs,
    store_header,
)
from coddyac_batch.storage.atomic import atomic_directory


class StoreWriter(Sink):
    """A trajectory store written chunk by chunk (a sink with ``axis == "vertices"``).

    Chunk ``(j, k)`` is frames ``j Cf .. min((j + 1) Cf, F) - 1`` of vertices
    ``k C .. min((k + 1) C, V) - 1``; only whole chunks are ever written, each encoded here and
    written as its file (the bytes zarr would write for it). Two ways in:

    - :meth:`write` (the sink API): every frame of a vertex range. A chunk-aligned range
      (``start`` a multiple of ``C``, ``stop`` a multiple of it or ``V``; one write may span
      several chunks) goes straight to the store, split into its frame chunks. The pieces of an
      unaligned write that cover a vertex chunk partly are gathered in memory, one ``F x C x 3``
      float32 buffer per partly written vertex chunk, and its chunks are written whole once it
      is covered; sequential unaligned writes therefore hold at most about one vertex chunk of
      every frame.
    - :meth:`write_tile`: a block of whole chunks in both directions, written directly; memory
      is what the caller hands in (:func:`write_store` hands one chunk at a time).

    Never writing part of a chunk is what rules out the read-modify-write races of the dask
    ``to_zarr`` pitfall (GUIDE.md section 5), should chunks be written from parallel tasks.
    :meth:`close` refuses (and aborts) unless every chunk was written, by either method.

    Parameters
    ----------
    path : str or path-like
        The store directory (conventionally ``NAME.zarr``).
    n_frames, n_vertices : int
    faces : (T, 3) array_like of integers
        Written at once (T >= 1, indices within ``[0, n_vertices)``).
    chunk_vertices : int
        ``C``, vertices per chunk (capped at ``V``).
    chunk_frames : int, optional
        ``Cf``, frames per chunk (capped at ``F``); None: the rule of
        :func:`store_chunk_frames`. ``Cf == F`` writes a store version 1, ``Cf < F`` version 2.
    source : str
        Recorded in the ``coddyac_store`` attribute.
    overwrite : bool
        Replace an existing store (only a directory that is a trajectory store is replaced).

    Attributes
    ----------
    chunk_vertices, chunk_frames : int
        ``C`` and ``Cf`` after capping.
    version : int
        The store version written (1 or 2).

    Raises
    ------
    OutputExistsError
        ``path`` exists and ``overwrite`` is false, or it is not a trajectory store.
    ValueError
        Bad shape, faces, ``chunk_vertices`` or ``chunk_frames``.
    """

    axis = "vertices"

    def __init__(self, path, n_frames: int, n_vertices: int, faces, *,
                 chunk_vertices: int = DEFAULT_CHUNK_VERTICES, chunk_frames: int | None = None,
                 source: str = "<memory>", overwrite: bool = False) -> None:
        import zarr

        super().__init__(path, n_frames, n_vertices)
        self.faces = check_faces(faces, self.n_vertices)
        c = int(chunk_vertices)
        if c <= 0:
            raise ValueError(f"chunk_vertices must be positive, got {chunk_vertices!r}")
        self.chunk_vertices = min(c, self.n_vertices)
        self.chunk_frames = store_chunk_frames(self.n_frames, chunk_frames)
        self.version = 1 if self.chunk_frames == self.n_frames else 2
        self.source = str(source)
        # Vertex chunks gathered by unaligned writes: k -> (F x C buffer, covered vertex spans of
        # each frame chunk j).
        self._pending: dict[int, tuple[np.ndarray, list[list[tuple[int, int]]]]] = {}
        self._stored: set[tuple[int, int]] = set()  # chunks (j, k) written whole
        self._tiled = False  # whether write_tile was used (close then names missing chunks)
        target = Path(self.path)
        if overwrite and os.path.lexists(target) and not is_store(target):
            raise OutputExistsError(
                f"{target}: output exists and is not a trajectory store; not replacing it "
                "(remove it yourself or choose another output)"
            )
        self._staging = Staging(atomic_directory(target, overwrite=overwrite))
        try:
            root = str(self._staging.target)
            self._group = zarr.open_group(root, mode="w", zarr_format=3)
            self._group.attrs[STORE_ATTRIBUTE] = self.store_header(complete=False)
            # write_empty_chunks: zarr skips chunks equal to the fill value by default, which
            # would make an all-zero chunk look missing to the reader's completeness check.
            config = {"write_empty_chunks": True}
            self._vertices = self._group.create_array(
                "vertices", shape=(self.n_frames, self.n_vertices, 3), dtype="float32",
                chunks=(self.chunk_frames, self.chunk_vertices, 3), compressors=store_codecs(),
                filters=None, fill_value=0.0, dimension_names=("frame", "vertex", "axis"),
                config=config,
            )
            t = self.faces.shape[0]
            faces_array = self._group.create_array(
                "faces", shape=(t, 3), dtype="int64", chunks=(min(t, FACE_CHUNK_ROWS), 3),
                compressors=store_codecs(), filters=None, fill_value=0,
                dimension_names=("triangle", "corner"), config=config,
            )
            for a in range(0, t, FACE_CHUNK_ROWS):
                b = min(t, a + FACE_CHUNK_ROWS)
                faces_array[a:b] = self.faces[a:b]
        except BaseException:
            self.abort()
            raise

    @property
    def n_chunks(self) -> tuple[int, int]:
        """Chunks of ``vertices`` along the frames and along the vertices."""
        return -(-self.n_frames // self.chunk_frames), -(-self.n_vertices // self.chunk_vertices)

    def store_header(self, complete: bool) -> dict:
        return store_header(self.n_frames, self.n_vertices, self.faces.shape[0], self.chunk_vertices,
                       self.chunk_frames, self.source, complete)

    def _chunk_bounds(self, k: int) -> tuple[int, int]:
        c = self.chunk_vertices
        return k * c, min(self.n_vertices, (k + 1) * c)

    def _frame_bounds(self, j: int) -> tuple[int, int]:
        cf = self.chunk_frames
        return j * cf, min(self.n_frames, (j + 1) * cf)

    def _store_chunks(self, start: int, stop: int, block: np.ndarray) -> None:
        # Every frame of the whole vertex chunks [start, stop).
        self._store_tile(start, stop, 0, self.n_frames, block)

    def _store_tile(self, start: int, stop: int, first: int, last: int,
                    block: np.ndarray) -> None:
        # The only write of vertices: [first, last) x [start, stop) is always a run of whole
        # chunks. Each chunk is encoded as zarr would (section 1 of docs/format/store.md:
        # little-endian bytes, then zstd; an edge chunk padded with the fill value to the whole
        # chunk shape) and written as its file: zarr 3.1's write takes more than twice the time
        # of the encoding itself (measured: 300 against 730 MB/s).
        from numcodecs import Zstd

        c, cf = self.chunk_vertices, self.chunk_frames
        zstd = Zstd(level=ZSTD_LEVEL, checksum=False)
        for j in range(first // cf, (last - 1) // cf + 1):
            fa, fb = self._frame_bounds(j)
            for k in range(start // c, (stop - 1) // c + 1):
                a, b = self._chunk_bounds(k)
                part = block[fa - first : fb - first, a - start : b - start]
                if b - a < c or fb - fa < cf:  # an edge chunk: stored padded to (Cf, C, 3)
                    padded = np.zeros((cf, c, 3), np.float32)
                    padded[: fb - fa, : b - a] = part
                    part = padded
                path = Path(self._staging.target, "vertices", "c", str(j), str(k), "0")
                path.parent.mkdir(parents=True, exist_ok=True)
                path.write_bytes(zstd.encode(np.ascontiguousarray(part, dtype="<f4")))
                self._stored.add((j, k))

    def write_tile(self, start: int, stop: int, first: int, last: int, block) -> None:
        """Write frames ``first .. last - 1`` of vertices ``start .. stop - 1``: whole chunks.

        Parameters
        ----------
        start, stop : int
            ``0 <= start < stop <= V``, ``start`` a multiple of ``chunk_vertices``, ``stop`` a
            multiple of it or ``V``.
        first, last : int
            ``0 <= first < last <= F``, ``first`` a multiple of ``chunk_frames``, ``last`` a
            multiple of it or ``F``.
        block : (last - first, stop - start, 3) array_like of real numbers
            Converted to float32 (not validated: :func:`write_store` validates what it reads).

        Raises
        ------
        ValueError
            The sink is closed, a range is out of bounds or not aligned to the chunks (the
            message names it), or the block has the wrong shape.
        """
        if self._state != "open":
            raise ValueError(f"{self.path}: sink is {self._state}; no more blocks can be written")
        try:
            a, b, fa, fb = int(start), int(stop), int(first), int(last)
        except (TypeError, ValueError):
            raise ValueError(f"tile ranges must be integers, got {start!r}, {stop!r}, {first!r}, "
                             f"{last!r}") from None
        checks = (("vertices", a, b, self.n_vertices, self.chunk_vertices, "chunk_vertices"),
                  ("frames", fa, fb, self.n_frames, self.chunk_frames, "chunk_frames"))
        for what, lo, hi, n, size, name in checks:
            if not 0 <= lo < hi <= n:
                raise ValueError(f"{self.path}: tile {what} [{lo}, {hi}) is empty or not within "
                                 f"[0, {n}]")
            if lo % size or (hi % size and hi != n):
                raise ValueError(
                    f"{self.path}: tile {what} [{lo}, {hi}) are not whole chunks ({name} {size}: "
                    f"start a multiple of {size}, stop a multiple of {size} or {n})"
                )
        arr = np.asarray(block)
        shape = (fb - fa, b - a, 3)
        if arr.shape != shape or arr.dtype.kind not in "fiu":
            raise ValueError(
                f"{self.path}: block for frames [{fa}, {fb}) of vertices [{a}, {b}) must be a "
                f"real array of shape {shape}, got shape {arr.shape} and dtype {arr.dtype}"
            )
        arr = np.ascontiguousarray(arr, dtype=np.float32)
        self._tiled = True
        self._store_tile(a, b, fa, fb, arr)
        c, cf = self.chunk_vertices, self.chunk_frames
        for k in [k for k in self._pending if a <= k * c < b]:
            # A vertex chunk being gathered: the tile is the newest content of its frames.
            buffer, spans = self._pending[k]
            c0, c1 = self._chunk_bounds(k)
            buffer[fa:fb] = arr[:, c0 - a : c1 - a]
            for j in range(fa // cf, (fb - 1) // cf + 1):
                spans[j] = [(0, c1 - c0)]
            self._flush_if_covered(k)

    def _flush_if_covered(self, k: int) -> None:
        buffer, spans = self._pending[k]
        c0, c1 = self._chunk_bounds(k)
        if all(first_gap(s, c1 - c0) is None for s in spans):
            del self._pending[k]
            self._store_chunks(c0, c1, buffer)

    def _write(self, start: int, stop: int, block: np.ndarray) -> None:
        c = self.chunk_vertices
        first, last = start // c, (stop - 1) // c
        head = first if start % c else None  # chunks the range covers only partly
        tail = last if stop % c and stop != self.n_vertices else None
        whole_a = start if head is None else (first + 1) * c
        whole_b = stop if tail is None else last * c
        if whole_a < whole_b:
            for k in range(whole_a // c, (whole_b - 1) // c + 1):
                self._pending.pop(k, None)  # a whole rewrite supersedes a partial one
            self._store_chunks(whole_a, whole_b, block[:, whole_a - start : whole_b - start])
        for k in sorted({head, tail} - {None}):
            c0, c1 = self._chunk_bounds(k)
            a, b = max(start, c0), min(stop, c1)
            if k not in self._pending:
                # Start from what is stored of the chunk (rewriting part of it), frame chunk by
                # frame chunk; a frame chunk never stored must be covered by writes.
                buffer = np.zeros((self.n_frames, c1 - c0, 3), np.float32)
                spans: list[list[tuple[int, int]]] = []
                for j in range(self.n_chunks[0]):
                    if (j, k) in self._stored:
                        fa, fb = self._frame_bounds(j)
                        buffer[fa:fb] = self._vertices[fa:fb, c0:c1, :]
                        spans.append([(0, c1 - c0)])
                    else:
                        spans.append([])
                self._pending[k] = (buffer, spans)
            buffer, spans = self._pending[k]
            buffer[:, a - c0 : b - c0] = block[:, a - start : b - start]
            for s in spans:
                s.append((a - c0, b - c0))
            self._flush_if_covered(k)

    def _missing_chunk(self) -> tuple[int, int] | None:
        n_j, n_k = self.n_chunks
        if len(self._stored) == n_j * n_k:
            return None
        return next((j, k) for j in range(n_j) for k in range(n_k) if (j, k) not in self._stored)

    def close(self) -> None:
        """Finish the store and rename it into place (see :meth:`Sink.close`).

        Raises
        ------
        ValueError
            A chunk was never written: the store is aborted (nothing is left at ``path``) and
            the message names the first missing vertex range (when only :meth:`write` was
            used) or the first missing chunk.
        """
        if self._state == "open":
            missing = self._missing_chunk()
            if missing is None:
                # Every chunk is stored whole: every frame of every vertex was written.
                self._written = [(0, self.n_vertices)]
            elif self._tiled or first_gap(self._written, self.n_vertices) is None:
                self.abort()
                j, k = missing
                (fa, fb), (a, b) = self._frame_bounds(j), self._chunk_bounds(k)
                raise ValueError(
                    f"{self.path}: chunk ({j}, {k}) (frames [{fa}, {fb}) of vertices [{a}, {b}))"
                    " was never written; output discarded"
                )
            # else Sink.close names the vertices never written
        super().close()

    def _finish(self) -> None:
        if self._pending:  # cannot happen once every chunk was written; never mark it complete
            raise RuntimeError(f"{self.path}: chunks {sorted(self._pending)} were not stored")
        # The last write of all: a store is complete only once every chunk is on disk.
        self._group.attrs[STORE_ATTRIBUTE] = self.store_header(complete=True)
        self._staging.commit()

    def _discard(self) -> None:
        self._pending.clear()
        self._staging.discard()


def write_store(path, source, chunk_vertices: int = DEFAULT_CHUNK_VERTICES,
                overwrite: bool = False, chunk_frames: int | None = None) -> Path:
    """Ingest a source into a trajectory store, chunk by chunk.

    The source is read one chunk at a time, frames ``j Cf ..`` of vertices ``k C ..``
    (``source.read_frames``; ``source.read`` when a chunk holds every frame), and each is
    written with :meth:`StoreWriter.write_tile`: memory is one chunk, ``Cf x C x 12`` bytes
    (plus the encoding buffers), whatever ``F`` and ``V``. Frame chunks are the outer loop, so
    a frame-major point cache is read front to back.

    Parameters
    ----------
    path : str or path-like
        The store directory to create (conventionally ``NAME.zarr``).
    source : VertexSource
        Anything with ``n_frames``, ``n_vertices``, ``faces``, ``source`` and
        ``read(start, stop)`` (see :func:`~coddyac_batch.io.dispatch.open_source`), and
        ``read_frames(start, stop, first, last)`` for a store chunked by frames (without it,
        each vertex range is read with every frame and cut into chunks: memory ``F x C x 12``).
    chunk_vertices : int
        ``C``, vertices per chunk (capped at ``V``).
    overwrite : bool
        Replace an existing store.
    chunk_frames : int, optional
        ``Cf``, frames per chunk (capped at ``F``); None: :func:`store_chunk_frames`'s rule
        (256 for more than 1024 frames, else every frame in one chunk). ``Cf == F`` writes a
        store version 1, ``Cf < F`` version 2.

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    InputError
        A chunk has a NaN / infinite coordinate (naming frame and global vertex) or the faces
        are invalid (checked once, before any chunk); nothing is left at ``path``.
    OutputExistsError
        ``path`` exists and ``overwrite`` is false.
    ValueError
        ``chunk_vertices`` or ``chunk_frames`` is not a positive integer.
    """
    name = str(getattr(source, "source", "<source>"))
    n_vertices = int(source.n_vertices)
    faces = validate_faces(source.faces, n_vertices, name)
    c = int(chunk_vertices)
    if c <= 0:
        raise ValueError(f"chunk_vertices must be positive, got {chunk_vertices!r}")
    checked = isinstance(source, VertexSource)  # VertexSource reads are validated already
    with StoreWriter(path, source.n_frames, n_vertices, faces, chunk_vertices=c,
                     chunk_frames=chunk_frames, source=name, overwrite=overwrite) as writer:
        c, cf, f = writer.chunk_vertices, writer.chunk_frames, writer.n_frames
        read_frames = getattr(source, "read_frames", None) if cf < f else None
        if read_frames is None:  # every frame in one chunk, or a source reading only those
            for start in range(0, n_vertices, c):
                stop = min(n_vertices, start + c)
                block = source.read(start, stop)
                if not checked:
                    block = validate_block(block, name, start)
                for first in range(0, f, cf):
                    last = min(f, first + cf)
                    writer.write_tile(start, stop, first, last, block[first:last])
        else:
            for first in range(0, f, cf):
                last = min(f, first + cf)
                for start in range(0, n_vertices, c):
                    stop = min(n_vertices, start + c)
                    block = read_frames(start, stop, first, last)
                    if not checked:
                        block = validate_block(block, name, start, first)
                    writer.write_tile(start, stop, first, last, block)
    return Path(path)
