"""One OBJ or PLY mesh file, read through trimesh (a plain binary PLY of triangles: by numpy).

The reader of :mod:`.frames` (one such file per frame) and the faces mesh of the point caches
(:func:`~.frame_major.load_faces_mesh`) both read meshes this way: with ``process=False,
maintain_order=True`` (and no texture fixing), which keeps every vertex in file order. trimesh's
defaults merge duplicate vertices, drop unreferenced ones and split OBJ vertices at texture
seams, which would break the frame-to-frame vertex correspondence.

A binary PLY holding only a vertex element (scalar properties, x, y and z among them) and a
face element of one index list, every face a triangle, is read by numpy instead: the same
arrays, without trimesh's import (about 0.5 s) and its scene graph. Anything else goes to trimesh.

trimesh cuts faces of 4 or more corners into triangles as it reads them, losing the polygons.
:func:`read_mesh_file` keeps them: an OBJ file with such a face is read here (its ``v`` lines'
first three numbers, its ``f`` lines' vertex references, 1-based or negative, before any ``/``;
groups, objects, materials, texture coordinates and normals are ignored), and so is a PLY file of
the plain layout above, binary or ASCII, whose faces are not all triangles; each face keeps its
corners in the file's order. Any other file reads as :func:`load_mesh` reads it.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from coddyac_batch.common.validate import one_line
from coddyac_batch.errors import InputError
from coddyac_batch.io.faces_file import FacesFile

__all__ = ["FRAME_FORMATS", "MeshFile", "load_mesh", "read_mesh_file", "read_obj_connectivity"]

#: Frame file formats, by lower-case extension without the dot.
FRAME_FORMATS = ("obj", "ply")
#: Bytes of an OBJ file that :func:`read_obj_connectivity` reads at a time.
OBJ_BLOCK_BYTES = 32 << 20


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
            f"{path}: cannot read {fmt.upper()} frame: {type(exc).__name__}: {one_line(exc)}"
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


#: A plain OBJ file of this many bytes or more has its faces spooled to disk as they are read
#: (:class:`~.faces_file.FacesFile`): a point cache of millions of vertices never holds them all.
SPOOL_FACES_BYTES = 256 << 20


def read_obj_connectivity(path: Path, block_bytes: int = OBJ_BLOCK_BYTES,
                          spool_bytes: int | None = None) -> tuple[int, np.ndarray] | None:
    """The vertex count and the triangles of a plain OBJ file, read block by block by a numba
    scan (:mod:`._obj_kernels`) instead of trimesh, or None for any other OBJ file.

    Plain: blank lines, comments, ``v`` lines (only counted), ``s`` lines and ``f`` lines of
    three integer references (1-based, or negative), no ``/``. That is what a connectivity file
    written for a point cache holds; on one of 8.6M vertices trimesh took 4.4 GB and 53 s, this
    scan 0.6 GB and 5 s (BENCHMARKS.md, "Scale"). Anything else (texture coordinates or
    normals, groups, polygons, an index of 0) returns None, and the caller reads the file with
    :func:`read_mesh_file`, whose results on a plain file are these (a test holds them equal).

    A file of ``spool_bytes`` (default :data:`SPOOL_FACES_BYTES`) or more has its faces spooled
    to a temporary file block by block (a :class:`~.faces_file.FacesFile`), not held.

    Returns
    -------
    n_vertices : int
    faces : (T, 3) int64 (or a FacesFile), not validated
    """
    try:
        spool = os.path.getsize(path) >= (SPOOL_FACES_BYTES if spool_bytes is None else spool_bytes)
    except OSError:
        return None
    scanned = _scan_obj_blocks(path, block_bytes)
    if spool:
        counted = []
        faces = FacesFile.spool(_counting(scanned, counted))
        return None if not counted or counted[-1] is None else (counted[-1], faces)
    blocks = list(scanned)
    if not blocks or blocks[-1] is None:
        return None
    n_vertices = blocks.pop()
    if not blocks:
        return n_vertices, np.zeros((0, 3), np.int64)
    return n_vertices, np.concatenate(blocks, dtype=np.int64)


def _counting(scanned, counted: list):
    """The face blocks of a scan, its last item (the vertex count, or None) kept in ``counted``."""
    for item in scanned:
        if item is None or isinstance(item, int):
            counted.append(item)
            return
        yield item


def _scan_obj_blocks(path: Path, block_bytes: int):
    """The faces of every block of a plain OBJ file ((t, 3) int64), then its vertex count, or
    None (and nothing more) for a file that is not plain or cannot be read."""
    from coddyac_batch.io._obj_kernels import ST_OK, scan_obj  # numba: only when a file is read

    n_vertices, carry = 0, b""
    try:
        with open(path, "rb") as fh:
            while True:
                data = fh.read(block_bytes)
                chunk = carry + data
                cut = chunk.rfind(b"\n") + 1 if data else len(chunk)
                whole, carry = chunk[:cut], chunk[cut:]
                if whole:
                    status, faces, n_vertices = scan_obj(np.frombuffer(whole, np.uint8), n_vertices)
                    if status != ST_OK:
                        yield None
                        return
                    yield faces
                if not data:
                    break
    except OSError:
        yield None  # the general reader names the error
        return
    yield int(n_vertices)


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


def _ply_layout(lines: list[str], ascii_body: bool = False):
    """(vertex record dtype, vertex count, face count type, index type, face count) of a binary
    PLY header's lines after ``ply``, or None where it is not the plain layout. With
    ``ascii_body``, an ASCII header of that layout too, whose count and index types are then
    None (the record dtype only names the properties)."""
    order, elements = None, []
    for line in lines:
        words = line.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "format" and len(words) == 3:
            order = {"binary_little_endian": "<", "binary_big_endian": ">",
                     **({"ascii": "ascii"} if ascii_body else {})}.get(words[1])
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
    if order == "ascii":
        return np.dtype([(name, "f8") for name in names]), n_vertices, None, None, n_faces
    return (np.dtype(fields), n_vertices, order + _PLY_TYPES[face[1]], order + _PLY_TYPES[face[2]], n_faces)


@dataclass(frozen=True, eq=False)
class MeshFile:
    """One mesh file's geometry as stored.

    Attributes
    ----------
    vertices : (V, 3) float64
    faces : (T, 3) int64 or None
        The triangles, where every face is one (else None). Not validated.
    polygons : None, or (sizes (P,) int64, corners (sum(sizes),) int64)
        The faces where some have 4 or more corners, each one's corners in the file's order,
        0-based. Not validated.
    """

    vertices: np.ndarray
    faces: np.ndarray | None
    polygons: tuple | None = None


def read_mesh_file(path: Path, fmt: str) -> MeshFile:
    """One mesh file as it is stored, polygons kept (see the module documentation).

    Parameters
    ----------
    path : Path
    fmt : {"obj", "ply"}

    Returns
    -------
    MeshFile
        ``polygons`` where some face has 4 or more corners (and ``faces`` None), else ``faces``
        as :func:`load_mesh` gives them.

    Raises
    ------
    InputError
        As :func:`load_mesh`; for a file read here, a line or face that does not parse (naming
        the line).
    """
    found = _obj_polygons(path) if fmt == "obj" else _ply_polygons(path)
    return found if found is not None else MeshFile(*load_mesh(path, fmt))


def _read_bytes(path: Path, fmt: str) -> bytes:
    try:
        return Path(path).read_bytes()
    except OSError as exc:
        raise InputError(f"{path}: cannot read {fmt.upper()} frame: {one_line(exc.strerror or exc)}") from None


#: An OBJ face line of at least four vertex references.
_OBJ_POLYGON = re.compile(rb"^[ \t]*f(?:[ \t]+[^ \t\r\n#]+){4}", re.MULTILINE)


def _obj_polygons(path: Path) -> MeshFile | None:
    """The polygons of an OBJ file with a face of 4 or more corners, or None (a file of
    triangles, which trimesh reads)."""
    data = _read_bytes(path, "obj")
    if not _OBJ_POLYGON.search(data):
        return None
    coordinates, sizes, corners = [], [], []
    for number, line in enumerate(data.splitlines(), start=1):
        words = line.split(b"#", 1)[0].split()
        if not words:
            continue
        if words[0] == b"v":
            if len(words) < 4:
                raise InputError(f"{path}: line {number}: a vertex needs 3 coordinates")
            coordinates.append(words[1:4])
        elif words[0] == b"f":
            if len(words) < 4:
                raise InputError(f"{path}: line {number}: face {len(sizes)} has {len(words) - 1} corners; a face "
                                 "needs at least 3")
            try:
                refs = [int(word.split(b"/", 1)[0]) for word in words[1:]]
            except ValueError:
                raise InputError(f"{path}: line {number}: face {len(sizes)} has a vertex reference that is not "
                                 "an integer") from None
            seen = len(coordinates)
            # 1-based, or negative: counted back from the last vertex read so far.
            indices = [r - 1 if r > 0 else seen + r if r < 0 else -1 for r in refs]
            if min(indices) < 0:
                raise InputError(f"{path}: line {number}: face {len(sizes)} refers to a vertex before the first")
            sizes.append(len(indices))
            corners.extend(indices)
    if all(n == 3 for n in sizes):
        return None  # what looked like a fourth corner was not one
    try:
        vertices = np.array(coordinates, dtype=np.float64).reshape(-1, 3)
    except ValueError:
        raise InputError(f"{path}: a vertex coordinate is not a number") from None
    return MeshFile(vertices, None, (np.array(sizes, dtype=np.int64), np.array(corners, dtype=np.int64)))


def _ply_polygons(path: Path) -> MeshFile | None:
    """The faces of a PLY file of the plain layout (binary or ASCII; an ASCII one of triangles
    only is left to trimesh, as before), or None (trimesh reads it)."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(_PLY_HEADER_LIMIT)
    except OSError:
        return None
    end = head.find(b"end_header\n")
    if not head.startswith(b"ply\n") or end < 0:
        return None
    layout = _ply_layout(head[:end].decode("ascii", "replace").splitlines()[1:], ascii_body=True)
    if layout is None:
        return None
    vertex_dtype, n_vertices, count_type, index_type, n_faces = layout
    data = _read_bytes(path, "ply")[end + len(b"end_header\n"):]
    if count_type is None:
        return _ascii_ply_polygons(path, data, layout)
    vertex_bytes = vertex_dtype.itemsize * n_vertices
    faces = _binary_face_lists(data[vertex_bytes:], n_faces, np.dtype(count_type), np.dtype(index_type)) \
        if len(data) >= vertex_bytes else None
    if faces is None:
        return None  # truncated, or trailing data: trimesh decides
    records = np.frombuffer(data, dtype=vertex_dtype, count=n_vertices)
    vertices = np.stack([records[c].astype(np.float64) for c in "xyz"], axis=1)
    sizes, corners = faces
    if np.all(sizes == 3):
        return MeshFile(vertices, corners.reshape(-1, 3))
    return MeshFile(vertices, None, (sizes, corners))


