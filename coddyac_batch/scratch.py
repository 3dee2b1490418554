"""What the encoder's tasks hand to later tasks through the disk, so that no process holds
something the size of the mesh: the sampled trajectories (pass 1 to pass 2) and the quantized
coefficients (pass 3 to the patch coding).

Trajectories: pass 1 reads every chunk anyway, and writes the few sampled vertices of each as
an array of their own; pass 2 then reads those instead of the whole input again.

Each last-pass task writes the coefficients of its vertex chunk as its own zarr array, its rows
sorted by owning patch (then by vertex id), and returns how many rows each patch got. A patch
task then reads, from every chunk's array, just its own run of rows: together they are its owned
vertices in increasing id. Tasks never write the same array, so they need no coordination; the
arrays are cut into small row chunks so that reading one patch's run reads little else.
"""

from __future__ import annotations

import numpy as np
import zarr
from zarr.codecs import ZstdCodec

from .remote import is_url

#: Rows per stored chunk: a patch's run within one vertex chunk is often only a few hundred rows.
SCRATCH_ROWS = 256


class TrajectoryScratch:
    """The sampled trajectories of every vertex chunk, one zarr array each (uncompressed: they are
    read back once, soon). Picklable: a location and options."""

    def __init__(self, root, storage_options: dict | None = None):
        self.root = str(root)
        self.storage_options = storage_options if is_url(self.root) else None

    def write(self, chunk: int, block: np.ndarray) -> int:
        """Store the (F, k, 3) trajectories of chunk ``chunk``; returns ``chunk`` (the reference
        :meth:`read` takes)."""
        arr = zarr.create_array(f"{self.root}/{chunk}", shape=block.shape, dtype=block.dtype,
                                chunks=tuple(max(s, 1) for s in block.shape), fill_value=0,
                                compressors=None, filters=None, overwrite=True,
                                storage_options=self.storage_options)
        if block.size:
            arr[...] = block
        return chunk

    def read(self, chunk: int) -> np.ndarray:
        arr = zarr.open_array(f"{self.root}/{chunk}", mode="r", storage_options=self.storage_options)
        return arr[...]


class CoefficientScratch:
    """Per-chunk coefficient arrays under ``root`` (a local directory or a URL prefix). Picklable:
    a location and options."""

    def __init__(self, root, storage_options: dict | None = None):
        self.root = str(root)
        self.storage_options = storage_options if is_url(self.root) else None

    def _path(self, chunk: int) -> str:
        return f"{self.root}/{chunk}"

    def write(self, chunk: int, owner: np.ndarray, quantized: np.ndarray, n_patches: int) -> np.ndarray:
        """Store the (v, N) coefficients of vertex chunk ``chunk`` (``owner``: patch of each of its
        v vertices); returns the rows each patch got, (n_patches,) int64."""
        order = np.argsort(owner, kind="stable")
        rows = np.ascontiguousarray(quantized[order])
        arr = zarr.create_array(self._path(chunk), shape=rows.shape, dtype=rows.dtype,
                                chunks=(SCRATCH_ROWS, max(rows.shape[1], 1)), fill_value=0,
                                compressors=[ZstdCodec(level=1)], filters=None, overwrite=True,
                                storage_options=self.storage_options)
        if rows.size:
            arr[...] = rows
        return np.bincount(owner, minlength=n_patches).astype(np.int64)

    def read(self, p: int, counts: np.ndarray, n_cols: int) -> np.ndarray:
        """Patch ``p``'s (rows, n_cols) coefficients in increasing vertex id; ``counts`` is
        (chunks, > p), what :meth:`write` returned for every chunk in order."""
        pieces = []
        for chunk in np.flatnonzero(counts[:, p]):
            start = int(counts[chunk, :p].sum())
            arr = zarr.open_array(self._path(int(chunk)), mode="r", storage_options=self.storage_options)
            pieces.append(arr[start:start + int(counts[chunk, p])])
        if not pieces:
            return np.zeros((0, n_cols), dtype=np.int64)
        return np.concatenate(pieces)


class ScratchRows:
    """One patch's rows in a :class:`CoefficientScratch`, loaded by the task that codes it."""

    def __init__(self, scratch: CoefficientScratch, p: int, counts: np.ndarray, n_cols: int):
        self.scratch, self.p, self.n_cols = scratch, p, n_cols
        self.counts = counts[:, :p + 1]  # the columns the offsets need

    def load(self) -> np.ndarray:
        return self.scratch.read(self.p, self.counts, self.n_cols)
