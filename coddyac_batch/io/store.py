"""The trajectory store: an animation as a zarr v3 group, chunked by vertex ranges.

What ``coddyac ingest`` writes, so that later stages can read any vertex range (every frame of
it) by reading whole chunks. The layout is specified in docs/format/store.md:

- array ``vertices``: float32 (F, V, 3), chunks (F, C, 3), codecs bytes (little-endian) + zstd
  level 3: each chunk holds every frame of C consecutive vertices;
- array ``faces``: int64 (T, 3), chunks (min(T, 2**20), 3), same codecs;
- group attribute ``coddyac_store``: ``{"version": 1, "frames": F, "vertices": V,
  "triangles": T, "chunk_vertices": C, "source": str, "complete": bool}``.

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

from coddyac_batch.errors import InputError, OutputExistsError
from coddyac_batch.storage.atomic import atomic_directory
from coddyac_batch.io.base import (
    DEFAULT_CHUNK_VERTICES,
    Sink,
    Staging,
    VertexSource,
    check_faces,
    first_gap,
    validate_block,
)
from coddyac_batch.storage.remote import exists, is_url, storage_call
from coddyac_batch.validate import _one_line, validate_faces

__all__ = [
    "DEFAULT_CHUNK_VERTICES",
    "STORE_ATTRIBUTE",
    "STORE_VERSION",
    "StoreSource",
    "StoreWriter",
    "write_store",
]

#: Name of the group attribute holding the store header.
STORE_ATTRIBUTE = "coddyac_store"
#: Version of the store layout written here (docs/format/store.md).
STORE_VERSION = 1
#: Rows of ``faces`` per chunk.
FACE_CHUNK_ROWS = 1 << 20
_ZSTD_LEVEL = 3
_INT_FIELDS = ("frames", "vertices", "triangles", "chunk_vertices")


def _codecs():
    from zarr.codecs import ZstdCodec

    return [ZstdCodec(level=_ZSTD_LEVEL, checksum=False)]


def _header(n_frames, n_vertices, n_triangles, chunk_vertices, source, complete) -> dict:
    return {
        "version": STORE_VERSION,
        "frames": int(n_frames),
        "vertices": int(n_vertices),
        "triangles": int(n_triangles),
        "chunk_vertices": int(chunk_vertices),
        "source": str(source),
        "complete": bool(complete),
    }


def _is_store(path: Path) -> bool:
    try:
        doc = json.loads((path / "zarr.json").read_text())
    except (OSError, ValueError):
        return False
    return isinstance(doc, dict) and STORE_ATTRIBUTE in (doc.get("attributes") or {})


class StoreWriter(Sink):
    """A trajectory store written chunk by chunk (a sink with ``axis == "vertices"``).

    Only whole chunks are ever written (chunk k is vertices ``k C .. min((k + 1) C, V) - 1``;
    each encoded here and written as its file, the bytes zarr would write for it):
    a chunk-aligned :meth:`write` (``start`` a multiple of ``C``, ``stop`` a multiple of it or
    ``V``; one write may span several chunks) goes straight to the store, the cheapest way to
    write. The pieces of an unaligned write that cover a chunk partly are gathered in memory,
    one ``F x C x 3`` float32 buffer per partly written chunk, and the chunk is written whole
    once it is covered; sequential unaligned writes therefore hold at most about one chunk.
    Never writing part of a chunk is what rules out the read-modify-write races of the dask
    ``to_zarr`` pitfall (GUIDE.md section 5), should chunks be written from parallel tasks.

    Parameters
    ----------
    path : str or path-like
        The store directory (conventionally ``NAME.zarr``).
    n_frames, n_vertices : int
    faces : (T, 3) array_like of integers
        Written at once (T >= 1, indices within ``[0, n_vertices)``).
    chunk_vertices : int
        ``C``, vertices per chunk.
    source : str
        Recorded in the ``coddyac_store`` attribute.
    overwrite : bool
        Replace an existing store (only a directory that is a trajectory store is replaced).

    Raises
    ------
    OutputExistsError
        ``path`` exists and ``overwrite`` is false, or it is not a trajectory store.
    ValueError
        Bad shape, faces or ``chunk_vertices``.
    """

    axis = "vertices"

    def __init__(self, path, n_frames: int, n_vertices: int, faces, *,
                 chunk_vertices: int = DEFAULT_CHUNK_VERTICES, source: str = "<memory>",
                 overwrite: bool = False) -> None:
        import zarr

        super().__init__(path, n_frames, n_vertices)
        self.faces = check_faces(faces, self.n_vertices)
        c = int(chunk_vertices)
        if c <= 0:
            raise ValueError(f"chunk_vertices must be positive, got {chunk_vertices!r}")
        self.chunk_vertices = min(c, self.n_vertices)
        self.source = str(source)
        self._pending: dict[int, tuple[np.ndarray, list[tuple[int, int]]]] = {}
        self._stored: set[int] = set()  # chunks written whole (O(V / C) integers)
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
                chunks=(self.n_frames, self.chunk_vertices, 3), compressors=_codecs(),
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

    def _header(self, complete: bool) -> dict:
        return _header(self.n_frames, self.n_vertices, self.faces.shape[0], self.chunk_vertices,
                       self.source, complete)

    def _chunk_bounds(self, k: int) -> tuple[int, int]:
        c = self.chunk_vertices
        return k * c, min(self.n_vertices, (k + 1) * c)

    def _store_chunks(self, start: int, stop: int, block: np.ndarray) -> None:
        # The only write of vertices: [start, stop) is always a run of whole chunks. Each chunk is
        # encoded as zarr would (section 1 of docs/format/store.md: little-endian bytes, then
        # zstd) and written as its file: zarr 3.1's write takes more than twice the time of the
        # encoding itself (measured: 300 against 730 MB/s).
        from numcodecs import Zstd

        c = self.chunk_vertices
        zstd = Zstd(level=_ZSTD_LEVEL, checksum=False)
        for k in range(start // c, (stop - 1) // c + 1):
            a, b = self._chunk_bounds(k)
            part = block[:, a - start:b - start]
            if b - a < c:  # the last chunk: stored padded to C with the fill value
                part = np.concatenate([part, np.zeros((self.n_frames, c - (b - a), 3), np.float32)], axis=1)
            path = Path(self._staging.target, "vertices", "c", "0", str(k), "0")
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(zstd.encode(np.ascontiguousarray(part, dtype="<f4")))
            self._stored.add(k)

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
                if k in self._stored:  # rewriting part of a stored chunk: start from it
                    self._pending[k] = (np.array(self._vertices[:, c0:c1, :]), [(0, c1 - c0)])
                else:
                    self._pending[k] = (np.zeros((self.n_frames, c1 - c0, 3), np.float32), [])
            buffer, spans = self._pending[k]
            buffer[:, a - c0 : b - c0] = block[:, a - start : b - start]
            spans.append((a - c0, b - c0))
            if first_gap(spans, c1 - c0) is None:
                del self._pending[k]
                self._store_chunks(c0, c1, buffer)

    def _finish(self) -> None:
        if self._pending:  # cannot happen once every vertex was written; never mark it complete
            raise RuntimeError(f"{self.path}: chunks {sorted(self._pending)} were not stored")
        # The last write of all: a store is complete only once every chunk is on disk.
        self._group.attrs[STORE_ATTRIBUTE] = self._header(complete=True)
        self._staging.commit()

    def _discard(self) -> None:
        self._pending.clear()
        self._staging.discard()


def write_store(path, source, chunk_vertices: int = DEFAULT_CHUNK_VERTICES,
                overwrite: bool = False) -> Path:
    """Ingest a source into a trajectory store, chunk by chunk.

    Memory is one chunk, ``F x C x 12`` bytes (plus zarr's encoding buffers), whatever ``V``.

    Parameters
    ----------
    path : str or path-like
        The store directory to create (conventionally ``NAME.zarr``).
    source : VertexSource
        Anything with ``n_frames``, ``n_vertices``, ``faces``, ``source`` and
        ``read(start, stop)`` (see :func:`~coddyac_batch.io.dispatch.open_source`).
    chunk_vertices : int
        ``C``, vertices per chunk (capped at ``V``).
    overwrite : bool
        Replace an existing store.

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
    """
    name = str(getattr(source, "source", "<source>"))
    n_vertices = int(source.n_vertices)
    faces = validate_faces(source.faces, n_vertices, name)
    c = int(chunk_vertices)
    if c <= 0:
        raise ValueError(f"chunk_vertices must be positive, got {chunk_vertices!r}")
    with StoreWriter(path, source.n_frames, n_vertices, faces, chunk_vertices=c, source=name,
                     overwrite=overwrite) as writer:
        c = writer.chunk_vertices
        for start in range(0, n_vertices, c):
            stop = min(n_vertices, start + c)
            block = source.read(start, stop)
            if not isinstance(source, VertexSource):  # VertexSource.read has validated it
                block = validate_block(block, name, start)
            writer.write(start, stop, block)
    return Path(path)


def _unreadable(message: str):
    """What a failed read that is not the storage's failure means: not a valid store."""
    return lambda exc: InputError(f"{message}: {type(exc).__name__}: {_one_line(exc)}")


def _int_field(root: Path, header: dict, key: str) -> int:
    value = header.get(key)
    if not isinstance(value, int) or isinstance(value, bool) or value < 1:
        raise InputError(
            f"{root}: attribute '{STORE_ATTRIBUTE}.{key}' is {value!r}, expected a positive integer"
        )
    return value


class StoreSource(VertexSource):
    """A trajectory store as a :class:`~.base.VertexSource`.

    Opening checks the header attribute (version, ``complete``), the arrays' shapes, dtypes and
    chunking, that every chunk of ``vertices`` is present, and validates the faces.
    :meth:`read` reads only the chunks overlapping the range (``chunk_vertices`` is the store's
    ``C``: aligned reads decode no chunk twice).

    Parameters
    ----------
    path : str or path-like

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
        if version != STORE_VERSION or isinstance(version, bool):
            raise InputError(
                f"{root}: attribute '{STORE_ATTRIBUTE}.version' is {version!r}; this reader knows "
                f"version {STORE_VERSION}"
            )
        if header.get("complete") is not True:
            raise InputError(
                f"{root}: store is incomplete (attribute '{STORE_ATTRIBUTE}.complete' is not "
                "true): its writing was interrupted; ingest the input again"
            )
        f, v, t, c = (_int_field(root, header, key) for key in _INT_FIELDS)
        if not isinstance(header.get("source"), str):
            raise InputError(f"{root}: attribute '{STORE_ATTRIBUTE}.source' is not a string")
        self.n_frames, self.n_vertices, self.chunk_vertices = f, v, c
        self.stored_source = header["source"]

        vertices = self._member(group, root, "vertices")
        if vertices.dtype != np.float32 or tuple(vertices.shape) != (f, v, 3):
            raise InputError(
                f"{root}: array 'vertices' is {vertices.dtype} {tuple(vertices.shape)}, the "
                f"header says float32 ({f}, {v}, 3)"
            )
        if tuple(vertices.chunks) != (f, c, 3):
            raise InputError(
                f"{root}: array 'vertices' has chunks {tuple(vertices.chunks)}, the header says "
                f"({f}, {c}, 3)"
            )
        present = storage_call(lambda: vertices.nchunks_initialized, root, "array 'vertices'",
                               _unreadable(f"{root}: array 'vertices' cannot be listed"))
        expected = vertices.nchunks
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
        where = f"array 'vertices' at vertices {start}..{stop - 1}"
        # A corrupt chunk can raise anything: all of it but a storage failure means a bad store.
        block = storage_call(lambda: self._array()[:, start:stop, :], self.source, where,
                             _unreadable(f"{self.source}: array 'vertices' cannot be read at "
                                         f"vertices {start}..{stop - 1}"))
        return np.ascontiguousarray(block, dtype=np.float32)

    def __getstate__(self) -> dict:
        # zarr arrays hold an event-loop-bound store; reopen lazily after unpickling.
        state = dict(self.__dict__)
        state["_vertices"] = None
        return state

    def close(self) -> None:
        self._vertices = None
