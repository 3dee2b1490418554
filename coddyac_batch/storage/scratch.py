"""What the encoder's tasks hand to later tasks through the disk, so that no process holds
something the size of the mesh: the sampled trajectories (pass 1 to pass 2) and the quantized
coefficients (pass 3 to the patch coding).

Trajectories: pass 1 reads every chunk anyway, and writes the few sampled vertices of each as
an array of their own; pass 2 then reads those instead of the whole input again.

Coefficients: each last-pass task writes those of its vertex chunk as a file of its own, its
rows sorted by owning patch (then by vertex id), and returns how many rows each patch got. A
patch task then reads, from every chunk's file, just its own run of rows: together they are its
owned vertices in increasing id. Tasks never write the same file, so they need no coordination.

Every read and write is tried again when the storage fails (:func:`~coddyac_batch.remote.storage_call`):
each writes a whole file or array, so a retry replaces what a failed try left.
"""

from __future__ import annotations

import functools
import os

import numpy as np

from coddyac_batch.storage.remote import filesystem, is_url, storage_call, url_options


class TrajectoryScratch:
    """The sampled trajectories of every vertex chunk, one zarr array each (uncompressed: they are
    read back once, soon). Picklable: a location and options."""

    def __init__(self, root, storage_options: dict | None = None):
        self.root = str(root)
        self.storage_options = url_options(self.root, storage_options)

    def write(self, chunk: int, block: np.ndarray) -> int:
        """Store the (F, k, 3) trajectories of chunk ``chunk``; returns ``chunk`` (the reference
        :meth:`read` takes)."""
        import zarr  # here: a decode, which never samples, need not import it (0.15 s)

        def write():
            arr = zarr.create_array(f"{self.root}/{chunk}", shape=block.shape, dtype=block.dtype,
                                    chunks=tuple(max(s, 1) for s in block.shape), fill_value=0,
                                    compressors=None, filters=None, overwrite=True,
                                    storage_options=self.storage_options)
            if block.size:
                arr[...] = block

        storage_call(write, self.root, f"writing scratch chunk {chunk}")
        return chunk

    def read(self, chunk: int) -> np.ndarray:
        import zarr

        return storage_call(lambda: zarr.open_array(f"{self.root}/{chunk}", mode="r",
                                                    storage_options=self.storage_options)[...],
                            self.root, f"scratch chunk {chunk}")


class CoefficientScratch:
    """Per-chunk coefficient files under ``root`` (a local directory or a URL prefix): raw rows,
    C order, native integers, so that a patch task reads its run of each with one seek and one
    read (a zarr array per chunk would cost an open and a metadata parse per chunk and patch).
    Picklable: a location and options."""

    def __init__(self, root, storage_options: dict | None = None):
        self.root = str(root)
        self.storage_options = url_options(self.root, storage_options)

    def _open(self, chunk: int, mode: str):
        path = f"{self.root}/{chunk}.bin"
        if is_url(self.root):
            fs, inner = filesystem(path, self.storage_options)
            return fs.open(inner, mode)
        if "w" in mode:
            os.makedirs(self.root, exist_ok=True)
        return open(path, mode)

    def _write_file(self, chunk: int, data: bytes) -> None:
        with self._open(chunk, "wb") as f:
            f.write(data)

    def _read_span(self, chunk: int, offset: int, length: int) -> bytes:
        with self._open(chunk, "rb") as f:
            f.seek(offset)
            return f.read(length)

    def write(self, chunk: int, owner: np.ndarray, quantized: np.ndarray, n_patches: int) -> tuple[np.ndarray, int]:
        """Store the (v, N) coefficients of vertex chunk ``chunk`` (``owner``: patch of each of its
        v vertices); returns the rows each patch got, (n_patches,) int64, and the bytes per value."""
        order = np.argsort(owner, kind="stable")
        rows = np.ascontiguousarray(quantized[order])
        storage_call(functools.partial(self._write_file, chunk, rows.tobytes()), self.root,
                     f"writing scratch chunk {chunk}")
        return np.bincount(owner, minlength=n_patches).astype(np.int64), rows.dtype.itemsize

    def read(self, p: int, counts: np.ndarray, itemsizes: np.ndarray, n_cols: int) -> np.ndarray:
        """Patch ``p``'s (rows, n_cols) int64 coefficients in increasing vertex id; ``counts`` is
        (chunks, > p) and ``itemsizes`` (chunks,), what :meth:`write` returned for every chunk."""
        return ScratchRows(self, p, counts[:, :p + 1], itemsizes, n_cols).load()

    def read_runs(self, chunks: np.ndarray, first: np.ndarray, rows: np.ndarray, itemsizes: np.ndarray,
                  n_cols: int) -> np.ndarray:
        """The rows ``first[i] .. first[i] + rows[i] - 1`` of each chunk ``chunks[i]`` (its
        values ``itemsizes[i]`` bytes each), one after the other, as (sum(rows), n_cols) int64."""
        out = np.empty((int(rows.sum()), n_cols), dtype=np.int64)
        at = 0
        for chunk, start, count, size in zip(chunks.tolist(), first.tolist(), rows.tolist(), itemsizes.tolist()):
            span = (start * n_cols * size, count * n_cols * size)
            data = storage_call(functools.partial(self._read_span, chunk, *span), self.root, f"scratch chunk {chunk}")
            out[at:at + count] = np.frombuffer(data, dtype=np.dtype(f"i{size}")).reshape(count, n_cols)
            at += count
        return out


def row_starts(counts: np.ndarray) -> np.ndarray:
    """Where each patch's rows start in each chunk's file, (chunks, patches), from the rows each
    patch got there (what :meth:`CoefficientScratch.write` returned for every chunk)."""
    return np.cumsum(counts, axis=1) - counts


class ScratchRows:
    """One patch's rows in a :class:`CoefficientScratch`, loaded by the task that codes it: for
    each chunk holding some, where they start and how many (so that what a task is sent grows
    with the chunks its patch touches, not with the mesh's chunks times its patches)."""

    def __init__(self, scratch: CoefficientScratch, p: int, counts: np.ndarray, itemsizes: np.ndarray,
                 n_cols: int, starts: np.ndarray | None = None):
        """``counts``: (chunks, > p), ``itemsizes``: (chunks,), what :meth:`CoefficientScratch.write`
        returned for every chunk; ``starts``: their :func:`row_starts`, when already known."""
        starts = row_starts(counts[:, :p + 1]) if starts is None else starts
        self.scratch, self.n_cols = scratch, n_cols
        self.chunks = np.flatnonzero(counts[:, p])
        self.first, self.rows = starts[self.chunks, p], counts[self.chunks, p]
        self.itemsizes = itemsizes[self.chunks]

    def load(self) -> np.ndarray:
        return self.scratch.read_runs(self.chunks, self.first, self.rows, self.itemsizes, self.n_cols)


class BlobScratch:
    """One file of bytes a patch under ``root`` (a local directory or a URL prefix): what one
    task codes for a later one (a standalone patch's mesh part). Picklable."""

    def __init__(self, root, storage_options: dict | None = None):
        self.files = CoefficientScratch(root, storage_options)

    @property
    def root(self) -> str:
        return self.files.root

    def write(self, p: int, data: bytes) -> None:
        storage_call(functools.partial(self.files._write_file, p, data), self.root, f"writing scratch part {p}")

    def read(self, p: int) -> bytes:
        def read():
            with self.files._open(p, "rb") as f:
                return f.read()

        return storage_call(read, self.root, f"scratch part {p}")
