"""Validation of an input animation before it reaches the codec.

Every reader in :mod:`coddyac_batch.io` ends here, so that one set of checks (and one wording of
the messages) covers every input format.  The checks are vectorised: an animation of 40 000
vertices x 200 frames is validated in a few tens of milliseconds, and the slow path that finds the
first offending frame / vertex / face only runs once a check has already failed.

What is rejected (each with :class:`~coddyac_batch.errors.InputError`, one line, naming the file
and the frame, vertex, face or field at fault):

- ``vertices`` that are not a real-valued ``(frames, vertices, 3)`` array, or have zero frames or
  zero vertices;
- NaN or infinite coordinates (also finite float64 values that overflow float32);
- ``faces`` that are not an integer ``(faces, 3)`` array (non-triangle faces), or that are empty;
- face indices that are negative or not below the vertex count;
- polygon faces (:func:`validate_polygons`) of fewer than 3 corners, or whose sizes do not add
  up to their corner list.

Readers take any finite float32; the encoder refuses, with :func:`check_scale` once its first
pass has seen every coordinate, an animation whose largest magnitude is beyond 2^100 or (but for
all zeros) below 2^-100.

What is deliberately accepted, because the codec handles it: degenerate faces (repeated index),
duplicate faces, unreferenced (isolated) vertices, non-manifold and flipped faces.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from coddyac_batch.errors import InputError

__all__ = [
    "validate_animation",
    "validate_vertices",
    "validate_faces",
    "validate_polygons",
    "validate_compatible_frames",
    "one_line",
    "shape_text",
]

_AXES = "xyz"
#: The coordinate magnitudes the codec takes: the largest coordinate of an animation must lie in
#: [MIN_PEAK_COORDINATE, MAX_COORDINATE] (or every coordinate be zero). The codec is scale
#: invariant (an animation times a power of two codes the same values) from about 2^-120 to
#: 2^120; beyond, steps stored as float32 lose precision or overflow. The bounds leave a margin.
MAX_COORDINATE = 2.0 ** 100
MIN_PEAK_COORDINATE = 2.0 ** -100


def shape_text(shape: tuple[int, ...]) -> str:
    """A shape as an error message prints it: ``(10, 3)``, ``(4,)``."""
    # Plain ints: a shape built from numpy integers would otherwise print as np.int64(10).
    return "(" + ", ".join(str(int(s)) for s in shape) + ("," if len(shape) == 1 else "") + ")"


def one_line(text: str) -> str:
    """``text`` with every run of white space (newlines too) made one space."""
    # Messages are printed on one line by the command line; foreign exception texts may wrap.
    return " ".join(str(text).split())


def validate_vertices(
    vertices,
    source: str,
    *,
    frame_names: Sequence[str] | None = None,
) -> np.ndarray:
    """Check the vertex positions of an animation and return them as float32.

    Parameters
    ----------
    vertices : (F, V, 3) array_like of real numbers
        Vertex positions, frame-major.
    source : str
        Name of the input (a path) used in messages.
    frame_names : sequence of str, optional
        One name per frame (e.g. the frame files of a directory); when given, a message about a
        frame names that frame's file instead of ``source``.

    Returns
    -------
    vertices : (F, V, 3) float32, C-contiguous
        May be the input object itself when it already is float32 and C-contiguous.

    Raises
    ------
    InputError
        Wrong shape or dtype, zero frames or vertices, NaN or infinite coordinates.
    """
    source = str(source)
    try:
        arr = np.asarray(vertices)
    except (TypeError, ValueError) as exc:  # ragged nested lists
        raise InputError(
            f"{source}: field 'vertices' is not a numeric array ({one_line(exc)})"
        ) from None
    if arr.ndim != 3 or arr.shape[2] != 3:
        raise InputError(
            f"{source}: field 'vertices' has shape {shape_text(arr.shape)}, "
            "expected (frames, vertices, 3)"
        )
    if arr.dtype.kind not in "fiu":
        raise InputError(
            f"{source}: field 'vertices' has dtype {arr.dtype}, expected floating point (float32)"
        )
    n_frames, n_vertices = int(arr.shape[0]), int(arr.shape[1])
    if n_frames == 0:
        raise InputError(
            f"{source}: field 'vertices' has shape {shape_text(arr.shape)}: zero frames, "
            "expected at least one"
        )
    if n_vertices == 0:
        raise InputError(
            f"{source}: field 'vertices' has shape {shape_text(arr.shape)}: zero vertices "
            "(empty mesh), expected at least one"
        )
    if frame_names is not None and len(frame_names) != n_frames:
        raise ValueError(
            f"frame_names has {len(frame_names)} entries for vertices of shape {arr.shape}"
        )

    if arr.dtype.kind == "f":
        _check_finite(arr, source, frame_names, what="")
    with np.errstate(over="ignore", invalid="ignore"):  # overflow is reported just below
        out = np.ascontiguousarray(arr, dtype=np.float32)
    if arr.dtype.kind == "f" and arr.dtype.itemsize > 4:
        # A finite float64 beyond float32's range becomes inf here; say so rather than "infinite".
        _check_finite(out, source, frame_names, what="overflows float32: ", original=arr)
    return out


def _check_finite(
    arr: np.ndarray,
    source: str,
    frame_names: Sequence[str] | None,
    *,
    what: str,
    original: np.ndarray | None = None,
) -> None:
    # np.isfinite(...).all() per frame keeps the temporary at one frame's size; the locating
    # argmax only runs on a frame already known to be bad.
    for f in range(arr.shape[0]):
        ok = np.isfinite(arr[f])
        if ok.all():
            continue
        flat = int(np.argmin(ok.ravel()))
        v, c = divmod(flat, 3)
        where = frame_names[f] if frame_names is not None else source
        if original is not None:
            value = float(original[f, v, c])
            raise InputError(
                f"{where}: frame {f}, vertex {v}: coordinate {what}{value!r} (axis {_AXES[c]})"
            )
        value = float(arr[f, v, c])
        kind = "NaN" if np.isnan(value) else f"infinite ({'+' if value > 0 else '-'}inf)"
        raise InputError(f"{where}: frame {f}, vertex {v}: coordinate is {kind} (axis {_AXES[c]})")


def check_scale(peak: float, frame: int, vertex: int, axis: int, source: str) -> None:
    """Refuse an animation whose largest coordinate magnitude the codec cannot take.

    Readers accept any finite float32; the codec needs the largest magnitude within
    [MIN_PEAK_COORDINATE, MAX_COORDINATE], or zero (a mesh collapsed to the origin).

    Parameters
    ----------
    peak : float, the largest coordinate magnitude of the whole animation
    frame, vertex, axis : int, where it is
    source : str, the input's name for the message

    Raises
    ------
    InputError
        Naming the source, the frame, vertex and axis of the largest coordinate, and the bound.
    """
    where = f"{source}: frame {frame}, vertex {vertex}: the largest coordinate is {peak!r} (axis {_AXES[axis]})"
    if peak > MAX_COORDINATE:
        raise InputError(f"{where}, beyond 2^100 (about 1.3e30), the largest magnitude "
                         "the codec takes; rescale the animation")
    if 0 < peak < MIN_PEAK_COORDINATE:
        raise InputError(f"{where}, below 2^-100 (about 7.9e-31), the smallest scale "
                         "the codec takes; rescale the animation")


def validate_faces(faces, n_vertices: int, source: str, first_face: int = 0) -> np.ndarray:
    """Check the triangle list of an animation and return it as int64.

    Parameters
    ----------
    faces : (T, 3) array_like of integers
        Vertex indices of each triangle, 0-based.
    n_vertices : int
        Number of vertices ``V`` of the mesh; every index must lie in ``[0, V)``.
    source : str
        Name of the input (a path) used in messages.
    first_face : int
        The index of ``faces[0]`` in the input, for messages (a block of a larger faces list).

    Returns
    -------
    faces : (T, 3) int64, C-contiguous
        May be the input object itself when it already is int64 and C-contiguous.

    Raises
    ------
    InputError
        Not (T, 3) (non-triangle faces), not an integer dtype, zero faces, index out of range.
    """
    source = str(source)
    try:
        arr = np.asarray(faces)
    except (TypeError, ValueError) as exc:
        raise InputError(
            f"{source}: field 'faces' is not an integer array ({one_line(exc)}); "
            "only triangle faces are supported"
        ) from None
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise InputError(
            f"{source}: field 'faces' has shape {shape_text(arr.shape)}, expected (faces, 3): "
            "only triangle faces are supported"
        )
    if arr.dtype.kind not in "iu":
        raise InputError(
            f"{source}: field 'faces' has dtype {arr.dtype}, expected integer vertex indices"
        )
    if arr.shape[0] == 0:
        raise InputError(
            f"{source}: field 'faces' has shape {shape_text(arr.shape)}: zero faces "
            "(empty mesh), expected at least one triangle"
        )
    # Compare in the input dtype: casting a uint64 index above 2**63 to int64 would wrap.
    too_big = arr >= n_vertices
    negative = arr < 0 if arr.dtype.kind == "i" else None
    bad = too_big if negative is None else (too_big | negative)
    if bad.any():
        t = int(np.argmax(bad.any(axis=1)))
        c = int(np.argmax(bad[t]))
        index = int(arr[t, c])
        if index < 0:
            raise InputError(
                f"{source}: face {first_face + t} refers to vertex {index}: vertex indices must not be negative"
            )
        raise InputError(
            f"{source}: face {first_face + t} refers to vertex {index} but the mesh has {n_vertices} vertices"
        )
    return np.ascontiguousarray(arr, dtype=np.int64)


def validate_polygons(sizes, corners, n_vertices: int, source: str, *, sizes_field: str = "face_sizes",
                      corners_field: str = "faces") -> tuple[np.ndarray, np.ndarray]:
    """Check polygon faces and return them in canonical dtypes.

    Parameters
    ----------
    sizes : (P,) array_like of integers
        Corners of each face, at least 3 each.
    corners : (sum(sizes),) array_like of integers
        The faces' vertex indices, one face after the other, each in its cyclic order.
    n_vertices : int
        Every index must lie in ``[0, n_vertices)``.
    source : str
        Name of the input (a path) used in messages.
    sizes_field, corners_field : str
        What the messages call the two arrays (an ``.npz``'s field names).

    Returns
    -------
    sizes : (P,) int32
    corners : (sum(sizes),) int64, C-contiguous

    Raises
    ------
    InputError
        Not 1-D integer arrays, zero faces, a face of fewer than 3 corners (naming it), sizes not
        adding up to the corners, an index out of range (naming the face).
    """
    source = str(source)
    s, c = np.asarray(sizes), np.asarray(corners)
    for name, arr in ((sizes_field, s), (corners_field, c)):
        if arr.ndim != 1 or arr.dtype.kind not in "iu":
            raise InputError(f"{source}: field '{name}' has shape {shape_text(arr.shape)} and dtype {arr.dtype}, "
                             "expected a 1-D integer array (polygon faces)")
    if s.size == 0:
        raise InputError(f"{source}: field '{sizes_field}' is empty: zero faces (empty mesh)")
    if s.min() < 3:
        p = int(np.argmax(s < 3))
        raise InputError(f"{source}: face {p} has {int(s[p])} corners; a face needs at least 3")
    if int(s.astype(np.int64).sum()) != c.size:
        raise InputError(f"{source}: field '{sizes_field}' adds up to {int(s.astype(np.int64).sum())} corners but "
                         f"field '{corners_field}' holds {c.size}")
    too_big = c >= n_vertices
    bad = too_big | (c < 0) if c.dtype.kind == "i" else too_big
    if bad.any():
        k = int(np.argmax(bad))
        p = int(np.searchsorted(np.cumsum(s.astype(np.int64)), k, side="right"))
        index = int(c[k])
        if index < 0:
            raise InputError(f"{source}: face {p} refers to vertex {index}: vertex indices must not be negative")
        raise InputError(f"{source}: face {p} refers to vertex {index} but the mesh has {n_vertices} vertices")
    return s.astype(np.int32), np.ascontiguousarray(c, dtype=np.int64)


def validate_animation(
    vertices,
    faces,
    source: str,
    *,
    frame_names: Sequence[str] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Check an animation (one connectivity, many frames) and return it in canonical dtypes.

    Parameters
    ----------
    vertices : (F, V, 3) array_like of real numbers
        Vertex positions, frame-major.
    faces : (T, 3) array_like of integers
        Triangles as 0-based vertex indices, shared by every frame.
    source : str
        Name of the input (a path) used in messages.
    frame_names : sequence of str, optional
        One name per frame, used in messages about a frame instead of ``source``.

    Returns
    -------
    vertices : (F, V, 3) float32, C-contiguous
    faces : (T, 3) int64, C-contiguous

    Raises
    ------
    InputError
        One line naming ``source`` and the field, frame, vertex or face at fault. Degenerate,
        duplicate and flipped faces and unreferenced vertices are valid and pass.
    """
    v = validate_vertices(vertices, source, frame_names=frame_names)
    f = validate_faces(faces, v.shape[1], source)
    return v, f


def validate_compatible_frames(
    reference_vertex_count: int,
    reference_faces: np.ndarray,
    vertex_count: int,
    faces: np.ndarray,
    *,
    source: str,
    frame: int,
    reference: str,
) -> None:
    """Check that one frame of a frame sequence has the first frame's vertices and faces.

    An animation stored as one mesh file per frame is only usable when every file has the same
    vertex count and exactly the same triangle list (same order), so that vertex ``i`` of one
    frame is vertex ``i`` of every other.

    Parameters
    ----------
    reference_vertex_count : int
        Vertex count of the first frame.
    reference_faces : (T, 3) int array
        Faces of the first frame.
    vertex_count : int
        Vertex count of the frame being checked.
    faces : (T', 3) int array
        Faces of the frame being checked.
    source : str
        File of the frame being checked (named first in the message).
    frame : int
        Index of that frame in the sequence.
    reference : str
        File of the first frame.

    Raises
    ------
    InputError
        Naming the frame, its file, and how it differs (vertex count, face count, first differing
        face).
    """
    prefix = f"{source}: frame {frame}"
    tail = "all frames must have the same vertices and faces"
    if vertex_count != reference_vertex_count:
        raise InputError(
            f"{prefix} has {vertex_count} vertices but the first frame {reference} has "
            f"{reference_vertex_count}; {tail}"
        )
    faces = np.asarray(faces)
    reference_faces = np.asarray(reference_faces)
    if faces.shape != reference_faces.shape:
        n = faces.shape[0] if faces.ndim >= 1 else 0
        raise InputError(
            f"{prefix} has {n} faces but the first frame {reference} has "
            f"{reference_faces.shape[0]}; {tail}"
        )
    differ = faces != reference_faces
    if differ.any():
        t = int(np.argmax(differ.any(axis=1)))
        got = tuple(int(i) for i in faces[t])
        want = tuple(int(i) for i in reference_faces[t])
        raise InputError(
            f"{prefix}: face {t} is {got} but in the first frame {reference} it is {want}; {tail}"
        )
