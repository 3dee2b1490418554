"""One OBJ or PLY mesh file, read through trimesh (a plain binary PLY of triangles: by numpy).

The reader of :mod:`.frames` (one such file per frame) and the faces mesh of the point caches
(:func:`~.frame_major.load_faces_mesh`) both read meshes this way: with ``process=False,
maintain_order=True`` (and no texture fixing), which keeps every vertex in file order. trimesh's
defaults merge duplicate vertices, drop unreferenced ones and split OBJ vertices at texture
seams, which would break the frame-to-frame vertex correspondence.

A binary PLY holding only a vertex element (scalar properties, x, y and z among them) and a
face element of one index list, every face a triangle, is read by numpy instead: the same
arrays, without trimesh's import (about 0.5 s) and its scene graph. Anything else goes to trimesh.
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
    if fmt == "ply":
        plain = _plain_binary_ply(path)
        if plain is not None:
            return plain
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


#: PLY scalar types and their numpy codes.
_PLY_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
              "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
              "float": "f4", "float32": "f4", "double": "f8", "float64": "f8"}
#: Most header bytes read while looking for ``end_header``.
_PLY_HEADER_LIMIT = 1 << 16


def _plain_binary_ply(path: Path) -> tuple[np.ndarray, np.ndarray] | None:
    """(vertices (V, 3) float64, faces (T, 3) int64) of a plain binary triangle PLY (see the
    module documentation), or None for any other file (trimesh then reads it)."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(_PLY_HEADER_LIMIT)
            end = head.find(b"end_header\n")
            if not head.startswith(b"ply\n") or end < 0:
                return None
            layout = _ply_layout(head[:end].decode("ascii", "replace").splitlines()[1:])
            if layout is None:
                return None
            vertex_dtype, n_vertices, count_type, index_type, n_faces = layout
            fh.seek(end + len(b"end_header\n"))
            vertex_bytes = vertex_dtype.itemsize * n_vertices
            face_dtype = np.dtype([("n", count_type), ("i", index_type, 3)])
            body = fh.read(vertex_bytes + face_dtype.itemsize * n_faces + 1)
    except OSError:
        return None
    if len(body) != vertex_bytes + face_dtype.itemsize * n_faces:
        return None  # truncated, trailing data, or faces that are not all triangles
    records = np.frombuffer(body, dtype=vertex_dtype, count=n_vertices)
    faces = np.frombuffer(body, dtype=face_dtype, count=n_faces, offset=vertex_bytes)
    if not np.all(faces["n"] == 3):
        return None
    vertices = np.stack([records[c].astype(np.float64) for c in "xyz"], axis=1)
    return vertices, faces["i"].astype(np.int64)


def _ply_layout(lines: list[str]):
    """(vertex record dtype, vertex count, face count type, index type, face count) of a binary
    PLY header's lines after ``ply``, or None where it is not the plain layout."""
    order, elements = None, []
    for line in lines:
        words = line.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "format" and len(words) == 3:
            order = {"binary_little_endian": "<", "binary_big_endian": ">"}.get(words[1])
        elif words[0] == "element" and len(words) == 3 and words[2].isdigit():
            elements.append((words[1], int(words[2]), []))
        elif words[0] == "property" and elements:
            elements[-1][2].append(words[1:])
        else:
            return None
    if order is None or [name for name, _, _ in elements] != ["vertex", "face"]:
        return None
    (_, n_vertices, vertex_props), (_, n_faces, face_props) = elements
    if n_vertices == 0 or n_faces == 0 or len(face_props) != 1:
        return None
    fields = []
    for prop in vertex_props:
        if len(prop) != 2 or prop[0] not in _PLY_TYPES:
            return None
        fields.append((prop[1], order + _PLY_TYPES[prop[0]]))
    names = [name for name, _ in fields]
    face = face_props[0]
    if len(set(names)) != len(names) or not {"x", "y", "z"} <= set(names) or len(face) != 4 or face[0] != "list" \
            or face[3] not in ("vertex_indices", "vertex_index") or face[1] not in _PLY_TYPES or \
            face[2] not in _PLY_TYPES or _PLY_TYPES[face[1]][0] not in "iu" or _PLY_TYPES[face[2]][0] not in "iu":
        return None
    return (np.dtype(fields), n_vertices, order + _PLY_TYPES[face[1]], order + _PLY_TYPES[face[2]], n_faces)
