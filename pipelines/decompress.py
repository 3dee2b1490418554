"""The decompress job: patches decoded as dask tasks, then the trajectories rebuilt block by block
straight into the output. A trajectory store takes vertex blocks: the patch tasks leave their
coefficients in a scratch beside the output, by block, so only one block is ever in memory.
Frame-major outputs (npz, pc2, mdd, frame files) take blocks of frames, each needing every
vertex: the (V, N) float32 coefficients are held in memory."""

from __future__ import annotations

import contextlib
from pathlib import Path

from coddyac_batch import decoder
from coddyac_batch.api import refuse_existing
from coddyac_batch.archive import read_archive
from coddyac_batch.storage.atomic import scratch_directory
from coddyac_batch.io import open_sink
from coddyac_batch.io.dispatch import sink_kind
from coddyac_batch.pca import reconstruct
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
    n_vertices = h["vertices"]
    basis, mean = decoder.stored_basis(contents)
    rows = slice(3 * start, 3 * stop)
    # Vertex blocks of the output: a trajectory store takes them; frame-major outputs need every
    # vertex's coefficients for each block of frames.
    by_vertex = sink_kind(output, fmt) == "zarr" and h["format_version"] >= 2
    block = max(1, BLOCK_VALUES // (3 * (stop - start)))
    scratch_place = scratch_directory(output) if by_vertex else contextlib.nullcontext()
    with dask_map(address, workers, quiet) as map_fn, scratch_place as tmp:
        if by_vertex:
            # Patch tasks leave their coefficients in a scratch by output block: no process holds
            # the (V, N) coefficients.
            scratch = CoefficientScratch(tmp)
            counts, itemsizes, faces = decoder.decode_to_scratch(contents, map_fn, scratch, block)
        else:
            coefficients, faces = decoder.coefficients(contents, map_fn, scaled=True)
        sink = open_sink(output, stop - start, n_vertices, faces, fmt=fmt, overwrite=overwrite)
        n_faces = len(faces)
        del faces
        try:
            if by_vertex:
                for c, a in enumerate(range(0, n_vertices, block)):
                    chunk = decoder.block_coefficients(contents, scratch, counts, itemsizes, c, block)
                    sink.write(a, a + len(chunk), reconstruct(chunk, basis[rows], mean[rows]))
            elif sink.axis == "frames":
                step = max(1, BLOCK_VALUES // (3 * n_vertices))
                for a in range(start, stop, step):
                    b = min(stop, a + step)
                    sink.write(a - start, b - start, reconstruct(coefficients, basis[3 * a:3 * b], mean[3 * a:3 * b]))
            else:
                for a in range(0, n_vertices, block):
                    b = min(n_vertices, a + block)
                    sink.write(a, b, reconstruct(coefficients[a:b], basis[rows], mean[rows]))
            sink.close()
        except BaseException:
            sink.abort()
            raise
    return {"path": str(output), "frames": stop - start, "vertices": n_vertices, "triangles": n_faces}
