"""The CoDDyaC encoder (paper section 3, steps 1 to 6), as passes over chunks of vertices.

1. trajectories as columns of a 3F x V matrix (never formed whole: chunks of vertices);
2. PCA: the 3F x 3F Gram matrix accumulated chunk by chunk, eigen-decomposed;
3. each vertex's coefficients in the first N eigenvectors;
4. EdgeBreaker traversal of the connectivity; each new vertex predicted from decoded ones;
5. residuals quantized (on the integer lattice, so decoded values replace the originals) and
   arithmetic coded;
6. the basis stored.

The encoder reads its input only through ``source.read(start, stop)`` (every frame of a vertex
range) and runs every per-chunk and per-patch step through ``map_fn(function, items, stage=...,
vertices=...)``: :func:`tasks.serial_map` here, a dask map in ``pipelines/`` (the kernels never
see dask). Partial results are combined in chunk order, so the archive's bytes do not depend on
the scheduler.

The passes: code the connectivity and vertex order of the whole mesh (and, for an input of
polygons, which restored triangles form each: format versions 9 and 10), cut the faces as the decoder
restores them into patches, for every level of cells weighed (one basis, or a basis per patch of
2, 4, .. patches: :mod:`coddyac_batch.patches.cells`), and pick the samples that choose N and q
(from the faces alone); pass 1 sums a Gram matrix per leaf cell and keeps the samples'
trajectories; every cell's Gram matrix is decomposed and pass 2 projects the sample on it; the
level and every cell's N and q are chosen; pass 3 refits, quantizes and measures the error; then
every patch is coded. A sequence longer than ``Settings.segment_frames`` runs passes 1 to 3 and
the patch coding once per temporal segment (:mod:`coddyac_batch.codec.segments`, format version 8),
over the mesh coded once; the frames segments share are then measured as the decoder
cross-fades them.
What passes from task to task goes through scratches beside the archive
(:mod:`coddyac_batch.storage.scratch`) and each patch task writes its own part of the archive, so
no process holds anything the size of the mesh's trajectories or coefficients.
"""

from __future__ import annotations

import functools
import itertools
import math
import tempfile
import uuid
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from coddyac_batch import connectivity, metrics
from coddyac_batch.archive import ArchiveBuilder, ArchiveContents, read_archive
from coddyac_batch.archive.blob import patch_index
from coddyac_batch.archive.chunks import ArchivePatches
from coddyac_batch.archive.format import segment_stream, writer_version
from coddyac_batch.codec import decoder
from coddyac_batch.codec.segments import frame_weights, plan_segments
from coddyac_batch.codec.settings import PROFILES, Settings
from coddyac_batch.codec.tasks import (
    blob_task,
    eigen_task,
    final_pass_to_scratch,
    gram_pass,
    projection_pass,
    serial_map,
)
from coddyac_batch.common.validate import check_scale
from coddyac_batch.connectivity.polygon_stream import encode_mesh_polygons
from coddyac_batch.errors import InputError
from coddyac_batch.io import Animation, AnimationSource, FrameWindow
from coddyac_batch.patches import Partition, code_connectivity, mesh_patches, partition
from coddyac_batch.patches.cells import CellLevel, cell_levels, leaf_count
from coddyac_batch.pca import gram_combine
from coddyac_batch.pca.gram import centered_energy, weighted_energy
from coddyac_batch.pca.storage import join_bases
from coddyac_batch.ratecontrol import grid_index, grid_step
from coddyac_batch.ratecontrol.cells import CellRates
from coddyac_batch.ratecontrol.sample import RateControl, RateSample, samples_every_patch
from coddyac_batch.readers import segment_views
from coddyac_batch.storage.remote import remove_location
from coddyac_batch.storage.scratch import CoefficientScratch, ScratchRows, TrajectoryScratch

#: Most basis vectors considered when choosing N.
MAX_BASIS = 256
#: The lowest KG error a bit target searches down to.
LOWEST_KG = 1e-4
#: A max-error target is met by pass 3's measure with this share of it to spare (the decoder's
#: float32 coefficients and another BLAS may move a vertex by a few units of float rounding).
MAX_ERROR_MARGIN = 2.0 ** -16
#: Attempts (each a pass 3 over the input) at meeting a max-error target.
MAX_ERROR_ATTEMPTS = 12
#: Estimated bits of an archive's metadata (zarr.json files, checksums), each patch's chunk
#: framing, and the zstd framing of the patch rows per coded bit: "other" measured 11.6-14.0
#: kbit with one patch on the shared sets, 600-900 bits more a patch (elephant_gallop cut in 6
#: and 21 patches).
METADATA_BITS = 11_000
PATCH_FRAMING_BITS = 600
ZSTD_FRAMING = 0.002
#: Estimated bits of each temporal segment's entry in the header, its streams' offsets and its
#: basis and mean streams' framing: 6.5 kbit more "other" for 4 segments than for one, measured.
SEGMENT_METADATA_BITS = 2200
#: Consecutive read chunks one Gram task sums at most (bounds the partial results held at once).
GRAM_RUN = 16
#: Gram tasks made at least (when there are that many chunks), so that workers share them evenly.
GRAM_MIN_TASKS = 8
@dataclass
class EncodeResult:
    """The archive contents and what was measured while encoding.

    Attributes
    ----------
    contents : ArchiveContents
    error : dict with kg, mse, max_error measured against the input
    """

    contents: ArchiveContents
    error: dict