def _binary_face_lists(body: bytes, n_faces: int, count_type: np.dtype, index_type: np.dtype):
    """(sizes, corners) int64 of ``n_faces`` binary PLY index lists filling ``body`` exactly, or
    None when they do not."""
    if len(body) < count_type.itemsize:
        return None
    first = int(np.frombuffer(body, dtype=count_type, count=1)[0])
    uniform = np.dtype([("n", count_type), ("i", index_type, max(first, 0))])
    if first >= 0 and len(body) == uniform.itemsize * n_faces:
        rows = np.frombuffer(body, dtype=uniform, count=n_faces)
        if np.all(rows["n"] == first):  # every face of one size: one read
            return np.full(n_faces, first, np.int64), rows["i"].astype(np.int64).reshape(-1)
    sizes = np.empty(n_faces, np.int64)
    starts = np.empty(n_faces, np.int64)
    at = 0
    for k in range(n_faces):
        if at + count_type.itemsize > len(body):
            return None
        n = int(np.frombuffer(body, dtype=count_type, count=1, offset=at)[0])
        if n < 0:
            return None
        sizes[k], starts[k] = n, at + count_type.itemsize
        at += count_type.itemsize + n * index_type.itemsize
    if at != len(body):
        return None
    corners = np.empty(int(sizes.sum()), np.int64)
    offsets = np.concatenate([[0], np.cumsum(sizes)])
    for k in range(n_faces):
        corners[offsets[k]:offsets[k + 1]] = np.frombuffer(body, dtype=index_type, count=sizes[k], offset=starts[k])
    return sizes, corners


