"""The in-memory animation every reader returns and every writer takes."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coddyac_batch.validate import validate_animation

__all__ = ["Animation"]


@dataclass(frozen=True, eq=False, repr=False)
class Animation:
    """An animated triangle mesh: many frames of vertex positions, one shared connectivity.

    Constructing one directly only brings the arrays to the canonical dtypes and layout (float32
    / int64, C-contiguous; no copy when they already are) and checks their shapes and kinds
    (cheap, raises ``ValueError``); use :meth:`from_arrays` to run the full input validation of
    :func:`coddyac_batch.validate.validate_animation` (NaN, index range, ...; raises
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
    """

    vertices: np.ndarray
    faces: np.ndarray
    source: str = "<memory>"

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

    @classmethod
    def from_arrays(cls, vertices, faces, source: str = "<memory>") -> Animation:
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
            See :func:`coddyac_batch.validate.validate_animation`.
        """
        v, f = validate_animation(vertices, faces, source)
        return cls(v, f, str(source))

    def __repr__(self) -> str:
        return (
            f"Animation(frames={self.n_frames}, vertices={self.n_vertices}, "
            f"faces={self.n_faces}, source={self.source!r})"
        )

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

