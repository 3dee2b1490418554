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
This module keeps the order of the passes: the mesh is coded by :mod:`coddyac_batch.codec.mesh`, pass 3 is
:mod:`coddyac_batch.codec.pass3`, and every choice of rate (the level, N, q, the budgets and their
tightening) is :mod:`coddyac_batch.codec.ratecontrol.policy`'s.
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
from coddyac_batch.archive.blob import patch_index, patch_lengths
from coddyac_batch.archive.chunks import ArchivePatches
from coddyac_batch.archive.format import segment_stream, writer_version
from coddyac_batch.codec import decoder
from coddyac_batch.codec.footprint import Footprint, largest_task
from coddyac_batch.codec.mesh import CodedMesh, code_mesh, code_patch_meshes, codes_patch_meshes, cut_runs_on_a_worker
from coddyac_batch.codec.pass3 import Pass3, meet_max_error
from coddyac_batch.codec.ratecontrol import policy
from coddyac_batch.codec.ratecontrol.cells import CellRates
from coddyac_batch.codec.ratecontrol.policy import LevelOption
from coddyac_batch.codec.readers import segment_views
from coddyac_batch.codec.segments import frame_weights, plan_segments
from coddyac_batch.codec.settings import PROFILES, Settings
from coddyac_batch.codec.tasks import (
    blob_task,
    eigen_task,
    gram_pass,
    projection_pass,
    serial_map,
)
from coddyac_batch.common.validate import check_scale
from coddyac_batch.errors import InputError, TargetError
from coddyac_batch.io import Animation, AnimationSource, FrameWindow
from coddyac_batch.io.reordered import ReorderedSource
from coddyac_batch.pca import gram_combine
from coddyac_batch.pca.storage import join_bases
from coddyac_batch.storage.remote import remove_location
from coddyac_batch.storage.scratch import CoefficientScratch, TrajectoryScratch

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


def _chunk_rows(sampled: np.ndarray, spans) -> list[np.ndarray]:
    """The sampled vertices of every chunk, chunk-relative."""
    return [np.flatnonzero(sampled[a:b]) for a, b in spans]


def _cell_grams(option: LevelOption, leaf_grams: list, n_leaves: int) -> list:
    """The Gram partial of every cell of ``option``: the runs of leaves it is the union of."""
    per_cell = n_leaves // option.n_cells
    return [gram_combine(leaf_grams[k * per_cell:(k + 1) * per_cell]) for k in range(option.n_cells)]


def _cell_rates(option: LevelOption, decomposed: list, profile, settings: Settings, lowest: float, spans, kept,
                mask: np.ndarray, samples, map_fn, n_vertices: int, rows: int) -> CellRates:
    """Pass 2 for one level: the kept trajectories (of the vertices in ``mask``, every level's
    sample) projected on every cell's eigenbasis (``decomposed``: (Eigenbasis, mean) a cell),
    and the rate control of each cell."""
    counts = np.bincount(option.cell_of, minlength=option.n_cells)
    eigs, means = [eig for eig, _ in decomposed], [mean for _, mean in decomposed]
    n_max = policy.basis_limits(eigs, counts, settings, lowest, n_vertices, rows)
    bases = [(eig.basis(n), mean) for eig, n, mean in zip(eigs, n_max, means)]
    sampled = _chunk_rows(mask, spans)
    items = [(chunk, None if option.n_cells == 1 else option.cell_of[spans[chunk][0] + sampled[chunk]])
             for chunk in kept]
    full = np.concatenate(map_fn(functools.partial(projection_pass, bases=bases, samples=samples), items,
                                 stage="projection (pass 2)", vertices=int(mask.sum())))
    return policy.cell_rates(option, eigs, means, full, np.flatnonzero(mask), counts, n_max, profile, rows)


@dataclass
class _CodedSegment:
    """One segment coded (every frame of a sequence of one segment): the level of cells chosen,
    every cell's (N, q), the predictor, stored bases, its error (weighed by its share of frames
    it shares) and the partials of pass 3 by frame group, and its patches' lengths."""

    option: LevelOption
    choice: list
    predictor: str
    stored: list
    error: dict
    partials: list | None
    lengths: list


