"""A compressed animation opened for programs: any frame or run of frames on demand, or the whole
sequence as a dask array, without writing a decompressed copy.

Opening decodes every vertex's coefficients once (V x N, the largest cell's N; kept as float64
multiples of their steps up to SCALED_BYTES); a frame is then one product of its three basis rows
with them, the same values ``coddyac decompress --frames`` writes for it and the encoder measured
its error on. An archive of temporal segments (format version 8) decodes a segment's
coefficients when one of its frames is first asked for, keeping the two last used: a seek into a
long sequence decodes only the segments holding the frames asked for."""

from __future__ import annotations

import os

import numpy as np

from coddyac_batch.archive import read_archive
from coddyac_batch.codec import decoder
from coddyac_batch.codec.segments import covering

#: Vertex positions of a request above which its frames are rebuilt on every core.
PARALLEL_VALUES = 1 << 20
#: Largest float64 copy of the coefficients kept (above it, frames scale the integers anew).
SCALED_BYTES = 1 << 30


class OpenArchive:
    """An archive's animation, indexable like a (F, V, 3) float32 array.

    ``a[i]`` is frame i (V, 3); ``a[i:j]`` (any step), ``a[[i, k]]`` and ``a[i:j, ids]`` are what
    numpy would give from the decompressed array. Attributes: ``faces`` (T, 3) int64,
    ``polygons`` (the input's faces where it had faces of 4 or more corners: (sizes (P,) int32,
    corners (sum(sizes),) int64), each from its first corner in its cyclic order; else None),
    ``n_frames``, ``n_vertices``, ``shape``, ``dtype``, ``header`` (the archive's header, with
    its measured error).
    """

    def __init__(self, contents):
        self.header = contents.header
        self.path = contents.path
        self.n_frames, self.n_vertices = self.header["frames"], self.header["vertices"]
        # A segment's coefficients are decoded when a frame of it is first asked for, and the
        # two last used kept (format version 8; one segment before it, decoded here).
        self._segments = decoder.SegmentCoefficients(contents, prepare=_scaled)
        self.faces = self._segments.decode_faces(0)
        self.polygons = decoder.polygons(contents)

    @property
    def shape(self) -> tuple[int, int, int]:
        return self.n_frames, self.n_vertices, 3

    dtype = np.dtype(np.float32)
    ndim = 3

    def __len__(self) -> int:
        return self.n_frames

    def __repr__(self) -> str:
        return (f"OpenArchive({self.path!r}: {self.n_frames} frames of {self.n_vertices} vertices, "
                f"{len(self.faces)} triangles)")

    def frames(self, start: int, stop: int) -> np.ndarray:
        """Frames ``start .. stop - 1`` (stop - start, V, 3) float32, each one product."""
        start, stop = decoder.frame_range(self.n_frames, (start, stop))
        if stop > start:
            # The first segment's streams check the header's counts against the bytes before the
            # output those counts size is allocated (a header may claim 10^9 frames).
            self._segments.decode_first(covering(self._segments.segments, start, stop)[0])
        # A run of frames is rebuilt on every core; one frame is too short to share.
        threads = (os.cpu_count() or 1) if (stop - start) * self.n_vertices >= PARALLEL_VALUES else 1
        out = np.empty((stop - start, self.n_vertices, 3), dtype=np.float32)
        return self._segments.rebuild(start, stop, out, threads)

    def frame(self, i: int) -> np.ndarray:
        """Frame ``i`` (V, 3) float32 (negative counts from the end)."""
        index = range(self.n_frames)[i]  # IndexError past either end, as a list's
        return self.frames(index, index + 1)[0]

    def __getitem__(self, key):
        key, rest = (key[0], key[1:]) if isinstance(key, tuple) and key else (key, ())
        if isinstance(key, tuple) and not key:  # a[()]
            key = slice(None)
        elif key is Ellipsis:  # a[..., k]: the rest indexes the last axes of every frame
            key, rest = slice(None), (Ellipsis, *rest)
        elif isinstance(key, tuple):  # a[(i, j), k]: a sequence of frames, as numpy takes it
            key = list(key)
        if isinstance(key, (int, np.integer)):
            values, lead = self.frame(int(key)), 0
        elif isinstance(key, slice):
            start, stop, step = key.indices(self.n_frames)
            chosen, lead = range(start, stop, step), 1
            if step == 1:
                values = self.frames(start, stop) if chosen else np.zeros((0, self.n_vertices, 3), np.float32)
            else:
                values = self._stack(chosen, (len(chosen),))
        else:
            chosen = np.arange(self.n_frames)[np.asarray(key)]  # numpy's errors for a bad index
            values, lead = self._stack(np.ravel(chosen), np.shape(chosen)), np.ndim(chosen)
        return values[(slice(None),) * lead + rest] if rest else values

    def _stack(self, frames, shape) -> np.ndarray:
        out = np.empty((len(frames), self.n_vertices, 3), dtype=np.float32)
        for k, i in enumerate(frames):
            out[k] = self.frame(int(i))
        return out.reshape(*shape, self.n_vertices, 3)

    def to_dask(self, frames_per_chunk: int | None = None):
        """The animation as a dask array (F, V, 3) float32, chunked by frames (about 64 MB a chunk
        by default); each chunk is one product when computed."""
        import dask.array as da
        from dask.base import tokenize
        if frames_per_chunk is None:
            frames_per_chunk = max(1, (64 << 20) // max(1, 12 * self.n_vertices))
        if frames_per_chunk < 1:
            raise ValueError(f"frames_per_chunk must be at least 1, got {frames_per_chunk}")
        name = "coddyac-" + tokenize(self.path, self.header)
        return da.from_array(self, chunks=(frames_per_chunk, self.n_vertices, 3), name=name, lock=False,
                             asarray=False, fancy=False)


def _scaled(state: decoder.SegmentState) -> decoder.SegmentState:
    """Each frame's product would scale every coefficient again: scale them once (the same
    float64 values the reconstruction computes block by block), up to SCALED_BYTES."""
    quantized = state.coefficients
    if quantized.size * 8 > SCALED_BYTES:
        return state
    scaled = np.empty(quantized.shape)
    for k, step in enumerate(state.steps):
        ids = state.cells == k
        scaled[ids] = quantized[ids] * step
    return decoder.SegmentState(scaled, state.cells, state.bases, None)


def open_archive(archive, storage_options: dict | None = None) -> OpenArchive:
    """Open an archive (a path or an fsspec URL) for random access to its frames.

    >>> anim = open_archive("walk.zarr")          # doctest: +SKIP
    >>> anim.frame(10).shape, anim[20:30].shape   # doctest: +SKIP
    ((15000, 3), (10, 15000, 3))
    """
    return OpenArchive(read_archive(archive, storage_options))
