"""Trajectory PCA: the Gram matrix as a chunked reduction, its eigenbasis, and projection.

A vertex trajectory is the 3F-vector ``(x_0, y_0, z_0, x_1, ...)`` of its positions over the F
frames (frame-major, row ``3 f + c``). The trajectories form the columns of a 3F x V matrix A;
only the 3F x 3F Gram matrix ``A A^T`` is ever held, accumulated over chunks of vertices.
"""

from coddyac_batch.pca.basis import Eigenbasis, eigenbasis
from coddyac_batch.pca.gram import GramPartial, gram_chunk, gram_combine, gram_finalize, trajectories
from coddyac_batch.pca.projection import Projection, project, reconstruct

__all__ = [
    "GramPartial", "gram_chunk", "gram_combine", "gram_finalize", "trajectories",
    "Eigenbasis", "eigenbasis", "Projection", "project", "reconstruct",
]
