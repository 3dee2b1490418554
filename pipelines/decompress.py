"""The decompress job: the archive's pieces decoded as dask tasks, then the trajectories rebuilt
block by block straight into the output, in one loop over the output's blocks, each block written
on a thread while the next is rebuilt. A trajectory store and a point cache (.pc2, .mdd) take
vertex blocks: the tasks leave their coefficients in a scratch beside the output, by block, so
only one block is ever in memory. The other frame-major outputs (npz, frame files) take blocks
of frames, each needing every vertex: the (V, N) quantized coefficients are held in memory."""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

from coddyac_batch import decoder
from coddyac_batch.api import refuse_existing
from coddyac_batch.archive import read_archive
from coddyac_batch.storage.atomic import scratch_directory
from coddyac_batch.io import open_sink
from coddyac_batch.io.base import DEFAULT_CHUNK_VERTICES, WriteBehind
from coddyac_batch.io.dispatch import EITHER_AXIS, sink_kind
from coddyac_batch.storage.scratch import CoefficientScratch

from .scheduler import dask_map

#: Float32 values rebuilt at a time (one block of the output).
BLOCK_VALUES = 2 ** 24


def decompress(archive, output, fmt: str | None = None, overwrite: bool = False,
               frames: tuple[int, int] | None = None, address: str | None = None,
               workers: int | None = None, quiet: bool = True, storage_options: dict | None = None) -> dict:
    """Decompress ``archive`` (a path or an fsspec URL) or frames A..B-1 of it into ``output`` (a
    local path); returns what was written."""
    output = Path(output)
    refuse_existing(output, overwrite)
    contents = read_archive(archive, storage_options)
    h = contents.header
    start, stop = decoder.frame_range(h["frames"], frames)
    bases, steps = decoder.stored_bases(contents), decoder.cell_steps(contents)
    # The products run here, in this process, whatever the scheduler: on its cores.
    threads = workers or os.cpu_count() or 1
    kind = sink_kind(output, fmt)
    by_vertex = kind == "zarr" or kind in EITHER_AXIS
    block = max(1, BLOCK_VALUES // (3 * (stop - start)))
    if kind == "zarr":
        # Whole chunks of the store a block: a chunk split between blocks is copied to be joined.
        block = max(DEFAULT_CHUNK_VERTICES, block - block % DEFAULT_CHUNK_VERTICES)
    scratch_place = scratch_directory(output) if by_vertex else contextlib.nullcontext()
    with dask_map(address, workers, quiet) as map_fn, scratch_place as tmp:
        if by_vertex:
            # Patch tasks leave their coefficients in a scratch by output block: no process holds
            # the (V, N) coefficients.
            scratch = CoefficientScratch(tmp)
            counts, itemsizes, faces = decoder.decode_to_scratch(contents, map_fn, scratch, block)

            def coefficients_of(a, b):
                return decoder.block_coefficients(contents, scratch, counts, itemsizes, a // block, block)
        else:
            coefficients, faces, cells = decoder.coefficients(contents, map_fn)

            def coefficients_of(a, b):
                return coefficients[a:b], cells[a:b]
        sink = open_sink(output, stop - start, h["vertices"], faces, fmt=fmt, overwrite=overwrite,
                         axis="vertices" if kind in EITHER_AXIS else None)
        n_faces = len(faces)
        del faces
        try:
            blocks = list(_output_blocks(sink.axis, h["vertices"], start, stop, block))
            largest = max(3 * (b - a) * (g - f) for (a, b), (f, g) in blocks)
            with WriteBehind(sink, largest) as writer:
                for (a, b), (f, g) in blocks:
                    out = writer.buffer((g - f, b - a, 3))
                    values = decoder.reconstruct_cells(*coefficients_of(a, b), bases, slice(3 * f, 3 * g), steps,
                                                       threads, out)
                    writer.write(*((f - start, g - start) if sink.axis == "frames" else (a, b)), values)
            sink.close()
        except BaseException:
            sink.abort()
            raise
    return {"path": str(output), "frames": stop - start, "vertices": h["vertices"], "triangles": n_faces}


def _output_blocks(axis: str, n_vertices: int, start: int, stop: int, block: int):
    """The output's blocks, as ((first vertex, end), (first frame, end)) in the archive's frames:
    ``block`` vertices of every frame for a sink written by vertices, or every vertex of as many
    frames as BLOCK_VALUES floats hold for one written by frames."""
    if axis == "frames":
        step = max(1, BLOCK_VALUES // (3 * n_vertices))
        for f in range(start, stop, step):
            yield (0, n_vertices), (f, min(stop, f + step))
    else:
        for a in range(0, n_vertices, block):
            yield (a, min(n_vertices, a + block)), (start, stop)
