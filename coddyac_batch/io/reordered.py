"""An animation with its vertices renumbered: what ``coddyac compress --any-order`` codes.

A user who does not need the input's vertex numbering back (Draco's default) saves the bits
that restore it, up to 40% of an archive. The encoder then codes the animation renumbered in the
order its traversal decodes the vertices (:func:`coddyac_batch.connectivity.traversal_numbering`),
whose vertex-order stream costs next to nothing, and the archive says so (format versions 12 to
15, header field ``vertex_order``).

The renumbered frames are spooled once, frame block by frame block, into a temporary point
cache that every later read takes its vertex ranges from, as from any PC2 file: memory stays a
frame block's, and the input is read once more than without the option. The spool is validated
as it is read, so an error names the input's own frame and vertex.
"""

from __future__ import annotations

import os
import shutil
import tempfile

import numpy as np

from coddyac_batch.io.frame_major import FrameMajorSource
from coddyac_batch.io.pc2 import PC2Writer, read_pc2_header
from coddyac_batch.io.source import VertexSource

#: Bytes of one spooled frame block (at least one frame).
SPOOL_BLOCK_BYTES = 64 << 20


class ReorderedSource(FrameMajorSource):
    """``source`` with vertex ``i`` being its vertex ``order[i]``, faces and polygons renumbered
    alike. ``close()`` removes the spool.

    Parameters
    ----------
    source : VertexSource
    order : (V,) int64, a permutation of ``0 .. V - 1``
    scratch : str or None, the directory of the spool (default: the system's temporary one)
    """

    #: The header's ``vertex_order`` for an archive of this source.
    vertex_order = "traversal"

    def __init__(self, source: VertexSource, order: np.ndarray, scratch: str | None = None) -> None:
        order = np.asarray(order, dtype=np.int64)
        n = source.n_vertices
        if order.shape != (n,) or not np.array_equal(np.sort(order), np.arange(n)):
            raise ValueError(f"order must be a permutation of the {n} vertices")
        new_id = np.empty(n, dtype=np.int64)
        new_id[order] = np.arange(n)
        self._spool_dir = tempfile.mkdtemp(prefix="coddyac-any-order-", dir=scratch)
        try:
            path = os.path.join(self._spool_dir, "renumbered.pc2")
            _spool(source, order, path)
            info = read_pc2_header(path)
            super().__init__(info.path, info.n_frames, info.n_points, info.data_offset, "<f4",
                             new_id[np.asarray(source.faces, dtype=np.int64)])
        except BaseException:
            self.close()
            raise
        if source.polygons is not None:
            sizes, corners = source.polygons
            self.polygons = (sizes, new_id[np.asarray(corners, dtype=np.int64)])
        self.source = source.source
        self.metadata = getattr(source, "metadata", None)

    def close(self) -> None:
        shutil.rmtree(self._spool_dir, ignore_errors=True)


def _spool(source: VertexSource, order: np.ndarray, path: str) -> None:
    """The renumbered frames of ``source`` into the PC2 file ``path``, a frame block at a time."""
    n_frames, n = source.n_frames, source.n_vertices
    frames_per_block = max(1, SPOOL_BLOCK_BYTES // max(1, 12 * n))
    with PC2Writer(path, n_frames, n) as sink:
        for first in range(0, n_frames, frames_per_block):
            last = min(n_frames, first + frames_per_block)
            block = source.read_frames(0, n, first, last)
            sink.write(first, last, np.ascontiguousarray(block[:, order]))
