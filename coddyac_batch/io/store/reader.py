"""Reading a trajectory store by vertex and frame ranges, local or through fsspec
(:class:`StoreSource`).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from coddyac_batch.common.validate import one_line, validate_faces
from coddyac_batch.errors import InputError
from coddyac_batch.io.source import VertexSource
from coddyac_batch.io.store.layout import INT_FIELDS, STORE_ATTRIBUTE, STORE_VERSIONS
from coddyac_batch.storage.remote import exists, is_url, storage_call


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
    """A trajectory store as a :class:`~coddyac_batch.io.source.VertexSource`.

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
        f, v, t, c = (_int_field(root, header, key) for key in INT_FIELDS)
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
        state = super().__getstate__()
        state["_vertices"] = None
        return state

    def close(self) -> None:
        self._vertices = None
