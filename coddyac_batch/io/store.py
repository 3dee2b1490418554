"""The trajectory store: an animation as a zarr v3 group, chunked by vertex and frame ranges.

What ``coddyac ingest`` writes, so that later stages can read any vertex range, and any frame
range of it, by reading whole chunks. The layout is specified in docs/format/store.md:

- array ``vertices``: float32 (F, V, 3), chunks (Cf, C, 3), codecs bytes (little-endian) + zstd
  level 3: chunk (j, k, 0) holds frames ``j Cf ..`` of the C vertices ``k C ..``;
- array ``faces``: int64 (T, 3), chunks (min(T, 2**20), 3), same codecs;
- group attribute ``coddyac_store``: ``{"version": 1 or 2, "frames": F, "vertices": V,
  "triangles": T, "chunk_vertices": C, ("chunk_frames": Cf, version 2 only) "source": str,
  "complete": bool}``.

Store version 1 (frozen) has every frame in one chunk (Cf = F, no ``chunk_frames`` field);
version 2 adds ``chunk_frames`` and is written only when Cf < F, so a store whose frames fit in
one chunk is byte for byte what version 1 wrote. :func:`store_chunk_frames` is the rule that
picks Cf: :data:`DEFAULT_CHUNK_FRAMES` for sequences longer than one temporal segment
(:data:`FRAME_CHUNKS_ABOVE`), else F.

``complete`` is written false when the store is created and set true only after the last chunk
(the last write of all); readers refuse a store without it. On top of that the store is built
under a hidden temporary sibling name and renamed into place when complete, so an interrupted
ingest leaves nothing at the output path, and a killed one only a hidden ``.NAME.*.tmp``
directory that opens as incomplete.

Reads go through :func:`~coddyac_batch.storage.remote.storage_call`: a failure of the storage is retried,
then raised as StorageError, never taken for an invalid store (InputError).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from coddyac_batch.common.validate import one_line, validate_faces
from coddyac_batch.errors import InputError, OutputExistsError
from coddyac_batch.io.base import (
    DEFAULT_CHUNK_VERTICES,
    Sink,
    Staging,
    VertexSource,
    check_faces,
    first_gap,
    validate_block,
)
from coddyac_batch.storage.atomic import atomic_directory
from coddyac_batch.storage.remote import exists, is_url, storage_call

__all__ = [
    "DEFAULT_CHUNK_FRAMES",
    "DEFAULT_CHUNK_VERTICES",
    "STORE_ATTRIBUTE",
    "STORE_VERSION",
    "STORE_VERSIONS",
    "StoreSource",
    "StoreWriter",
    "store_chunk_frames",
    "write_store",
]

#: Name of the group attribute holding the store header.
STORE_ATTRIBUTE = "coddyac_store"
#: The newest store layout (docs/format/store.md): version 2, chunked by frames too. Written
#: only when a chunk holds fewer than every frame; otherwise the writer writes version 1.
STORE_VERSION = 2
#: The store versions the reader reads.
STORE_VERSIONS = (1, 2)
#: A store of more frames than this is chunked by frames too: the codec's default temporal segment
#: length (``codec.segments.DEFAULT_SEGMENT_FRAMES``; a test holds the two equal), so that a long
#: sequence's segments each read few frame chunks.
FRAME_CHUNKS_ABOVE = 1024
#: Frames per chunk of a sequence longer than :data:`FRAME_CHUNKS_ABOVE` (one temporal
#: segment): a segment's read then decodes about ``S / 256 + 1`` frame chunks of its vertices, and
#: a chunk of 8192 vertices is 24 MiB before compression.
DEFAULT_CHUNK_FRAMES = 256
#: Rows of ``faces`` per chunk.
FACE_CHUNK_ROWS = 1 << 20
_ZSTD_LEVEL = 3
_INT_FIELDS = ("frames", "vertices", "triangles", "chunk_vertices")


def store_chunk_frames(n_frames: int, chunk_frames: int | None = None) -> int:
    """Frames per chunk ``Cf`` of a store of ``n_frames`` frames (the rule every writer follows).

    Parameters
    ----------
    n_frames : int
        ``F >= 1``.
    chunk_frames : int, optional
        The frames per chunk asked for (capped at ``F``). None: :data:`DEFAULT_CHUNK_FRAMES`
        when ``F > FRAME_CHUNKS_ABOVE`` (a sequence cut into temporal segments), else ``F``.

    Returns
    -------
    int
        ``1 <= Cf <= F``. ``Cf == F`` means every frame in one chunk: a store version 1;
        ``Cf < F`` a store version 2.

    Raises
    ------
    ValueError
        ``n_frames`` or ``chunk_frames`` is not a positive integer.
    """
    f = _positive("n_frames", n_frames)
    if chunk_frames is None:
        return DEFAULT_CHUNK_FRAMES if f > FRAME_CHUNKS_ABOVE else f
    return min(_positive("chunk_frames", chunk_frames), f)


def _positive(name: str, value) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value <= 0:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


def _codecs():
    from zarr.codecs import ZstdCodec

    return [ZstdCodec(level=_ZSTD_LEVEL, checksum=False)]


def _header(n_frames, n_vertices, n_triangles, chunk_vertices, chunk_frames, source,
            complete) -> dict:
    # Version 1 exactly as it always was (no chunk_frames field) when a chunk holds every frame.
    header = {
        "version": 1 if chunk_frames >= n_frames else 2,
        "frames": int(n_frames),
        "vertices": int(n_vertices),
        "triangles": int(n_triangles),
        "chunk_vertices": int(chunk_vertices),
    }
    if chunk_frames < n_frames:
        header["chunk_frames"] = int(chunk_frames)
    header["source"] = str(source)
    header["complete"] = bool(complete)
    return header


def _is_store(path: Path) -> bool:
    try:
        doc = json.loads((path / "zarr.json").read_text())
    except (OSError, ValueError):
        return False
    return isinstance(doc, dict) and STORE_ATTRIBUTE in (doc.get("attributes") or {})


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
        if overwrite and os.path.lexists(target) and not _is_store(target):
            raise OutputExistsError(
                f"{target}: output exists and is not a trajectory store; not replacing it "
                "(remove it yourself or choose another output)"
            )
        self._staging = Staging(atomic_directory(target, overwrite=overwrite))
        try:
            root = str(self._staging.target)
            self._group = zarr.open_group(root, mode="w", zarr_format=3)
            self._group.attrs[STORE_ATTRIBUTE] = self._header(complete=False)
            # write_empty_chunks: zarr skips chunks equal to the fill value by default, which
            # would make an all-zero chunk look missing to the reader's completeness check.
            config = {"write_empty_chunks": True}
            self._vertices = self._group.create_array(
                "vertices", shape=(self.n_frames, self.n_vertices, 3), dtype="float32",
                chunks=(self.chunk_frames, self.chunk_vertices, 3), compressors=_codecs(),
                filters=None, fill_value=0.0, dimension_names=("frame", "vertex", "axis"),
                config=config,
            )
            t = self.faces.shape[0]
            faces_array = self._group.create_array(
                "faces", shape=(t, 3), dtype="int64", chunks=(min(t, FACE_CHUNK_ROWS), 3),
                compressors=_codecs(), filters=None, fill_value=0,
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

    def _header(self, complete: bool) -> dict:
        return _header(self.n_frames, self.n_vertices, self.faces.shape[0], self.chunk_vertices,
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
        zstd = Zstd(level=_ZSTD_LEVEL, checksum=False)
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
        self._group.attrs[STORE_ATTRIBUTE] = self._header(complete=True)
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


def _unreadable(message: str):
    """What a failed read that is not the storage's failure means: not a valid store."""
    return lambda exc: InputError(f"{message}: {type(exc).__name__}: {one_line(exc)}")


