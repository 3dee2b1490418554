"""One OBJ or PLY mesh file, read through trimesh.

The reader of :mod:`.frames` (one such file per frame) and the faces mesh of the point caches
(:func:`~.frame_major.load_faces_mesh`) both read meshes this way: with ``process=False,
maintain_order=True`` (and no texture fixing), which keeps every vertex in file order. trimesh's
defaults merge duplicate vertices, drop unreferenced ones and split OBJ vertices at texture
seams, which would break the frame-to-frame vertex correspondence.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from coddyac_batch.errors import InputError
from coddyac_batch.validate import _one_line

__all__ = ["FRAME_FORMATS", "load_mesh"]

#: Frame file formats, by lower-case extension without the dot.
FRAME_FORMATS = ("obj", "ply")


def load_mesh(path: Path, fmt: str) -> tuple[np.ndarray, np.ndarray]:
    """One mesh file as it is stored, no vertex merged, dropped or reordered.

    Parameters
    ----------
    path : Path
    fmt : {"obj", "ply"}

    Returns
    -------
    vertices : (V, 3) float64
    faces : (T, 3) int64
        Not validated; empty for a file without geometry or holding only points.

    Raises
    ------
    InputError
        Unreadable file, several meshes in it, or a geometry that is not a triangle mesh.
    """
    import trimesh  # deferred: importing trimesh costs ~0.5 s and most commands never need it

    kwargs = {"process": False, "maintain_order": True}
    if fmt == "ply":
        kwargs["fix_texture"] = False  # would split vertices along texture seams
    try:
        scene = trimesh.load_scene(os.fspath(path), file_type=fmt, **kwargs)
    except Exception as exc:  # noqa: BLE001 - trimesh raises anything from its parsers
        raise InputError(
            f"{path}: cannot read {fmt.upper()} frame: {type(exc).__name__}: {_one_line(exc)}"
        ) from None
    geometries = list(scene.geometry.values())
    if not geometries:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
    if len(geometries) > 1:
        raise InputError(
            f"{path}: holds {len(geometries)} separate meshes (OBJ objects, groups or materials); "
            "expected one mesh per frame file"
        )
    (geometry,) = geometries
    if isinstance(geometry, trimesh.Trimesh):
        return np.asarray(geometry.vertices), np.asarray(geometry.faces, dtype=np.int64)
    if isinstance(geometry, trimesh.PointCloud):
        return np.asarray(geometry.vertices), np.zeros((0, 3), dtype=np.int64)
    raise InputError(f"{path}: holds a {type(geometry).__name__}, not a triangle mesh")
