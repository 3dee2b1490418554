"""The decompress job: the archive's pieces decoded as dask tasks, then the trajectories rebuilt
block by block straight into the output, in one loop over the output's blocks, each block written
on a thread while the next is rebuilt. A trajectory store and a point cache (.pc2, .mdd) take
vertex blocks: the tasks leave their coefficients in a scratch beside the output, by block, so
only one block is ever in memory. The other frame-major outputs (npz, frame files) take blocks
of frames, each needing every vertex: the (V, N) quantized coefficients are held in memory."""

from __future__ import annotations

import contextlib
import functools
import os
from pathlib import Path

from coddyac_batch.api import refuse_existing
from coddyac_batch.archive import read_archive
from coddyac_batch.codec import decoder
from coddyac_batch.codec.readers import segment_views, segments
from coddyac_batch.codec.segments import covering
from coddyac_batch.io import open_sink
from coddyac_batch.io.dispatch import EITHER_AXIS, sink_kind
from coddyac_batch.io.sink import WriteBehind, metadata_of_frames
from coddyac_batch.io.source import DEFAULT_CHUNK_VERTICES
from coddyac_batch.io.store import store_chunk_frames
from coddyac_batch.storage.atomic import scratch_directory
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
    segment_list = segments(h)
    # Only the segments holding the frames asked for are decoded.
    wanted = covering(segment_list, start, stop)
    views = segment_views(contents)
    # The products run here, in this process, whatever the scheduler: on its cores.
    threads = workers or os.cpu_count() or 1
    kind = sink_kind(output, fmt)
    by_vertex = kind == "zarr" or kind in EITHER_AXIS
    # A store of a long sequence is chunked by frames too (store version 2): its blocks are tiles
    # of one frame chunk, so a block's memory does not grow with the frame count.
    tile_frames = store_chunk_frames(stop - start) if kind == "zarr" else stop - start
    block = max(1, BLOCK_VALUES // (3 * tile_frames))
    if kind == "zarr":
        # Whole chunks of the store a block: a chunk split between blocks is copied to be joined.
        block = max(DEFAULT_CHUNK_VERTICES, block - block % DEFAULT_CHUNK_VERTICES)
    scratch_place = scratch_directory(output) if by_vertex else contextlib.nullcontext()
    with dask_map(address, workers, quiet) as map_fn, scratch_place as tmp:
        if by_vertex:
            # Patch tasks leave their coefficients in a scratch by output block: no process holds
            # the (V, N) coefficients (of any segment).
            # A point cache holds no faces: an archive of standalone patches never gathers them.
            coded = {k: decoder.BlockedSegment(views[k], map_fn, CoefficientScratch(f"{tmp}/{k}"), block,
                                               faces=kind not in EITHER_AXIS)
                     for k in wanted}
            faces = coded[wanted[0]].faces

            @functools.lru_cache(maxsize=1)  # the tiles of one vertex block share its coefficients
            def states_of(a):
                return {k: coded[k].state(a // block) for k in wanted}

            def rebuild_block(a, f, g, out):
                states = states_of(a)
                return decoder.rebuild_frames(segment_list, f, g,
                                              lambda k, rows, target: states[k].rebuild(rows, target, threads), out)
        else:
            decoded = decoder.SegmentCoefficients(contents, map_fn)
            faces = decoded.decode_first(wanted[0])  # the header's sizes checked before the sink takes them

            def rebuild_block(a, f, g, out):
                return decoded.rebuild(f, g, out, threads)
        # The sinks of formats that hold polygons write the input's; the others its triangles.
        # Those that keep timing (USD, glTF) write the input's, of the frames decoded.
        polygons = decoder.polygons(contents)
        metadata = metadata_of_frames(contents.description, start, stop)
        sink = open_sink(output, stop - start, h["vertices"], faces, fmt=fmt, overwrite=overwrite,
                         axis="vertices" if kind in EITHER_AXIS else None,
                         chunk_frames=tile_frames if kind == "zarr" else None, polygons=polygons,
                         metadata=metadata, fps=(metadata or {}).get("fps"))
        n_faces = h["triangles"]
        written = getattr(sink, "polygons", None)
        n_polygons = None if written is None else len(written[0])
        del faces, polygons, written
        try:
            blocks = list(_output_blocks(sink.axis, h["vertices"], start, stop, block, tile_frames))
            largest = max(3 * (b - a) * (g - f) for (a, b), (f, g) in blocks)
            with WriteBehind(sink, largest) as writer:
                for (a, b), (f, g) in blocks:
                    values = rebuild_block(a, f, g, writer.buffer((g - f, b - a, 3)))
                    if g - f < stop - start and sink.axis == "vertices":
                        writer.write_tile(a, b, f - start, g - start, values)
                    else:
                        writer.write(*((f - start, g - start) if sink.axis == "frames" else (a, b)), values)
            sink.close()
        except BaseException:
            sink.abort()
            raise
    return {"path": str(output), "frames": stop - start, "vertices": h["vertices"], "triangles": n_faces,
            "polygons": n_polygons}


def _output_blocks(axis: str, n_vertices: int, start: int, stop: int, block: int, tile_frames: int):
    """The output's blocks, as ((first vertex, end), (first frame, end)) in the archive's frames:
    ``block`` vertices of ``tile_frames`` frames at a time (of every frame but for a store of
    a long sequence) for a sink written by vertices, or every vertex of as many frames as
    BLOCK_VALUES floats hold for one written by frames."""
    if axis == "frames":
        step = max(1, BLOCK_VALUES // (3 * n_vertices))
        for f in range(start, stop, step):
            yield (0, n_vertices), (f, min(stop, f + step))
    else:
        for a in range(0, n_vertices, block):
            for f in range(start, stop, tile_frames):
                yield (a, min(n_vertices, a + block)), (f, min(stop, f + tile_frames))
