"""Faces kept on disk: a large faces mesh read block by block is spooled to a temporary file
instead of memory (a 16M-vertex mesh has 32M triangles, 0.8 GB of int64), and read back by
blocks by what streams it (the standalone patches of format version 11), or whole by what
needs the whole mesh (``np.asarray``)."""

from __future__ import annotations

import os
import shutil
import tempfile
import weakref

import numpy as np

from coddyac_batch.common.validate import validate_faces

#: Faces read back at a time by :meth:`FacesFile.blocks` when no block size is given.
READ_BLOCK_FACES = 1 << 20


class FacesFile:
    """(T, 3) int64 faces in a raw file of a temporary directory, deleted with the last owner.

    Looks like the array where sources are used: ``shape``, ``len``, ``dtype``, slices of rows and
    ``np.asarray`` (which reads it all). Picklable: a copy shipped to a worker reads the same
    file and never deletes it."""

    dtype = np.dtype(np.int64)
    ndim = 2

    def __init__(self, path: str, n_faces: int, directory: str | None = None):
        self.path, self.n_faces = path, int(n_faces)
        self._cleanup = weakref.finalize(self, shutil.rmtree, directory, True) if directory else None

    @classmethod
    def spool(cls, blocks) -> FacesFile:
        """Write (t, 3) int64 blocks, in order, to a new temporary file."""
        directory = tempfile.mkdtemp(prefix="coddyac-faces-")
        path = os.path.join(directory, "faces.i8")
        n = 0
        try:
            with open(path, "wb") as fh:
                for block in blocks:
                    block = np.ascontiguousarray(block, dtype=np.int64).reshape(-1, 3)
                    fh.write(block.tobytes())
                    n += len(block)
        except BaseException:
            shutil.rmtree(directory, ignore_errors=True)
            raise
        return cls(path, n, directory)

    def __getstate__(self):
        return {"path": self.path, "n_faces": self.n_faces}

    def __setstate__(self, state):
        self.path, self.n_faces, self._cleanup = state["path"], state["n_faces"], None

    @property
    def shape(self) -> tuple[int, int]:
        return (self.n_faces, 3)

    def __len__(self) -> int:
        return self.n_faces

    def read(self, start: int, stop: int) -> np.ndarray:
        """Faces ``start .. stop - 1`` as a (stop - start, 3) int64 array."""
        start, stop = max(0, start), min(self.n_faces, stop)
        if stop <= start:
            return np.zeros((0, 3), np.int64)
        with open(self.path, "rb") as fh:
            fh.seek(24 * start)
            return np.fromfile(fh, dtype=np.int64, count=3 * (stop - start)).reshape(-1, 3)

    def blocks(self, block: int | None = None):
        """(first face, faces) of every block of ``block`` faces (default READ_BLOCK_FACES), in order."""
        block = block or READ_BLOCK_FACES
        for a in range(0, self.n_faces, block):
            yield a, self.read(a, a + block)

    def __getitem__(self, key):
        if isinstance(key, slice) and key.step in (None, 1):
            start, stop, _ = key.indices(self.n_faces)
            return self.read(start, stop)
        return np.asarray(self)[key]

    def __array__(self, dtype=None, copy=None):
        whole = self.read(0, self.n_faces)
        return whole if dtype is None else whole.astype(dtype, copy=False)


def validate_face_blocks(faces: FacesFile, n_vertices: int, source: str) -> FacesFile:
    """:func:`validate_faces` by blocks (the face named in an error is the file's)."""
    if len(faces) == 0:
        validate_faces(np.zeros((0, 3), np.int64), n_vertices, source)
    for a, block in faces.blocks():
        validate_faces(block, n_vertices, source, first_face=a)
    return faces
