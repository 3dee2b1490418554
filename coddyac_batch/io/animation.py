"""The in-memory animation every reader returns and every writer takes."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coddyac_batch.common.validate import validate_animation, validate_polygons

__all__ = ["Animation"]


@dataclass(frozen=True, eq=False, repr=False)
class Animation:
    """An animated triangle mesh: many frames of vertex positions, one shared connectivity.

    Constructing one directly only brings the arrays to the canonical dtypes and layout (float32
    / int64, C-contiguous; no copy when they already are) and checks their shapes and kinds
    (cheap, raises ``ValueError``); use :meth:`from_arrays` to run the full input validation of
    :func:`coddyac_batch.common.validate.validate_animation` (NaN, index range, ...; raises
    ``InputError``).

    Attributes
    ----------
    vertices : (F, V, 3) float32, C-contiguous
        Vertex positions, frame-major; vertex ``i`` is the same point in every frame.
    faces : (T, 3) int64, C-contiguous
        Triangles as 0-based vertex indices. Degenerate and duplicate faces and unreferenced
        vertices are allowed.
    source : str
        Where the animation came from (a path, or ``"<memory>"``), used in messages.
    polygons : None, or (sizes (P,) int32, corners (sum(sizes),) int64)
        The faces as the input gave them, where some have 4 or more corners (None: every face is
        a triangle): each face's corners in its cyclic order, one face after the other. ``faces``
        then holds their triangulation, face 0's ``sizes[0] - 2`` triangles first
        (:func:`coddyac_batch.io.triangulate.triangulate`), which is what is coded; outputs that
        hold polygons write these.
    """

    vertices: np.ndarray
    faces: np.ndarray
    source: str = "<memory>"
    polygons: tuple | None = None

    def __post_init__(self) -> None:
        v = np.asarray(self.vertices)
        if v.ndim != 3 or v.shape[2] != 3 or v.dtype.kind not in "fiu":
            raise ValueError(
                "Animation.vertices must be a (F, V, 3) array of real numbers, got "
                f"shape {v.shape} and dtype {v.dtype}"
            )
        f = np.asarray(self.faces)
        if f.ndim != 2 or f.shape[1] != 3 or f.dtype.kind not in "iu":
            raise ValueError(
                "Animation.faces must be a (T, 3) array of integers, got "
                f"shape {f.shape} and dtype {f.dtype}"
            )
        # frozen=True: the canonical arrays are set through object.__setattr__.
        object.__setattr__(self, "vertices", np.ascontiguousarray(v, dtype=np.float32))
        object.__setattr__(self, "faces", np.ascontiguousarray(f, dtype=np.int64))
        object.__setattr__(self, "source", str(self.source))
        if self.polygons is not None:
            object.__setattr__(self, "polygons", _canonical_polygons(self.polygons, self.faces.shape[0]))

    @classmethod
    def from_arrays(cls, vertices, faces, source: str = "<memory>", polygons=None) -> Animation:
        """Validate arrays and build an animation in canonical dtypes.

        Parameters
        ----------
        vertices : (F, V, 3) array_like of real numbers
        faces : (T, 3) array_like of integers
        source : str
            Name used in error messages.

        Raises
        ------
        InputError
            See :func:`coddyac_batch.common.validate.validate_animation`.
        """
        v, f = validate_animation(vertices, faces, source)
        if polygons is not None:
            polygons = validate_polygons(*polygons, v.shape[1], str(source))
        return cls(v, f, str(source), polygons)

    def __repr__(self) -> str:
        return (
            f"Animation(frames={self.n_frames}, vertices={self.n_vertices}, "
            f"faces={self.n_faces}, source={self.source!r})"
        )

    @property
    def n_polygons(self) -> int | None:
        """Number of polygon faces ``P``, or None when every face is a triangle."""
        return None if self.polygons is None else int(self.polygons[0].shape[0])

    @property
    def n_frames(self) -> int:
        """Number of frames ``F``."""
        return int(self.vertices.shape[0])

    @property
    def n_vertices(self) -> int:
        """Number of vertices ``V`` per frame."""
        return int(self.vertices.shape[1])

    @property
    def n_faces(self) -> int:
        """Number of triangles ``T``."""
        return int(self.faces.shape[0])



def _canonical_polygons(polygons, n_triangles: int) -> tuple[np.ndarray, np.ndarray]:
    """(sizes int32, corners int64) of an animation's polygons, their shapes checked against
    each other and against the triangles they are cut into (ValueError)."""
    try:
        sizes, corners = polygons
    except (TypeError, ValueError):
        raise ValueError("Animation.polygons must be None or a (sizes, corners) pair") from None
    sizes, corners = np.asarray(sizes), np.asarray(corners)
    if sizes.ndim != 1 or corners.ndim != 1 or sizes.dtype.kind not in "iu" or corners.dtype.kind not in "iu":
        raise ValueError("Animation.polygons must be two 1-D integer arrays (sizes, corners)")
    total = int(sizes.astype(np.int64).sum())
    if sizes.size == 0 or sizes.min() < 3 or total != corners.size or total - 2 * sizes.size != n_triangles:
        raise ValueError(f"Animation.polygons: {sizes.size} polygons of {total} corners are not cut into the "
                         f"{n_triangles} triangles of faces")
    return sizes.astype(np.int32), np.ascontiguousarray(corners, dtype=np.int64)