def job_footprint(source, settings: Settings) -> Footprint:
    """The memory a worker needs for the largest task of encoding ``source`` with ``settings``."""
    segments = len(plan_segments(source.n_frames, settings.segment_frames))
    cut_on_worker = codes_patch_meshes(source, settings, segments) and cut_runs_on_a_worker(source)
    return largest_task(settings, source.n_vertices, source.n_frames, cut_on_worker)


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
    if settings.any_order:
        if codes_patch_meshes(source, settings, len(plan)):
            raise InputError(f"{source.source}: --any-order numbers the vertices by the whole mesh's traversal, "
                             f"and {source.n_vertices} vertices are coded as standalone patches (from "
                             f"{settings.patch_meshes_from}): leave --any-order out")
        with renumbered_by_traversal(source) as renumbered:
            return encode_source(renumbered, replace(settings, any_order=False), map_fn, builder, segments_at_once)
    if len(plan) > 1 and profile.basis_codec != "quantized":
        raise InputError(f"{source.source}: {source.n_frames} frames are more than one segment of "
                         f"{settings.segment_frames}, and the {profile.name} profile keeps the paper's one basis: "
                         f"give --segment-frames {source.n_frames} or use the default profile")
    if codes_patch_meshes(source, settings, len(plan)):
        mesh = code_patch_meshes(source, settings, map_fn, f"{builder.root}/scratch/mesh", builder.storage_options)
    else:
        mesh = code_mesh(source, settings, max(s.frames for s in plan), map_fn)
    if len(plan) > 1:
        result = _encode_segments(source, settings, map_fn, builder, mesh, plan, segments_at_once)
    else:
        result = _encode_one_segment(source, settings, map_fn, builder, mesh)
    check_target_met(settings, result.error, source.source)
    check_cheaper_than_floats(settings, result.contents, source)
    # What a USD or glTF reader says of its input (timing, file, prim, clip): kept beside the
    # header, for decompress to write the same timing back and inspect to show.
    result.contents.description = getattr(source, "metadata", None) or None
    return result


def renumbered_by_traversal(source) -> ReorderedSource:
    """``source`` with its vertices numbered in the order the mesh's traversal decodes them
    (``--any-order``): its archive's vertex-order stream then codes 0, 1, 2, ... in next to no
    bits, and its header says the numbering is the traversal's."""
    return ReorderedSource(source, renumbered_numbering(source.faces, source.n_vertices))


def renumbered_numbering(faces, n_vertices: int) -> np.ndarray:
    """The original id of each vertex of ``--any-order``'s numbering: (V,) int64."""
    coded = connectivity.encode_connectivity(np.asarray(faces, np.int64), n_vertices)
    return connectivity.traversal_numbering(coded.decoded_to_original, n_vertices)


def _numbering_fields(source) -> dict:
    """The header's ``vertex_order`` where the source is renumbered (versions 12 to 15)."""
    order = getattr(source, "vertex_order", None)
    return {} if order is None else {"vertex_order": order}


#: How far above a KG target the achieved error may round (the header's figures are rounded).
KG_TARGET_SLACK = 1e-6


def _aims_at_kg(settings: Settings) -> bool:
    """Whether the encoder chose N and q for the KG target (a fixed step or a bit target does not)."""
    return settings.target_bpvf is None and settings.step is None


def check_target_met(settings: Settings, error: dict, what: str) -> None:
    """Refuse a result that misses the KG target the encoder chose N and q for: never a larger
    error than asked, silently."""
    if not _aims_at_kg(settings):
        return
    # A sequence that never moves has no KG (it is relative to the motion): nothing to miss.
    if math.isfinite(error["kg"]) and error["kg"] > settings.target_kg * (1 + KG_TARGET_SLACK):
        fixed = f" with --basis {settings.basis_size}" if settings.basis_size is not None else ""
        raise TargetError(f"{what}: --target-kg {settings.target_kg:g} cannot be met{fixed}: the closest "
                          f"reached is KG {error['kg']:.4g}; ask for a larger target"
                          + (", or leave the basis size to the encoder" if fixed else ""))


#: Bytes of an .npz's container beside its arrays (its zip entries and array headers): what
#: storing the frames as they are costs beyond their float32 and int32 values.
NPZ_OVERHEAD_BYTES = 1024


def coded_bytes(contents: ArchiveContents) -> int:
    """The archive's payload: its streams, its plain basis and mean, its patch blobs."""
    arrays = sum(a.nbytes for a in (contents.basis, contents.mean) if a is not None)
    index = contents.streams.get("patch_index")
    blobs = 0 if index is None else sum(patch_lengths(index, contents.header["patches"], "stream 'patch_index'"))
    return sum(len(s) for s in contents.streams.values()) + arrays + blobs


