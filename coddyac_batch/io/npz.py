"""Animations as NumPy ``.npz`` archives: ``vertices`` (F, V, 3) float32, ``faces`` (T, 3) int.

This is the layout of the evaluation data (``../shared/data/NAME/NAME.npz``: float32 vertices,
int32 faces, 0-based).  Other arrays in the archive are ignored; object (pickled) arrays are never
loaded. An archive is read whole (:func:`read_npz`) and written whole (:func:`write_npz`, and
:class:`NpzSink`, which gathers its blocks in memory first).

Polygon faces (any with 4 or more corners): ``faces`` is then flat, every face's vertex
indices one face after the other, each in its cyclic order, and ``face_sizes`` (P,) int says how
many corners each face has (at least 3; they add up to the length of ``faces``). The reader cuts
them into triangles for coding and keeps them as the animation's ``polygons``; the writers write
an animation with polygons this way (int32 arrays), and one of triangles as before. A file whose
``face_sizes`` are all 3 reads as a triangle mesh.
"""

from __future__ import annotations

import os
import zipfile
import zlib
from pathlib import Path

import numpy as np

from coddyac_batch.common.validate import one_line, validate_animation, validate_vertices
from coddyac_batch.errors import InputError, OutputExistsError
from coddyac_batch.io.animation import Animation
from coddyac_batch.io.sink import Sink, check_faces, check_polygons
from coddyac_batch.io.source import open_input, polygon_faces
from coddyac_batch.storage.atomic import atomic_file, prepare_output

__all__ = ["NpzSink", "read_npz", "write_npz"]

# Local file header, or the end-of-central-directory record of an empty archive.
_ZIP_MAGICS = (b"PK\x03\x04", b"PK\x05\x06")
_NPY_MAGIC = b"\x93NUMPY"
_FIELDS = ("vertices", "faces")
#: The optional field of polygon faces: each face's corner count.
_SIZES_FIELD = "face_sizes"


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
        int64, ``source`` the path; with a ``face_sizes`` field (polygon faces), ``faces`` their
        triangles and ``polygons`` the faces as stored (see the module documentation).

    Raises
    ------
    InputError
        Missing or unreadable file, not a zip/npz archive, missing or unreadable ``vertices``,
        ``faces`` or ``face_sizes`` array, or any failure of
        :func:`coddyac_batch.common.validate.validate_animation` (or, for polygons,
        :func:`coddyac_batch.common.validate.validate_polygons`); the one-line message names the file
        and the field.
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
            raise InputError(f"{source}: not a readable .npz archive: {one_line(exc)}") from None
        with archive:
            arrays = {}
            wanted = _FIELDS + ((_SIZES_FIELD,) if _SIZES_FIELD in archive.files else ())
            for field in wanted:
                if field not in archive.files:
                    held = ", ".join(repr(k) for k in archive.files) or "nothing"
                    raise InputError(
                        f"{source}: field '{field}' is missing (the archive holds {held})"
                    )
                try:
                    arrays[field] = archive[field]
                except Exception as exc:  # noqa: BLE001 - zip, zlib, npy header: all one failure
                    raise InputError(
                        f"{source}: field '{field}' cannot be read: {one_line(exc)}"
                    ) from None
    if _SIZES_FIELD not in arrays:
        vertices, faces = validate_animation(arrays["vertices"], arrays["faces"], source)
        return Animation(vertices, faces, source)
    vertices = validate_vertices(arrays["vertices"], source)
    faces, polygons = polygon_faces(arrays[_SIZES_FIELD], arrays["faces"], vertices[0], source)
    return Animation(vertices, faces, source, polygons)


def write_npz(
    path: str | os.PathLike,
    animation: Animation,
    *,
    overwrite: bool = False,
    compress: bool = False,
) -> None:
    """Write an animation to an ``.npz`` archive in the evaluation-data layout.

    ``vertices`` are stored as float32 exactly; ``faces`` as int32 (the data sets' dtype) when the
    vertex count allows it, int64 otherwise: the triangles, or, for an animation with
    ``polygons``, its faces flat beside their ``face_sizes`` (int32; see the module
    documentation). The archive is written under a temporary name in the same directory and
    renamed into place, so ``path`` never holds a partial archive.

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
    faces = animation.faces if animation.polygons is None else animation.polygons[1]
    if animation.n_vertices <= np.iinfo(np.int32).max:
        faces = faces.astype(np.int32)
    sizes = {} if animation.polygons is None else {_SIZES_FIELD: animation.polygons[0].astype(np.int32)}
    save = np.savez_compressed if compress else np.savez
    with atomic_file(path, overwrite=overwrite) as fh:
        save(fh, vertices=animation.vertices, faces=faces, **sizes)


class NpzSink(Sink):
    """An ``.npz`` output (see :func:`write_npz`), gathered in memory.

    ``.npz`` cannot be written by parts, so the whole ``(F, V, 3)`` float32 array is held until
    :meth:`close`: only for outputs that fit in memory. With ``polygons`` ((sizes, corners), the
    faces ``faces`` was cut from), those are written instead of the triangles.
    """

    axis = "frames"

    def __init__(self, path, n_frames, n_vertices, faces, *, overwrite: bool = False, polygons=None) -> None:
        super().__init__(path, n_frames, n_vertices)
        self.faces = check_faces(faces, self.n_vertices)
        self.polygons = check_polygons(polygons, self.faces, self.n_vertices)
        self._overwrite = bool(overwrite)
        prepare_output(Path(self.path), self._overwrite)  # OutputExistsError now, not at the end
        if os.path.isdir(self.path):
            raise OutputExistsError(f"{self.path}: output exists and is a directory, not a file")
        self._vertices = np.zeros((self.n_frames, self.n_vertices, 3), dtype=np.float32)

    def _write(self, start, stop, block) -> None:
        self._vertices[start:stop] = block

    def _finish(self) -> None:
        write_npz(self.path, Animation(self._vertices, self.faces, self.path, self.polygons),
                  overwrite=self._overwrite)
        self._vertices = None

    def _discard(self) -> None:
        self._vertices = None
