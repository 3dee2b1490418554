"""Animations as NumPy ``.npz`` archives: ``vertices`` (F, V, 3) float32, ``faces`` (T, 3) int.

This is the layout of the evaluation data (``../shared/data/NAME/NAME.npz``: float32 vertices,
int32 faces, 0-based).  Other arrays in the archive are ignored; object (pickled) arrays are never
loaded. An archive is read whole (:func:`read_npz`) and written whole (:func:`write_npz`, and
:class:`NpzSink`, which gathers its blocks in memory first).
"""

from __future__ import annotations

import os
import zipfile
import zlib
from pathlib import Path

import numpy as np

from coddyac_batch.errors import InputError, OutputExistsError
from coddyac_batch.storage.atomic import _prepare, atomic_file
from coddyac_batch.io.animation import Animation
from coddyac_batch.io.base import Sink, check_faces, open_input
from coddyac_batch.validate import _one_line, validate_animation

__all__ = ["NpzSink", "read_npz", "write_npz"]

# Local file header, or the end-of-central-directory record of an empty archive.
_ZIP_MAGICS = (b"PK\x03\x04", b"PK\x05\x06")
_NPY_MAGIC = b"\x93NUMPY"
_FIELDS = ("vertices", "faces")


def read_npz(path: str | os.PathLike) -> Animation:
    """Read an animation from an ``.npz`` archive holding ``vertices`` and ``faces``.

    Parameters
    ----------
    path : str or path-like
        The archive. It is opened read-only and never modified.

    Returns
    -------
    Animation
        ``vertices`` (F, V, 3) float32 (float64 input is rounded to float32), ``faces`` (T, 3)
        int64, ``source`` the path.

    Raises
    ------
    InputError
        Missing or unreadable file, not a zip/npz archive, missing or unreadable ``vertices`` or
        ``faces`` array, or any failure of :func:`coddyac_batch.validate.validate_animation`;
        the one-line message names the file and the field.
    """
    source = os.fspath(path)
    with open_input(source, "an .npz file") as fh:
        head = fh.read(8)
        if head.startswith(_NPY_MAGIC):
            raise InputError(
                f"{source}: is a single .npy array, not an .npz archive with fields "
                "'vertices' and 'faces'"
            )
        if not head.startswith(_ZIP_MAGICS):
            raise InputError(f"{source}: not an .npz (zip) archive")
        fh.seek(0)
        try:
            archive = np.load(fh, allow_pickle=False)
        except (zipfile.BadZipFile, ValueError, OSError, EOFError, zlib.error) as exc:
            raise InputError(f"{source}: not a readable .npz archive: {_one_line(exc)}") from None
        with archive:
            arrays = {}
            for field in _FIELDS:
                if field not in archive.files:
                    held = ", ".join(repr(k) for k in archive.files) or "nothing"
                    raise InputError(
                        f"{source}: field '{field}' is missing (the archive holds {held})"
                    )
                try:
                    arrays[field] = archive[field]
                except Exception as exc:  # noqa: BLE001 - zip, zlib, npy header: all one failure
                    raise InputError(
                        f"{source}: field '{field}' cannot be read: {_one_line(exc)}"
                    ) from None
    vertices, faces = validate_animation(arrays["vertices"], arrays["faces"], source)
    return Animation(vertices, faces, source)


def write_npz(
    path: str | os.PathLike,
    animation: Animation,
    *,
    overwrite: bool = False,
    compress: bool = False,
) -> None:
    """Write an animation to an ``.npz`` archive in the evaluation-data layout.

    ``vertices`` are stored as float32 exactly; ``faces`` as int32 (the data sets' dtype) when the
    vertex count allows it, int64 otherwise. The archive is written under a temporary name in the
    same directory and renamed into place, so ``path`` never holds a partial archive.

    Parameters
    ----------
    path : str or path-like
        Output file, used exactly as given (no ``.npz`` is appended). Missing parent directories
        are created.
    animation : Animation
    overwrite : bool
        Replace an existing ``path``.
    compress : bool
        Deflate the arrays (smaller, slower).

    Raises
    ------
    OutputExistsError
        ``path`` exists and ``overwrite`` is false.
    """
    if not isinstance(animation, Animation):
        raise TypeError(f"write_npz needs an Animation, got {type(animation).__name__}")
    faces = animation.faces
    if animation.n_vertices <= np.iinfo(np.int32).max:
        faces = faces.astype(np.int32)
    save = np.savez_compressed if compress else np.savez
    with atomic_file(path, overwrite=overwrite) as fh:
        save(fh, vertices=animation.vertices, faces=faces)


class NpzSink(Sink):
    """An ``.npz`` output (see :func:`write_npz`), gathered in memory.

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