def _ascii_ply_polygons(path: Path, data: bytes, layout) -> MeshFile | None:
    """The polygons of an ASCII PLY body of the plain layout (a line per vertex, then a line per
    face: its corner count, then its indices), or None when every face is a triangle."""
    vertex_dtype, n_vertices, _, _, n_faces = layout
    lines = [line for line in data.splitlines() if line.strip()]
    if len(lines) != n_vertices + n_faces:
        raise InputError(f"{path}: {len(lines)} data lines, the header announces {n_vertices} vertices and "
                         f"{n_faces} faces")
    columns = [vertex_dtype.names.index(c) for c in "xyz"]
    try:
        rows = [line.split() for line in lines[:n_vertices]]
        vertices = np.array([[float(row[c]) for c in columns] for row in rows], dtype=np.float64).reshape(-1, 3)
    except (ValueError, IndexError):
        raise InputError(f"{path}: a vertex line does not hold its {len(vertex_dtype.names)} numbers") from None
    sizes, corners = [], []
    for k, line in enumerate(lines[n_vertices:]):
        try:
            numbers = [int(word) for word in line.split()]
        except ValueError:
            raise InputError(f"{path}: face {k} has an index that is not an integer") from None
        if not numbers or numbers[0] != len(numbers) - 1:
            raise InputError(f"{path}: face {k} announces {numbers[0] if numbers else 0} corners but lists "
                             f"{max(len(numbers) - 1, 0)}")
        sizes.append(numbers[0])
        corners.extend(numbers[1:])
    if all(n == 3 for n in sizes):
        return None  # triangles: read as before, by trimesh
    return MeshFile(vertices, None, (np.array(sizes, dtype=np.int64), np.array(corners, dtype=np.int64)))