def check_cheaper_than_floats(settings: Settings, contents: ArchiveContents, source) -> None:
    """Refuse an archive, for a KG target, that is larger than the frames and faces stored as
    they are (float32 and int32 in an .npz): such a target asks for more precision than the
    method gives for its bits, and the user is better served by the floats."""
    if not _aims_at_kg(settings):
        return
    floats = 12 * source.n_frames * source.n_vertices + 12 * source.n_faces + NPZ_OVERHEAD_BYTES
    archive = coded_bytes(contents)
    if archive > floats:
        per = 8 * archive / (source.n_frames * source.n_vertices)
        raise TargetError(f"{source.source}: --target-kg {settings.target_kg:g} would take {per:.1f} bits a vertex "
                          f"per frame, more than the frames as float32 (96) with their faces: keep them as they are "
                          f"(an .npz), or ask for a larger target")


def _encode_one_segment(source, settings: Settings, map_fn, builder: ArchiveBuilder, mesh: CodedMesh) -> EncodeResult:
    """A sequence of one temporal segment (format version 7, or 9 with polygons)."""
    profile = PROFILES[settings.profile]
    coded = _encode_segment(source, settings, map_fn, builder, mesh, f"{builder.root}/scratch", builder.start)
    fields = _segment_fields(coded)
    header = {
        "format_version": writer_version(False, mesh.polygons is not None, mesh.standalone is not None,
                                         bool(_numbering_fields(source))),
        **_numbering_fields(source),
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


def _encode_segments(source, settings: Settings, map_fn, builder: ArchiveBuilder, mesh: CodedMesh,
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
    segment_settings = policy.segment_settings(settings, source.n_frames, total)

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
            if isinstance(exc, policy.TooFewBits):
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
        "format_version": writer_version(True, mesh.polygons is not None, False, bool(_numbering_fields(source))),
        **_numbering_fields(source),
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


def _encode_segment(source, settings: Settings, map_fn, builder: ArchiveBuilder, mesh: CodedMesh, scratch_root: str,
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
        policy.max_error_bound(settings.max_error, peak[0])
    results = None
    scale, budget, lowest = policy.error_budgets(settings, gram_combine(leaf_grams), weights)

    # Pass 2, for every level: each cell's coefficients of the sample in its unrounded basis,
    # enough of them to choose N. (A bit target or a max error considers every size the lowest
    # budget it may reach could use.)
    grams = [_cell_grams(option, leaf_grams, n_leaves) for option in options]
    decomposed = iter(map_fn(functools.partial(eigen_task, center=profile.subtract_mean),
                             [g for level in grams for g in level], stage="eigenbases"))
    for option in options:
        option.rates = _cell_rates(option, [next(decomposed) for _ in range(option.n_cells)], profile, settings,
                                   lowest, spans, kept, mask, samples, map_fn, n_vertices, rows)
    kept = leaf_grams = grams = decomposed = None
    option, choice, budget = policy.choose_level(options, settings, mesh.nbytes(), budget, lowest, scale,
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
    passes = Pass3(source, spans, option, settings, map_fn, builder, scratch_root, attempts, weights)
    result = passes.run(choice, budget, kg_target)
    if settings.max_error is not None:
        result = meet_max_error(passes, choice, budget, scale, result, peak[0])
    option.rates = rates = None
    writer = open_writer(parts.n_patches)
    cell_of_patch = np.repeat(np.arange(len(result.choice)), option.cell_patches)
    blobs = [(p, *item, result.rows_of(p), result.choice[cell_of_patch[p]][0], writer)
             for p, item in enumerate(patch_items)]
    lengths = map_fn(blob_task, blobs, stage="patch coding", vertices=n_vertices)
    remove_location(scratch_root, builder.storage_options)
    return _CodedSegment(option, result.choice, predictor, result.stored, result.error, result.partials, lengths)


def _excess(error: dict, target_kg: float, budget: float, values: int) -> float:
    """How far the error overshoots the target, as a ratio of lengths (<= 1: it does not). An
    animation that never leaves its frames' centroids has an infinite KG for any error: there
    the budget it was given, a squared error, is the target."""
    if math.isfinite(error["kg"]):
        return error["kg"] / target_kg
    return math.sqrt(error["mse"] * values / budget)