def _gram_runs(chunks):
    """Consecutive runs of at most GRAM_RUN chunks, as even as possible and at least
    GRAM_MIN_TASKS of them (when there are that many chunks), so no worker waits on a long one."""
    n_runs = min(len(chunks), max(-(-len(chunks) // GRAM_RUN), GRAM_MIN_TASKS))
    bounds = np.linspace(0, len(chunks), n_runs + 1).round().astype(int)
    return [chunks[a:b] for a, b in zip(bounds[:-1], bounds[1:])]


def encode(vertices: np.ndarray, faces: np.ndarray, settings: Settings = Settings(),
           polygons: tuple | None = None) -> EncodeResult:
    """Compress an animation held in memory: (F, V, 3) float32 vertices, (T, 3) int64 faces, and
    the polygons those triangles were cut from, if any (``(sizes, corners)``, the faces being
    their triangulation in polygon order: :class:`coddyac_batch.io.Animation`).

    The same passes as every other job (:func:`encode_source`), into a temporary archive whose
    contents come back with their patch blobs in memory."""
    with tempfile.TemporaryDirectory(prefix="coddyac-") as scratch:
        builder = ArchiveBuilder(Path(scratch) / "archive.zarr")
        source = AnimationSource(Animation(vertices=vertices, faces=faces, source="input", polygons=polygons))
        result = encode_source(source, settings, serial_map, builder)
        builder.finish(result.contents)
        contents = read_archive(builder.root)
        contents.patches = [contents.patches[p] for p in range(len(contents.patches))]
        contents.path = None
    return EncodeResult(contents, result.error)


def _largest_useful_basis(eig, budget: float, rows: int) -> int:
    """Past the size where truncation leaves under 2% of the error budget, more basis vectors
    cannot pay for themselves: consider a few beyond it, no more (at most MAX_BASIS)."""
    tails = np.concatenate([np.cumsum(eig.values[::-1])[::-1], [0.0]])
    enough = int(np.argmax(tails <= 0.02 * budget))
    return max(1, min(rows, MAX_BASIS, enough + 8))


def _chunk_rows(sampled: np.ndarray, spans) -> list[np.ndarray]:
    """The sampled vertices of every chunk, chunk-relative."""
    return [np.flatnonzero(sampled[a:b]) for a, b in spans]


@dataclass
class _Option:
    """One level of cells the encoder weighs: its partition, patches, rate sample, the cell of
    every vertex (V,) (of its owning patch), every cell's patch count, and its rate controls."""

    level: CellLevel
    parts: Partition
    patch_items: list
    sample: RateSample
    cell_of: np.ndarray
    cell_patches: list
    rates: CellRates | None = None

    @property
    def n_cells(self) -> int:
        return self.level.cells


def _options(levels, n_vertices: int, faces: np.ndarray, predictor: str, map_fn) -> list[_Option]:
    """Every level's partition and rate sample. Level 1 is the one basis over the user's patches;
    a level of K > 1 cells has K patches, one a cell (a level where a patch would own no vertex,
    all of them owned by its neighbours, has a cell with nothing to code and is left out)."""
    options = []
    for level in levels:
        parts = partition(n_vertices, faces, level.chunk_vertices, cells=level.bisection)
        if level.cells > 1 and np.bincount(parts.owner, minlength=level.cells).min() == 0:
            continue
        items = [(*patch, predictor) for patch in mesh_patches(parts, faces)]
        sample = RateSample.choose(items, parts.n_patches, n_vertices, map_fn)
        if level.cells == 1:
            cell_of, cell_patches = np.zeros(n_vertices, dtype=np.int32), [parts.n_patches]
        else:
            cell_of, cell_patches = parts.owner.astype(np.int32), [1] * level.cells
        options.append(_Option(level, parts, items, sample, cell_of, cell_patches))
    return options


def _cell_grams(option: _Option, leaf_grams: list, n_leaves: int) -> list:
    """The Gram partial of every cell of ``option``: the runs of leaves it is the union of."""
    per_cell = n_leaves // option.n_cells
    return [gram_combine(leaf_grams[k * per_cell:(k + 1) * per_cell]) for k in range(option.n_cells)]


def _cell_rates(option: _Option, decomposed: list, profile, settings: Settings, lowest: float, spans, kept,
                mask: np.ndarray, samples, map_fn, n_vertices: int, rows: int) -> CellRates:
    """Pass 2 for one level: the kept trajectories (of the vertices in ``mask``, every level's
    sample) projected on every cell's eigenbasis (``decomposed``: (Eigenbasis, mean) a cell),
    and the rate control of each cell."""
    counts = np.bincount(option.cell_of, minlength=option.n_cells)
    eigs, means = [eig for eig, _ in decomposed], [mean for _, mean in decomposed]
    n_max = []
    for k, eig in enumerate(eigs):
        # No more basis vectors than the motion has directions: past its numerical rank an
        # eigenvector is rounding noise, whose stored copy may round to nothing.
        cell_lowest = lowest * max(int(counts[k]), 1) / n_vertices
        n_max.append(min(settings.basis_size or _largest_useful_basis(eig, cell_lowest, rows), eig.rank))
    bases = [(eig.basis(n), mean) for eig, n, mean in zip(eigs, n_max, means)]
    sampled = _chunk_rows(mask, spans)
    items = [(chunk, None if option.n_cells == 1 else option.cell_of[spans[chunk][0] + sampled[chunk]])
             for chunk in kept]
    full = np.concatenate(map_fn(functools.partial(projection_pass, bases=bases, samples=samples), items,
                                 stage="projection (pass 2)", vertices=int(mask.sum())))
    ids = np.flatnonzero(mask)
    rates = []
    for k in range(option.n_cells):
        codings = [g for g in option.sample.codings if option.n_cells == 1 or
                   (len(g.owned) and option.cell_of[g.owned[0]] == k)]
        sample = option.sample if option.n_cells == 1 else option.sample.of_cell(option.cell_of, k, codings)
        cell_full = full[np.searchsorted(ids, sample.ids), :n_max[k]]
        rates.append(RateControl(profile, eigs[k], means[k] if profile.subtract_mean else None, sample,
                                 cell_full, int(counts[k]), rows))
    return CellRates(rates, [int(c) for c in counts])


@dataclass
class _Mesh:
    """What every temporal segment of a sequence shares: the whole mesh's connectivity stream,
    its faces as the decoder restores them, the vertex order's stream (a future: it is coded on
    a thread while the passes read the input), the levels of cells weighed (their partitions and
    rate samples, without rate controls), and the leaf cells pass 1 sums a Gram matrix for."""

    connectivity: bytes
    faces: np.ndarray
    order: object
    options: list
    n_leaves: int
    leaf_of: np.ndarray | None
    mask: np.ndarray
    #: The polygon stream and the polygon count (None, 0: an input of triangles).
    polygons: bytes | None = None
    n_polygons: int = 0

    def streams(self) -> dict:
        polygons = {} if self.polygons is None else {"polygons": self.polygons}
        return {"connectivity": self.connectivity, "order": self.order.result(), **polygons}

    def header_fields(self) -> dict:
        """What the header says of the mesh: its triangles (and polygons)."""
        polygons = {} if self.polygons is None else {"polygons": self.n_polygons}
        return {"triangles": int(len(self.faces)), **polygons}


def _code_mesh(source, settings: Settings, frames: int, map_fn) -> _Mesh:
    """Code the mesh (its polygons too, where the source has them) and cut it (``frames``: the
    longest segment's, which bounds the leaves' Gram matrices)."""
    profile = PROFILES[settings.profile]
    n_vertices, faces = source.n_vertices, np.asarray(source.faces, np.int64)
    polygons = getattr(source, "polygons", None)
    triangulation = faces if polygons is not None else None
    leaves = leaf_count(n_vertices, frames, -(-n_vertices // settings.patch_vertices),
                        profile.cell_bases and samples_every_patch(n_vertices), settings.max_cells)
    # The mesh is coded whole; both sides cut the faces the decoder restores into patches. The
    # cells depend on the vertex graph only (FORMAT.md section 5): they are cut from the input's
    # faces on a thread while the connectivity is coded, then the restored faces are assigned to
    # them. The vertex order is coded on that thread next, while the passes read the input:
    # nothing needs its stream before the choice of N and q.
    side = ThreadPoolExecutor(1, thread_name_prefix="coddyac-mesh")
    try:
        levels = side.submit(cell_levels, n_vertices, faces, settings.patch_vertices, leaves)
        connectivity_stream, faces, decoded_to_original = code_connectivity(faces, n_vertices)
        order_stream = side.submit(connectivity.encode_vertex_order, decoded_to_original, n_vertices)
        decoded_to_original = None
        levels = levels.result()
    finally:
        side.shutdown(wait=False)
    polygon_stream = None
    if polygons is not None:
        polygon_stream = encode_mesh_polygons(triangulation, faces, n_vertices, *polygons, source.source).stream
    options = _options(levels, n_vertices, faces, profile.predictor, map_fn)
    n_leaves = levels[-1].cells
    mask = np.logical_or.reduce([option.sample.mask for option in options])
    return _Mesh(connectivity_stream, faces, order_stream, options, n_leaves,
                 levels[-1].bisection if n_leaves > 1 else None, mask, polygon_stream,
                 0 if polygons is None else len(polygons[0]))


@dataclass
class _CodedSegment:
    """One segment coded (every frame of a sequence of one segment): the level of cells chosen,
    every cell's (N, q), the predictor, stored bases, its error (weighed by its share of frames
    it shares) and the partials of pass 3 by frame group, and its patches' lengths."""

    option: _Option
    choice: list
    predictor: str
    stored: list
    error: dict
    partials: list | None
    lengths: list


def encode_source(source, settings: Settings, map_fn, builder: ArchiveBuilder,
                  segments_at_once: int = 1) -> EncodeResult:
    """Compress an animation read by vertex ranges into the archive ``builder`` makes.

    Parameters
    ----------
    source : object with ``n_frames``, ``n_vertices``, ``faces`` ((T, 3) int64, validated) and
        ``read(start, stop) -> (F, stop - start, 3) float32`` (validated); a sequence of several
        temporal segments (:mod:`coddyac_batch.codec.segments`) is read by ``read_frames`` too
    settings : Settings
    map_fn : callable (function, items, stage=name, vertices=count) -> list of results in
        order; runs the per-chunk and per-patch steps (:func:`tasks.serial_map`, or a dask map in
        ``pipelines/``), told each stage's name and the vertices its items cover for the log
    builder : ArchiveBuilder; the patch tasks write their blobs into it, and what passes between
        tasks goes through scratches beside it; ``builder.finish(result.contents)`` completes it
    segments_at_once : int, temporal segments coded side by side (each of their stages a call
        of ``map_fn`` from a thread of its own: a cluster's workers take the tasks of several
        segments while the driver chooses one's N and q); the bytes are the same for any value,
        and the driver's memory grows with it

    Returns
    -------
    EncodeResult, its contents without the blobs
    """
    profile = PROFILES[settings.profile]
    plan = plan_segments(source.n_frames, settings.segment_frames)
    if len(plan) > 1 and profile.basis_codec != "quantized":
        raise InputError(f"{source.source}: {source.n_frames} frames are more than one segment of "
                         f"{settings.segment_frames}, and the {profile.name} profile keeps the paper's one basis: "
                         f"give --segment-frames {source.n_frames} or use the default profile")
    mesh = _code_mesh(source, settings, max(s.frames for s in plan), map_fn)
    if len(plan) > 1:
        result = _encode_segments(source, settings, map_fn, builder, mesh, plan, segments_at_once)
    else:
        result = _encode_one_segment(source, settings, map_fn, builder, mesh)
    # What a USD or glTF reader says of its input (timing, file, prim, clip): kept beside the
    # header, for decompress to write the same timing back and inspect to show.
    result.contents.description = getattr(source, "metadata", None) or None
    return result


def _encode_one_segment(source, settings: Settings, map_fn, builder: ArchiveBuilder, mesh: _Mesh) -> EncodeResult:
    """A sequence of one temporal segment (format version 7, or 9 with polygons)."""
    profile = PROFILES[settings.profile]
    coded = _encode_segment(source, settings, map_fn, builder, mesh, f"{builder.root}/scratch", builder.start)
    fields = _segment_fields(coded)
    header = {
        "format_version": writer_version(False, mesh.polygons is not None),
        "profile": profile.name,
        "frames": int(source.n_frames),
        "vertices": int(source.n_vertices),
        **mesh.header_fields(),
        "basis_size": fields["basis_size"],
        "cells": fields["cells"],
        "basis_codec": profile.basis_codec,
        "predictor": fields["predictor"],
        "mean": profile.subtract_mean,
        "chunk_vertices": fields["chunk_vertices"],
        "patches": fields["patches"],
        "error": {k: float(v) for k, v in coded.error.items()},
        "target": settings.target(),
    }
    basis_streams, basis_arrays = join_bases(coded.stored)
    streams = {**mesh.streams(), "patch_index": patch_index(coded.lengths), **basis_streams}
    contents = ArchiveContents(header=header, streams=streams, basis=basis_arrays.get("basis"),
                               mean=basis_arrays.get("mean"))
    return EncodeResult(contents, coded.error)


def _segment_fields(coded: _CodedSegment) -> dict:
    """The header fields that say how one segment is coded."""
    option = coded.option
    return {
        "basis_size": int(max(n for n, _ in coded.choice)),
        "cells": [[int(count), int(n), float(q)] for count, (n, q) in zip(option.cell_patches, coded.choice)],
        "predictor": coded.predictor,
        "chunk_vertices": int(option.level.chunk_vertices),
        "patches": int(option.parts.n_patches),
    }


def _encode_segments(source, settings: Settings, map_fn, builder: ArchiveBuilder, mesh: _Mesh,
                     plan: list, at_once: int = 1) -> EncodeResult:
    """A sequence of several temporal segments (format version 8): each coded like a sequence
    of its frames alone, over the mesh coded once, its patches a run of the archive's rows.
    Each keeps its error, weighed by its share of the frames it shares with a neighbour, within
    the budget of the KG target (or its share of a bit target), so that the cross-faded whole
    meets the target (FORMAT.md section 9); the error the header reports is the whole's,
    measured on what the decoder rebuilds."""
    profile = PROFILES[settings.profile]
    total = sum(s.frames for s in plan)
    most = max(option.parts.n_patches for option in mesh.options)
    writer = builder.start(most * len(plan))
    # Segment k's patches start where segment k - 1's end, known once k - 1 has chosen its level:
    # each start is a future that the segment before sets (or fails, so that none waits forever).
    starts = [Future() for _ in plan]
    starts[0].set_result(0)
    segment_settings = settings if settings.target_bpvf is None else \
        replace(settings, target_bpvf=settings.target_bpvf * source.n_frames / total)

    def code(k: int) -> _CodedSegment:
        segment = plan[k]

        def open_writer(n_patches: int):
            first = starts[k].result()
            if k + 1 < len(plan):
                starts[k + 1].set_result(first + n_patches)
            return writer.at(first)

        try:
            return _encode_segment(FrameWindow(source, segment.first, segment.stop), segment_settings, map_fn,
                                   builder, mesh, f"{builder.root}/scratch/{k}", open_writer, frame_weights(plan, k),
                                   segment.frames / total, last=k == len(plan) - 1)
        except BaseException as exc:
            if k + 1 < len(plan) and not starts[k + 1].done():
                starts[k + 1].set_exception(exc)
            if isinstance(exc, _TooFewBits):
                least = exc.least * total / source.n_frames
                raise InputError(f"{source.source}: {settings.target_bpvf:g} bpvf is too few for frames "
                                 f"{segment.first}..{segment.stop - 1} (segment {k} of {len(plan)}): its share of "
                                 f"the mesh and vertex order, and its smallest coefficients, take {least:.4g} bpvf "
                                 f"(longer --segment-frames share a basis over more frames)") from None
            raise

    # In order, at most ``at_once`` at a time: a segment waits only for the ones before it; after
    # a failure, the segments not yet begun are not begun.
    with ThreadPoolExecutor(max(1, at_once), thread_name_prefix="coddyac-segment") as pool:
        futures = [pool.submit(code, k) for k in range(len(plan))]
        try:
            coded = [future.result() for future in futures]
        except BaseException:
            for future in futures:
                future.cancel()
            raise
    entries, streams = [], {}
    for k, (segment, done) in enumerate(zip(plan, coded)):
        entries.append({"first": segment.first, "frames": segment.frames, **_segment_fields(done)})
        for name, data in join_bases(done.stored)[0].items():
            streams[segment_stream(name, k)] = data
    first_row = sum(done.option.parts.n_patches for done in coded)
    header = {
        "format_version": writer_version(True, mesh.polygons is not None),
        "profile": profile.name,
        "frames": int(source.n_frames),
        "vertices": int(source.n_vertices),
        **mesh.header_fields(),
        "basis_size": int(max(e["basis_size"] for e in entries)),
        "basis_codec": profile.basis_codec,
        "mean": profile.subtract_mean,
        "patches": int(first_row),
        "segments": [{key: value for key, value in e.items() if key != "basis_size"} for e in entries],
        "target": settings.target(),
    }
    lengths = [n for done in coded for n in done.lengths]
    contents = ArchiveContents(header=header, streams={**mesh.streams(), "patch_index": patch_index(lengths),
                                                       **streams})
    contents.patches = ArchivePatches(builder.root, builder.storage_options, lengths)
    error = _measured_error(source, plan, coded, contents, settings, map_fn, f"{builder.root}/scratch/seams",
                            builder.storage_options)
    remove_location(f"{builder.root}/scratch", builder.storage_options)
    contents.header["error"] = {key: float(v) for key, v in error.items()}
    contents.patches = None
    return EncodeResult(contents, error)


def _measured_error(source, plan: list, coded: list, contents: ArchiveContents, settings: Settings, map_fn,
                    scratch_root: str, storage_options) -> dict:
    """The error of the decoded sequence: each segment's frames that no other has, as its pass 3
    measured them, and every frame two segments share cross-faded from their coefficients as
    the archive holds them (decoded by vertex block, as a decompress does: exactly what a
    decoder rebuilds, and never a segment's (V, N) coefficients in memory)."""
    # The header has no error yet: the views copy what it has.
    views, block = segment_views(replace(contents, header=dict(contents.header, error={}))), settings.read_vertices
    partials = [done.partials[0] for done in coded]
    # A scratch of this run's own: a resumed job's map would otherwise load the decoding tasks'
    # results while the scratch they wrote is gone.
    scratch_root = f"{scratch_root}/{uuid.uuid4().hex}"
    later = None
    for k in range(len(plan) - 1):
        earlier = later or decoder.BlockedSegment(views[k], map_fn, CoefficientScratch(
            f"{scratch_root}/{k}", storage_options), block)
        later = decoder.BlockedSegment(views[k + 1], map_fn, CoefficientScratch(
            f"{scratch_root}/{k + 1}", storage_options), block)
        a, b = plan[k + 1].first, plan[k].stop
        chunks = []
        for c, start in enumerate(range(0, source.n_vertices, block)):
            states = {k: earlier.state(c), k + 1: later.state(c)}
            original = source.read_frames(start, min(source.n_vertices, start + block), a, b)
            rebuilt = decoder.rebuild_frames(plan, a, b, lambda s, rows, out: states[s].rebuild(rows, out),
                                             np.empty_like(original))
            chunks.append(metrics.error_chunk(original, rebuilt))
        partials.append(metrics.error_combine(chunks))
        remove_location(f"{scratch_root}/{k}", storage_options)  # segment k has no border left
    remove_location(scratch_root, storage_options)
    return metrics.error_over_frames(partials)


def _encode_segment(source, settings: Settings, map_fn, builder: ArchiveBuilder, mesh: _Mesh, scratch_root: str,
                    open_writer, weights: np.ndarray | None = None, mesh_share: float = 1.0,
                    last: bool = True) -> _CodedSegment:
    """Every pass over the frames of ``source`` (a whole sequence of one segment, or a segment's
    window of frames): the Gram matrices, the choice of level, N and q, pass 3, and its patches
    coded through ``open_writer(patch count)``. ``weights``: the segment's share of each of its frames (None: all
    of them its own); ``mesh_share``: the share of the mesh's bits a bit target charges it;
    ``last``: no segment follows (the mesh's levels are let go once this one's is chosen)."""
    profile = PROFILES[settings.profile]
    frames, n_vertices = source.n_frames, source.n_vertices
    rows = 3 * frames
    spans = [(a, min(n_vertices, a + settings.read_vertices)) for a in range(0, n_vertices, settings.read_vertices)]
    options = [replace(option, rates=None) for option in mesh.options]
    n_leaves, leaf_of, mask = mesh.n_leaves, mesh.leaf_of, mesh.mask
    samples = TrajectoryScratch(f"{scratch_root}/sample", builder.storage_options)

    # Pass 1: the Gram matrix of every leaf cell, and the sampled trajectories.
    items = [(c, span, r, None if leaf_of is None else leaf_of[span[0]:span[1]])
             for c, (span, r) in enumerate(zip(spans, _chunk_rows(mask, spans)))]
    results = map_fn(functools.partial(gram_pass, source, samples=samples, leaves=n_leaves), _gram_runs(items),
                     stage="Gram matrix (pass 1)", vertices=n_vertices)
    # Every leaf holds a vertex (a bisection cell is never empty), so some run summed it.
    leaf_grams = [gram_combine(r[0][k] for r in results if r[0][k] is not None) for k in range(n_leaves)]
    kept = [k for _, run, _ in results for k in run]
    peak = max((peak for _, _, peak in results), key=lambda p: p[0])
    check_scale(*peak, source.source)
    if settings.max_error is not None:
        _max_error_bound(settings.max_error, peak[0])
    results = None
    part = gram_combine(leaf_grams)
    # The squared error of KG 100 (a bit target's and a max error's budgets are scaled from it);
    # a segment's frames weigh by its share of them.
    scale = max(centered_energy(part) if weights is None else weighted_energy(part, weights), 0.0)
    budget = (settings.target_kg / 100.0) ** 2 * scale
    if scale <= 0:
        # A sequence that never leaves its centroids: any error is infinite KG; aim for tiny.
        budget = 1e-12 * max(float(np.trace(part.gram)), 1e-30)
        scale = budget / (settings.target_kg / 100.0) ** 2

    # Pass 2, for every level: each cell's coefficients of the sample in its unrounded basis,
    # enough of them to choose N. (A bit target or a max error considers every size the lowest
    # budget it may reach could use.)
    lowest = budget
    if settings.target_bpvf is not None:
        lowest = (LOWEST_KG / 100.0) ** 2 * scale
    elif settings.max_error is not None:
        lowest = budget * 0.5 ** MAX_ERROR_ATTEMPTS
    grams = [_cell_grams(option, leaf_grams, n_leaves) for option in options]
    decomposed = iter(map_fn(functools.partial(eigen_task, center=profile.subtract_mean),
                             [g for level in grams for g in level], stage="eigenbases"))
    for option in options:
        option.rates = _cell_rates(option, [next(decomposed) for _ in range(option.n_cells)], profile, settings,
                                   lowest, spans, kept, mask, samples, map_fn, n_vertices, rows)
    kept = leaf_grams = grams = decomposed = None
    option, choice, budget = _choose_option(options, settings, mesh.streams(), budget, lowest, scale,
                                            n_vertices * frames, source.source, mesh_share)
    options = None
    if last:
        # The levels not chosen (their partitions, patches and samples) are not needed again.
        mesh.options = None
    rates, parts, patch_items = option.rates, option.parts, option.patch_items

    predictor = profile.predictor
    if predictor == "weighted-parallelogram" and not rates.adaptive_weights_pay(choice):
        predictor = "multi-parallelogram"
        patch_items = [(faces_p, owned, predictor) for faces_p, owned, _ in patch_items]

    # Pass 3, then every patch coded, each task loading its own coefficients from the scratch.
    attempts = itertools.count()
    kg_target = settings.target_kg if settings.target_bpvf is None else None
    if settings.max_error is None:
        rates.release(choice)
    passes = _Pass3(source, spans, option, settings, map_fn, builder, scratch_root, attempts, weights)
    result = passes.run(choice, budget, kg_target)
    if settings.max_error is not None:
        result = _meet_max_error(passes, choice, budget, scale, result, peak[0])
    option.rates = rates = None
    writer = open_writer(parts.n_patches)
    cell_of_patch = np.repeat(np.arange(len(result.choice)), option.cell_patches)
    blobs = [(p, *item, result.rows_of(p), result.choice[cell_of_patch[p]][0], writer)
             for p, item in enumerate(patch_items)]
    lengths = map_fn(blob_task, blobs, stage="patch coding", vertices=n_vertices)
    remove_location(scratch_root, builder.storage_options)
    return _CodedSegment(option, result.choice, predictor, result.stored, result.error, result.partials, lengths)


class _TooFewBits(InputError):
    """A bit target below what the mesh and the smallest coefficients take (``least`` bpvf)."""

    def __init__(self, message: str, least: float):
        super().__init__(message)
        self.least = least


def _choose_option(options: list[_Option], settings: Settings, mesh_streams: dict, budget: float, lowest: float,
                   scale: float, vertex_frames: int, where: str,
                   mesh_share: float = 1.0) -> tuple[_Option, list, float]:
    """The level of cells, its choice of (N, q) a cell and the error budget: for a bit target,
    the level reaching the smallest error in the bits; else the fewest bits at ``budget``
    (ties: fewer cells)."""
    best = None
    if settings.target_bpvf is not None:
        least = math.inf
        for option in options:
            fixed = _fixed_bits(mesh_streams, option.parts.n_patches, mesh_share)
            room = (settings.target_bpvf * vertex_frames - fixed) / (1 + ZSTD_FRAMING)
            fewest = option.rates.search(scale, settings)[1]
            least = min(least, (fewest * (1 + ZSTD_FRAMING) + fixed) / vertex_frames)
            if fewest > room:
                continue
            choice, found = option.rates.search_for_bits(room, settings, lowest, scale)
            if best is None or found < best[2]:
                best = (option, choice, found)
        if best is None:
            raise _TooFewBits(f"{where}: {settings.target_bpvf:g} bpvf is too few: the mesh, its vertex order and "
                              f"the smallest coefficients take {least:.4g} bpvf", least)
        return best
    for option in options:
        choice, bits = option.rates.search(budget, settings)
        total = bits * (1 + ZSTD_FRAMING) + PATCH_FRAMING_BITS * option.parts.n_patches
        if best is None or total < best[2]:
            best = (option, choice, total)
    return best[0], best[1], budget


@dataclass
class _Pass3Result:
    """One pass 3: every cell's stored basis, the choice it ran with, its error (weighed as the
    segment's frames weigh), the partials by frame group (None for a whole sequence), and
    ``rows_of(p)``, patch p's coefficients for its coding task."""

    stored: list
    choice: list
    error: dict
    partials: list | None
    rows_of: object


class _Pass3:
    """Pass 3 of one segment: refit to the stored bases, quantize, measure the error. Its
    coefficients go to a scratch, one per attempt (numbered by ``attempts``, a counter the whole
    segment shares), so a resumed job never mixes two steps' values. ``weights``: the segment's
    share of each of its frames (None: a whole sequence, its error over every frame)."""

    def __init__(self, source, spans, option: _Option, settings: Settings, map_fn, builder: ArchiveBuilder,
                 scratch_root: str, attempts, weights: np.ndarray | None):
        self.source, self.spans, self.option, self.settings = source, spans, option, settings
        self.map_fn, self.builder, self.scratch_root, self.attempts = map_fn, builder, scratch_root, attempts
        self.groups, self.group_weights = _frame_groups(weights)

    def run(self, choice: list, budget: float, target_kg: float | None) -> _Pass3Result:
        """Pass 3, tightening every cell's step while it misses ``target_kg`` (None: a bit
        target, which the error does not steer)."""
        rates, parts, settings = self.option.rates, self.option.parts, self.settings
        auto_step = settings.step is None and target_kg is not None
        one_cell = self.option.n_cells == 1
        for _ in range(8):
            stored = rates.stored_for(choice)
            scratch = CoefficientScratch(f"{self.scratch_root}/{next(self.attempts)}", self.builder.storage_options)
            items = [(c, (a, b), parts.owner[a:b], None if one_cell else self.option.cell_of[a:b])
                     for c, (a, b) in enumerate(self.spans)]
            task = functools.partial(final_pass_to_scratch, self.source, scratch=scratch, n_patches=parts.n_patches,
                                     bases=[(s.basis, s.mean) for s in stored], steps=[q for _, q in choice],
                                     frame_groups=self.groups)
            results = self.map_fn(task, items, stage="quantization and error (pass 3)",
                                  vertices=self.source.n_vertices)
            counts = np.stack([r[0] for r in results])
            itemsizes = np.array([r[1] for r in results], dtype=np.int64)
            width = max(n for n, _ in choice)

            def rows_of(p, scratch=scratch, counts=counts, itemsizes=itemsizes, width=width):
                return ScratchRows(scratch, p, counts, itemsizes, width)
            if self.groups is None:
                partials = None
                error = metrics.error_aggregate(metrics.error_combine(r[-1] for r in results))
            else:
                partials = [metrics.error_combine(group) for group in zip(*(r[-1] for r in results))]
                error = metrics.error_over_frames(partials, self.group_weights)
            results = None
            # Rounding the basis makes the error model only nearly exact: tighten the steps until
            # the target holds (unless the user fixed them, or a fixed N alone misses the target).
            if not auto_step:
                break
            excess = _excess(error, target_kg, budget, rates.rows * rates.n_vertices)
            if excess <= 1.0 or rates.truncation_error(choice) >= budget:
                break
            choice = [(n, grid_step(grid_index(q * 0.97 / excess))) for n, q in choice]
        return _Pass3Result(stored, choice, error, partials, rows_of)


def _frame_groups(weights: np.ndarray | None) -> tuple[list | None, list | None]:
    """Pass 3's frame groups of a segment and their weights: the run of frames it alone holds
    (weight 1), then each frame it shares, alone (None, None: a whole sequence)."""
    if weights is None:
        return None, None
    own = np.flatnonzero(weights == 1.0)
    groups = [(int(own[0]), int(own[-1]) + 1)]
    shared = [int(f) for f in np.flatnonzero(weights != 1.0)]
    return groups + [(f, f + 1) for f in shared], [1.0] + [float(weights[f]) for f in shared]


def _meet_max_error(passes: _Pass3, choice: list, budget: float, scale: float, result: _Pass3Result,
                    peak: float) -> _Pass3Result:
    """Lower the error budget until no vertex is farther than ``settings.max_error`` from its
    original, as pass 3 measures it (what the decoder rebuilds, to within float32 rounding: the
    measure must leave MAX_ERROR_MARGIN of the bound). Each attempt chooses N and q of every
    cell for the lower budget and runs pass 3 again. ``result`` is the first attempt's; returns
    the one that meets the bound."""
    settings, rates = passes.settings, passes.option.rates
    bound = _max_error_bound(settings.max_error, peak)
    for _ in range(MAX_ERROR_ATTEMPTS):
        if result.error["max_error"] <= bound:
            rates.release(result.choice)
            return result
        # The largest distance shrinks more slowly than the total error: aim below the ratio.
        budget *= min(0.5, (bound / result.error["max_error"]) ** 2)
        choice = rates.search(budget, settings)[0]
        result = passes.run(choice, budget, 100.0 * math.sqrt(budget / scale))
    error = result.error
    if error["max_error"] <= bound:
        rates.release(result.choice)
        return result
    sizes = "/".join(str(n) for n, _ in result.choice)
    raise InputError(f"max error {settings.max_error:g} not reached in {MAX_ERROR_ATTEMPTS} attempts (the "
                     f"closest: {error['max_error']:g} at KG {error['kg']:.4g} with N={sizes}; a vertex whose motion "
                     f"needs more than {MAX_BASIS} basis vectors cannot be bounded closer)")


def _max_error_bound(max_error: float, peak: float) -> float:
    """What pass 3 must measure for ``max_error`` to hold in the decoder's output: the bound less
    its float32 rounding. Refuses a bound within that rounding, before any pass is spent on it."""
    margin = max(max_error * MAX_ERROR_MARGIN, peak * 2.0 ** -20)
    if max_error <= 2 * margin:
        raise InputError(f"max error {max_error:g} is within the float32 rounding of coordinates as large as "
                         f"{peak:g}: no decoder output can promise it")
    return max_error - margin


def _fixed_bits(mesh_streams: dict, n_patches: int, mesh_share: float = 1.0) -> float:
    """Bits of an archive that no choice of N and q changes: the mesh's streams, and an estimate
    of the metadata and of the patches' framing (a segment is charged ``mesh_share`` of what
    the archive holds once)."""
    once = 8 * sum(len(s) for s in mesh_streams.values()) + METADATA_BITS
    if mesh_share == 1.0:
        return once + PATCH_FRAMING_BITS * n_patches
    return mesh_share * once + SEGMENT_METADATA_BITS + PATCH_FRAMING_BITS * n_patches


def _excess(error: dict, target_kg: float, budget: float, values: int) -> float:
    """How far the error overshoots the target, as a ratio of lengths (<= 1: it does not). An
    animation that never leaves its frames' centroids has an infinite KG for any error: there
    the budget it was given, a squared error, is the target."""
    if math.isfinite(error["kg"]):
        return error["kg"] / target_kg
    return math.sqrt(error["mse"] * values / budget)