def _int_field(root: Path, header: dict, key: str) -> int:
    value = header.get(key)
    if not isinstance(value, int) or isinstance(value, bool) or value < 1:
        raise InputError(
            f"{root}: attribute '{STORE_ATTRIBUTE}.{key}' is {value!r}, expected a positive integer"
        )
    return value


class StoreSource(VertexSource):
    """A trajectory store as a :class:`~.base.VertexSource`.

    Reads store versions 1 and 2. Opening checks the header attribute (version, ``complete``),
    the arrays' shapes, dtypes and chunking, that every chunk of ``vertices`` is present, and
    validates the faces. :meth:`read` and :meth:`read_frames` read only the chunks overlapping
    the ranges (``chunk_vertices`` and ``chunk_frames`` are the store's ``C`` and ``Cf``:
    aligned reads decode no chunk twice; in a version-1 store a chunk holds every frame).

    Parameters
    ----------
    path : str or path-like

    Attributes
    ----------
    version : int
        The store version, 1 or 2.
    chunk_vertices, chunk_frames : int
        ``C`` and ``Cf`` (``F`` for a version-1 store).
    stored_source : str
        The header's ``source``.

    Raises
    ------
    InputError
        Not a zarr group or not a trajectory store, an unknown version, an incomplete store
        (``complete`` not true: its writing was interrupted), or arrays that disagree with the
        header; one line naming the store and the attribute or array.
    """

    def __init__(self, path, storage_options: dict | None = None) -> None:
        import zarr

        remote = is_url(path)
        root = os.fspath(path) if remote else Path(os.fspath(path))
        self.source = str(root)
        self.storage_options = storage_options if remote else None
        metadata = f"{root}/zarr.json"
        if remote:
            present = exists(metadata, storage_options)
        else:
            present = storage_call((root / "zarr.json").is_file, metadata, "looking it up")
        if not present:
            raise InputError(f"{root}: not a trajectory store (no zarr.json)")

        def open_group():
            group = zarr.open_group(str(root), mode="r", storage_options=self.storage_options)
            return group, group.attrs.get(STORE_ATTRIBUTE)

        # zarr raises many kinds for bad metadata: all of them mean an invalid store.
        group, header = storage_call(open_group, root, "zarr.json",
                                     _unreadable(f"{metadata}: not a readable zarr v3 group"))
        if not isinstance(header, dict):
            raise InputError(
                f"{root}: not a trajectory store (no '{STORE_ATTRIBUTE}' group attribute)"
            )
        version = header.get("version")
        if not isinstance(version, int) or isinstance(version, bool) or version not in STORE_VERSIONS:
            raise InputError(
                f"{root}: attribute '{STORE_ATTRIBUTE}.version' is {version!r}; this reader knows "
                f"versions {', '.join(map(str, STORE_VERSIONS))}"
            )
        if header.get("complete") is not True:
            raise InputError(
                f"{root}: store is incomplete (attribute '{STORE_ATTRIBUTE}.complete' is not "
                "true): its writing was interrupted; ingest the input again"
            )
        f, v, t, c = (_int_field(root, header, key) for key in _INT_FIELDS)
        if not isinstance(header.get("source"), str):
            raise InputError(f"{root}: attribute '{STORE_ATTRIBUTE}.source' is not a string")
        cf = f  # version 1: every frame in one chunk
        if version >= 2:
            cf = _int_field(root, header, "chunk_frames")
            if cf > f:
                raise InputError(
                    f"{root}: attribute '{STORE_ATTRIBUTE}.chunk_frames' is {cf}, more than the "
                    f"{f} frames"
                )
        self.version = version
        self.n_frames, self.n_vertices, self.chunk_vertices, self.chunk_frames = f, v, c, cf
        self.stored_source = header["source"]

        vertices = self._member(group, root, "vertices")
        if vertices.dtype != np.float32 or tuple(vertices.shape) != (f, v, 3):
            raise InputError(
                f"{root}: array 'vertices' is {vertices.dtype} {tuple(vertices.shape)}, the "
                f"header says float32 ({f}, {v}, 3)"
            )
        if tuple(vertices.chunks) != (cf, c, 3):
            raise InputError(
                f"{root}: array 'vertices' has chunks {tuple(vertices.chunks)}, the header says "
                f"({cf}, {c}, 3)"
            )
        present = storage_call(lambda: vertices.nchunks_initialized, root, "array 'vertices'",
                               _unreadable(f"{root}: array 'vertices' cannot be listed"))
        expected = -(-f // cf) * -(-v // c)  # every chunk (j, k): ceil(F / Cf) x ceil(V / C)
        if present != expected:
            raise InputError(
                f"{root}: array 'vertices' has {expected - present} of its {expected} chunks "
                "missing"
            )
        faces = self._member(group, root, "faces")
        if faces.dtype.kind not in "iu" or tuple(faces.shape) != (t, 3):
            raise InputError(
                f"{root}: array 'faces' is {faces.dtype} {tuple(faces.shape)}, the header says "
                f"int64 ({t}, 3)"
            )
        face_data = storage_call(lambda: faces[...], root, "array 'faces'",
                                 _unreadable(f"{root}: array 'faces' cannot be read"))
        self.faces = validate_faces(face_data, v, f"{root}/faces")
        self._vertices = vertices

    @staticmethod
    def _member(group, root: Path, name: str):
        import zarr

        def unreadable(exc):
            if isinstance(exc, KeyError):
                return InputError(f"{root}: array '{name}' is missing")
            return _unreadable(f"{root}/{name}/zarr.json: unreadable array metadata")(exc)

        member = storage_call(lambda: group[name], root, f"array '{name}'", unreadable)
        if not isinstance(member, zarr.Array):
            raise InputError(f"{root}: '{name}' is a group, expected an array")
        return member

    def _array(self):
        if self._vertices is None:
            import zarr

            self._vertices = zarr.open_array(self.source, path="vertices", mode="r",
                                             storage_options=self.storage_options)
        return self._vertices

    def _read(self, start: int, stop: int) -> np.ndarray:
        return self._read_selection(slice(None), start, stop, f"vertices {start}..{stop - 1}")

    def _read_frames(self, start: int, stop: int, first: int, last: int) -> np.ndarray:
        # Only the chunks overlapping both ranges are read and decoded: those of the frame
        # chunks j Cf .. covering [first, last) (in a version-1 store, one chunk of every frame).
        return self._read_selection(slice(first, last), start, stop,
                                    f"vertices {start}..{stop - 1}, frames {first}..{last - 1}")

    def _read_selection(self, frames: slice, start: int, stop: int, what: str) -> np.ndarray:
        """``vertices[frames, start:stop]`` as float32; a failed read's message names ``what``
        (storage failures are retried, then StorageError; anything else is a bad store)."""
        # A corrupt chunk can raise anything: all of it but a storage failure means a bad store.
        block = storage_call(lambda: self._array()[frames, start:stop, :], self.source,
                             f"array 'vertices' at {what}",
                             _unreadable(f"{self.source}: array 'vertices' cannot be read at "
                                         f"{what}"))
        return np.ascontiguousarray(block, dtype=np.float32)

    def __getstate__(self) -> dict:
        # zarr arrays hold an event-loop-bound store; reopen lazily after unpickling.
        state = dict(self.__dict__)
        state["_vertices"] = None
        return state

    def close(self) -> None:
        self._vertices = None
