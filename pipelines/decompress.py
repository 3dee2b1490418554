"""The decompress job: patches decoded as dask tasks, then the trajectories rebuilt block by block
(frame blocks for frame-major outputs, vertex chunks for trajectory stores) straight into the
output, so only the coefficients and one block are ever in memory."""

from __future__ import annotations

from pathlib import Path

from coddyac_batch import decoder
from coddyac_batch.api import refuse_existing
from coddyac_batch.archive import read_archive
from coddyac_batch.io import open_sink
from coddyac_batch.pca import reconstruct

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
    with dask_map(address, workers, quiet) as map_fn:
        coefficients, faces = decoder.coefficients(contents, map_fn, scaled=True)
    basis, mean = decoder.stored_basis(contents)
    n_vertices = h["vertices"]
    sink = open_sink(output, stop - start, n_vertices, faces, fmt=fmt, overwrite=overwrite)
    try:
        if sink.axis == "frames":
            step = max(1, BLOCK_VALUES // (3 * n_vertices))
            for a in range(start, stop, step):
                b = min(stop, a + step)
                sink.write(a - start, b - start, reconstruct(coefficients, basis[3 * a:3 * b], mean[3 * a:3 * b]))
        else:
            rows = slice(3 * start, 3 * stop)
            step = max(1, BLOCK_VALUES // (3 * (stop - start)))
            for a in range(0, n_vertices, step):
                b = min(n_vertices, a + step)
                sink.write(a, b, reconstruct(coefficients[a:b], basis[rows], mean[rows]))
        sink.close()
    except BaseException:
        sink.abort()
        raise
    return {"path": str(output), "frames": stop - start, "vertices": n_vertices, "triangles": len(faces)}
