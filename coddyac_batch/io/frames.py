"""Animations as a directory of mesh files, one OBJ or PLY file per frame.

Reading goes through trimesh in a way that keeps every vertex in file order (:mod:`.mesh`).
Frames are taken in natural order (``frame_2`` before ``frame_10``); hidden files (``.name``) and
files with other extensions are ignored. Faces of 4 or more corners are kept as they are stored
(:func:`~.mesh.read_mesh_file`): the animation's ``polygons``, cut into triangles for coding
(:func:`~coddyac_batch.io.source.polygon_faces`, which follows the first frame's shape); every frame must have the
same faces.

Writing does not go through trimesh: the writers here (:func:`write_frames`, and
:class:`FramesSink`, which receives frames block by block) emit exactly the given vertices (in
order, unreferenced ones included) and faces (degenerate and duplicate ones included; the
polygons, where the animation has them, each with its corners in its order), OBJ coordinates
with 9 significant digits (enough for every float32 to read back bit-exactly) and PLY as binary
little-endian float32 / int32 (face sizes as uchar, or int when a face has more than 255
corners).
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np

from coddyac_batch.common.validate import (
    one_line,
    validate_compatible_frames,
    validate_faces,
    validate_vertices,
)
from coddyac_batch.errors import InputError, OutputExistsError
from coddyac_batch.io.animation import Animation
from coddyac_batch.io.mesh import FRAME_FORMATS, MeshFile, read_mesh_file
from coddyac_batch.io.sink import Sink, Staging, check_faces, check_polygons
from coddyac_batch.io.source import polygon_faces
from coddyac_batch.storage.atomic import atomic_directory

__all__ = [
    "FRAME_FORMATS",
    "FramesSink",
    "frame_file_names",
    "list_frame_files",
    "natural_sort_key",
    "read_frames",
    "write_frames",
]

_DIGITS = re.compile(r"(\d+)")


def natural_sort_key(name: str) -> tuple:
    """Sort key putting ``frame_2`` before ``frame_10`` (digit runs compare as numbers).

    Ties between names that differ only in zero padding (``f01``/``f1``) or case are broken by the
    name itself, so the order is total and reproducible.
    """
    # re.split with one capture group alternates text, digits, text, ...: slot types always match.
    parts = _DIGITS.split(name)
    key = tuple(int(p) if i % 2 else p.casefold() for i, p in enumerate(parts))
    return key, name


def list_frame_files(directory: str | os.PathLike) -> tuple[list[Path], str]:
    """List the frame files of a directory in natural order.

    Parameters
    ----------
    directory : str or path-like

    Returns
    -------
    files : list of Path
        The ``.obj`` or ``.ply`` files (extension case-insensitive), naturally sorted.
    fmt : str
        ``"obj"`` or ``"ply"``.

    Raises
    ------
    InputError
        Not a directory, unreadable, no frame files, or a mix of OBJ and PLY files.
    """
    source = os.fspath(directory)
    try:
        with os.scandir(source) as it:
            entries = list(it)
    except FileNotFoundError:
        raise InputError(f"{source}: no such directory") from None
    except NotADirectoryError:
        raise InputError(f"{source}: not a directory") from None
    except OSError as exc:
        raise InputError(f"{source}: cannot list: {one_line(exc.strerror or exc)}") from None
    by_fmt: dict[str, list[str]] = {fmt: [] for fmt in FRAME_FORMATS}
    for entry in entries:
        if entry.name.startswith("."):
            continue
        ext = os.path.splitext(entry.name)[1][1:].lower()
        if ext in by_fmt and entry.is_file():
            by_fmt[ext].append(entry.name)
    present = [fmt for fmt in FRAME_FORMATS if by_fmt[fmt]]
    if not present:
        raise InputError(f"{source}: contains no .obj or .ply frame files")
    if len(present) > 1:
        counts = ", ".join(f"{len(by_fmt[fmt])} .{fmt}" for fmt in present)
        raise InputError(f"{source}: mixes frame formats ({counts} files); use one format")
    fmt = present[0]
    names = sorted(by_fmt[fmt], key=natural_sort_key)
    return [Path(source) / n for n in names], fmt


def _store(vertices: np.ndarray, frame: int, values: np.ndarray) -> None:
    # A coordinate beyond float32's range becomes inf here and is reported by validate_vertices.
    with np.errstate(over="ignore", invalid="ignore"):
        vertices[frame] = values


def read_frames(directory: str | os.PathLike) -> Animation:
    """Read an animation stored as one OBJ or PLY file per frame.

    Parameters
    ----------
    directory : str or path-like
        Directory of ``.obj`` or ``.ply`` files (not both), taken in natural order. Files are only
        read, never modified.

    Returns
    -------
    Animation
        ``vertices`` (F, V, 3) float32 in file order (no vertex merged or dropped), ``faces``
        (T, 3) int64 of the first frame, ``source`` the directory; where a face has 4 or more
        corners, ``polygons`` the faces as stored and ``faces`` their triangles.

    Raises
    ------
    InputError
        No frame files, an unreadable file, a file with several meshes, a frame whose vertex
        count or faces differ from the first frame's (naming that frame's file and how it
        differs), or any failure of the checks of :mod:`coddyac_batch.common.validate` (naming the
        frame's file).
    """
    source = os.fspath(directory)
    files, fmt = list_frame_files(source)
    names = [os.fspath(f) for f in files]
    first = read_mesh_file(files[0], fmt)
    n_vertices = first.vertices.shape[0]
    if n_vertices == 0:
        raise InputError(f"{files[0]}: frame 0 has no vertices (empty mesh)")
    vertices = np.empty((len(files), n_vertices, 3), dtype=np.float32)
    _store(vertices, 0, first.vertices)
    if first.polygons is None:
        faces, polygons = validate_faces(first.faces, n_vertices, names[0]), None
    else:
        faces, polygons = polygon_faces(*first.polygons, vertices[0], names[0])
    for i in range(1, len(files)):
        mesh = read_mesh_file(files[i], fmt)
        if polygons is None and mesh.polygons is None:
            validate_compatible_frames(n_vertices, faces, mesh.vertices.shape[0], mesh.faces, source=names[i],
                                       frame=i, reference=names[0])
        else:
            _check_same_polygons(polygons, mesh, n_vertices, source=names[i], frame=i, reference=names[0])
        _store(vertices, i, mesh.vertices)
    vertices = validate_vertices(vertices, source, frame_names=names)
    return Animation(vertices, faces, source, polygons)


def _check_same_polygons(polygons, mesh: MeshFile, n_vertices: int, *, source: str, frame: int,
                         reference: str) -> None:
    """Check that a frame of a sequence whose first or this frame has polygon faces has the
    first frame's vertex count and exactly its faces (InputError naming how they differ)."""
    prefix, tail = f"{source}: frame {frame}", "all frames must have the same vertices and faces"
    if mesh.vertices.shape[0] != n_vertices:
        raise InputError(f"{prefix} has {mesh.vertices.shape[0]} vertices but the first frame {reference} has "
                         f"{n_vertices}; {tail}")
    if (polygons is None) != (mesh.polygons is None):
        kinds = ("polygons", "triangles only") if polygons is None else ("triangles only", "polygons")
        raise InputError(f"{prefix} has {kinds[0]} but the first frame {reference} has {kinds[1]}; {tail}")
    (sizes, corners), (want_sizes, want_corners) = mesh.polygons, polygons
    if len(sizes) != len(want_sizes):
        raise InputError(f"{prefix} has {len(sizes)} faces but the first frame {reference} has "
                         f"{len(want_sizes)}; {tail}")
    same_sizes = sizes == want_sizes
    if same_sizes.all() and np.array_equal(corners, want_corners):
        return
    offsets = np.concatenate([[0], np.cumsum(want_sizes)])
    if same_sizes.all():
        t = int(np.searchsorted(offsets, int(np.argmax(corners != want_corners)), side="right")) - 1
    else:
        t = int(np.argmax(~same_sizes))
    got_offsets = np.concatenate([[0], np.cumsum(sizes)])
    got = tuple(int(i) for i in corners[got_offsets[t]:got_offsets[t + 1]])
    want = tuple(int(i) for i in want_corners[offsets[t]:offsets[t + 1]])
    raise InputError(f"{prefix}: face {t} is {got} but in the first frame {reference} it is {want}; {tail}")


def frame_file_names(n_frames: int, fmt: str) -> list[str]:
    """Names :func:`write_frames` gives: ``frame_00000.obj``, ``frame_00001.obj``, ..."""
    return [f"frame_{i:05d}.{fmt}" for i in range(n_frames)]


def _obj_face_text(faces: np.ndarray, polygons: tuple | None = None) -> str:
    # Same for every frame: built once.
    if polygons is not None:
        sizes, corners = polygons
        one_based = (corners + 1).tolist()
        return "".join("f " + " ".join(["%d"] * int(n)) + "\n" for n in sizes.tolist()) % tuple(one_based)
    one_based = (faces + 1).ravel().tolist()
    return ("f %d %d %d\n" * faces.shape[0]) % tuple(one_based)


def _obj_bytes(vertices: np.ndarray, face_text: str) -> bytes:
    # '%.9g' of the float32 value: 9 significant digits identify every float32, and the decimal is
    # so much closer to it than to the float32 rounding midpoint that reading it as float64 first
    # (as trimesh does) and rounding to float32 still gives the same bits.
    coords = vertices.astype(np.float64).ravel().tolist()
    return (("v %.9g %.9g %.9g\n" * vertices.shape[0]) % tuple(coords) + face_text).encode("ascii")


def _ply_header(n_vertices: int, n_faces: int, count: str = "uchar") -> bytes:
    return (
        "ply\n"
        "format binary_little_endian 1.0\n"
        "comment coddyac-batch frame\n"
        f"element vertex {n_vertices}\n"
        "property float x\nproperty float y\nproperty float z\n"
        f"element face {n_faces}\n"
        f"property list {count} int vertex_indices\n"
        "end_header\n"
    ).encode("ascii")


def _ply_face_bytes(faces: np.ndarray) -> bytes:
    rows = np.empty(faces.shape[0], dtype=[("n", "u1"), ("i", "<i4", (3,))])
    rows["n"] = 3
    rows["i"] = faces
    return rows.tobytes()


def _ply_polygon_bytes(sizes: np.ndarray, corners: np.ndarray, count: np.dtype) -> bytes:
    """Each face's corner count (``count``) then its int32 indices, face after face."""
    sizes = sizes.astype(np.int64)
    offsets = np.concatenate([[0], np.cumsum(sizes)])
    width = count.itemsize
    out = np.empty(len(sizes) * width + 4 * len(corners), dtype=np.uint8)
    starts = np.arange(len(sizes)) * width + 4 * offsets[:-1]  # where each face's count goes
    out[starts[:, None] + np.arange(width)] = sizes.astype(count).view(np.uint8).reshape(-1, width)
    first_index = np.repeat(starts + width - 4 * offsets[:-1], sizes) + 4 * np.arange(len(corners))
    out[first_index[:, None] + np.arange(4)] = corners.astype("<i4").view(np.uint8).reshape(-1, 4)
    return out.tobytes()


_REPLACEABLE = {*FRAME_FORMATS, "mtl"}


def _check_replaceable(directory: Path) -> None:
    # overwrite=True replaces the whole directory: only do that to one that holds nothing but
    # frame files, so that a mistyped output path cannot delete unrelated data.
    if directory.is_symlink() or not directory.is_dir():
        return
    with os.scandir(directory) as entries:
        for entry in entries:
            ext = os.path.splitext(entry.name)[1][1:].lower()
            if not (entry.is_file(follow_symlinks=False) and ext in _REPLACEABLE):
                raise OutputExistsError(
                    f"{directory}: output exists and holds {entry.name!r}, which is not a frame "
                    "file; not replacing it (remove it yourself or choose another output)"
                )


class _FrameFileWriter:
    """Writes frame files one at a time, all with the same connectivity.

    Shared by :func:`write_frames` and :class:`FramesSink` (which receives frames block by
    block): the face text / PLY header and face records are built once, each :meth:`write`
    emits one complete, fsynced file.

    Parameters
    ----------
    fmt : {"obj", "ply"}
    faces : (T, 3) int64
    n_vertices : int
    polygons : None, or (sizes, corners), written instead of ``faces``

    Raises
    ------
    ValueError
        Unknown ``fmt``, or a PLY mesh whose vertex indices do not fit int32.
    """

    def __init__(self, fmt: str, faces: np.ndarray, n_vertices: int, polygons: tuple | None = None) -> None:
        fmt = str(fmt).lower()
        if fmt not in FRAME_FORMATS:
            raise ValueError(f"unknown frame format {fmt!r}, expected one of {FRAME_FORMATS}")
        self.fmt = fmt
        self.n_vertices = int(n_vertices)
        if fmt == "obj":
            self._face_text = _obj_face_text(faces, polygons)
        else:
            if self.n_vertices > np.iinfo(np.int32).max:
                raise ValueError(
                    f"PLY frames store int32 indices; {self.n_vertices} vertices do not fit"
                )
            if polygons is None:
                self._header = _ply_header(self.n_vertices, int(faces.shape[0]))
                self._face_bytes = _ply_face_bytes(faces)
            else:
                sizes, corners = polygons
                # uchar, the usual count type, holds faces of up to 255 corners.
                count = ("uchar", np.dtype("u1")) if sizes.max() <= 255 else ("int", np.dtype("<i4"))
                self._header = _ply_header(self.n_vertices, len(sizes), count[0])
                self._face_bytes = _ply_polygon_bytes(sizes, corners, count[1])

    def write(self, path: Path, frame: np.ndarray) -> None:
        """Write one frame, ``frame`` (V, 3) float32, as the file ``path``."""
        with open(path, "wb") as fh:
            if self.fmt == "obj":
                fh.write(_obj_bytes(frame, self._face_text))
            else:
                fh.write(self._header)
                fh.write(np.ascontiguousarray(frame, dtype="<f4").tobytes())
                fh.write(self._face_bytes)
            # The rename publishes the directory; the data must be on disk before it.
            fh.flush()
            os.fsync(fh.fileno())


def write_frames(
    directory: str | os.PathLike,
    animation: Animation,
    fmt: str = "obj",
    *,
    overwrite: bool = False,
) -> list[str]:
    """Write an animation as a directory of OBJ or PLY files, one per frame.

    Files are named ``frame_00000.<fmt>``, ``frame_00001.<fmt>``, ... (more digits past 99999
    frames; :func:`read_frames` sorts them naturally). Vertex order and faces are kept exactly,
    unreferenced vertices and degenerate faces included; float32 coordinates read back
    bit-exactly in both formats. The frames are written into a hidden temporary sibling directory
    that is renamed to ``directory`` at the end, so a failed write never leaves a complete-looking
    output.

    Parameters
    ----------
    directory : str or path-like
        Output directory; missing parents are created.
    animation : Animation
    fmt : {"obj", "ply"}
    overwrite : bool
        Replace an existing ``directory`` (the old one is removed only after the new one is in
        place). A directory holding anything but ``.obj``, ``.ply`` and ``.mtl`` files is never
        replaced.

    Returns
    -------
    names : list of str
        The file names written, in frame order.

    Raises
    ------
    OutputExistsError
        ``directory`` exists and ``overwrite`` is false, or it holds other than frame files.
    ValueError
        Unknown ``fmt``.
    """
    if not isinstance(animation, Animation):
        raise TypeError(f"write_frames needs an Animation, got {type(animation).__name__}")
    writer = _FrameFileWriter(fmt, animation.faces, animation.n_vertices, animation.polygons)
    names = frame_file_names(animation.n_frames, writer.fmt)
    if overwrite:
        _check_replaceable(Path(directory))
    with atomic_directory(directory, overwrite=overwrite) as tmp:
        for name, frame in zip(names, animation.vertices):
            writer.write(tmp / name, frame)
    return names


class FramesSink(Sink):
    """A directory of OBJ or PLY frame files (as :func:`write_frames`).

    Each frame file is written as soon as its frame arrives; the directory is renamed into place
    by :meth:`close`. With ``overwrite``, an existing directory is only replaced when it holds
    nothing but frame files. With ``polygons`` ((sizes, corners), the faces ``faces`` was cut
    from), the files hold those instead of the triangles.
    """

    axis = "frames"

    def __init__(self, path, n_frames, n_vertices, faces, fmt: str = "obj", *,
                 overwrite: bool = False, polygons=None) -> None:
        super().__init__(path, n_frames, n_vertices)
        self.faces = check_faces(faces, self.n_vertices)
        self.polygons = check_polygons(polygons, self.faces, self.n_vertices)
        self._writer = _FrameFileWriter(fmt, self.faces, self.n_vertices, self.polygons)
        self.fmt = self._writer.fmt
        self._names = frame_file_names(self.n_frames, self.fmt)
        if overwrite:
            _check_replaceable(Path(self.path))
        self._staging = Staging(atomic_directory(self.path, overwrite=overwrite))

    def _write(self, start, stop, block) -> None:
        for i in range(start, stop):
            self._writer.write(self._staging.target / self._names[i], block[i - start])

    def _finish(self) -> None:
        self._staging.commit()

    def _discard(self) -> None:
        self._staging.discard()
