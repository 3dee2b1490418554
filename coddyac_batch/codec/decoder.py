"""The CoDDyaC decoder: the archive's pieces decoded (each version's reader says what they are:
:mod:`coddyac_batch.codec.readers`), their coefficients put in original vertex order, then
trajectories = basis x coefficients (+ mean)."""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np

from coddyac_batch import entropy
from coddyac_batch.archive import ArchiveContents
from coddyac_batch.archive.format import header_cells, layout_of, version_field
from coddyac_batch.codec.readers import mesh_polygons, reader_for, segment_views, segments, stored_bytes
from coddyac_batch.codec.segments import blend, covering, later_weights, pieces
from coddyac_batch.codec.tasks import patch_task, patch_to_scratch_task, serial_map
from coddyac_batch.errors import CorruptArchiveError, FormatError
from coddyac_batch.patches import compact_faces
from coddyac_batch.pca import reconstruct
from coddyac_batch.pca.storage import decode_bases


def stored_bases(contents: ArchiveContents) -> list[tuple[np.ndarray, np.ndarray]]:
    """Every cell's basis (3F, N_k) and mean (3F,) as float64, whichever way they are stored."""
    h = contents.header
    arrays = {name: a for name, a in (("basis", contents.basis), ("mean", contents.mean)) if a is not None}
    streams = contents.streams if h["basis_codec"] == "quantized" else {}
    return decode_bases(streams, arrays, 3 * h["frames"], [c.basis_size for c in header_cells(h)], h["mean"])


def reconstruct_cells(quantized: np.ndarray, vertex_cells: np.ndarray, bases: list, rows: slice,
                      steps: list[float] | None, threads: int = 1, out: np.ndarray | None = None) -> np.ndarray:
    """Trajectories (F', v, 3) float32 of ``rows`` (3F' of the basis rows) from the (v, N)
    quantized coefficients of vertices in ``vertex_cells`` (v,): each cell's first N_k columns
    times its step, times its basis, plus its mean (on ``threads`` threads: the same values).
    ``steps`` None: the coefficients are scaled already (float64 quantized x step). ``out``: a
    C-contiguous (F', v, 3) float32 array to fill and return instead of a new one."""
    frames = (rows.stop - rows.start) // 3
    if out is None:
        out = np.empty((frames, len(quantized), 3), dtype=np.float32)
    one = len(bases) == 1
    for k in [0] if one else np.unique(vertex_cells):
        basis, mean = bases[k]
        n = basis.shape[1]
        # One basis: every vertex, and a view rather than a copy of the (v, N) coefficients.
        ids = np.arange(len(quantized)) if one else np.flatnonzero(vertex_cells == k)
        coefficients = quantized[:, :n] if one else quantized[ids, :n]
        step = None if steps is None else steps[k]
        reconstruct(coefficients, basis[rows], mean[rows], out, ids, step, threads)
    return out


def cell_steps(contents: ArchiveContents) -> list[float]:
    """Every cell's quantization step."""
    return [c.step for c in header_cells(contents.header)]


def _where(contents: ArchiveContents) -> str:
    return contents.path or "archive"


def patch_jobs(contents: ArchiveContents) -> tuple[list, np.ndarray | None]:
    """The archive's pieces to decode (:class:`coddyac_batch.codec.readers.PatchJob`, one task each),
    and the mesh's faces where the archive codes the mesh whole (None: the pieces give them).

    The header's vertex count is checked against the bytes first, before anything is allocated
    for it: every vertex is owned by a piece, whose residual stream codes N values a vertex, at
    most entropy.INTS_PER_BYTE a byte."""
    h, where = contents.header, _where(contents)
    if layout_of(h).has("segments"):
        raise ValueError(f"{where}: an archive of temporal segments decodes by its segments (segment_views)")
    reader = reader_for(h["format_version"])
    blobs = reader.blobs(contents, where)
    stored = sum(map(stored_bytes, blobs))
    fewest = min(c.basis_size for c in header_cells(h))
    if h["vertices"] * fewest > entropy.INTS_PER_BYTE * stored:
        raise CorruptArchiveError(f"{where}: the header's {h['vertices']} vertices of at least "
                                  f"{fewest} coefficients do not fit in {stored} bytes of patches")
    return reader.jobs(contents, blobs, where)


def job_cells(contents: ArchiveContents, jobs: list) -> np.ndarray:
    """The cell of every piece (one piece a patch, the cells runs of them)."""
    cells = header_cells(contents.header)
    of_job = np.repeat(np.arange(len(cells)), [c.patches for c in cells])
    if len(of_job) != len(jobs):
        raise CorruptArchiveError(f"{_where(contents)}: {len(jobs)} pieces, the header's cells cover {len(of_job)}")
    return of_job


def _faces(contents: ArchiveContents, mesh_faces, patch_faces: list, keep: bool = True) -> np.ndarray | None:
    """The mesh's faces: decoded whole, or the pieces' together (checked against the header).
    ``keep`` False: the pieces gave their face counts only, and only the count is checked (an
    output that holds no faces never has the whole mesh's in memory)."""
    if mesh_faces is not None:
        return mesh_faces
    n_vertices = contents.header["vertices"]
    if keep:
        joined = np.concatenate([compact_faces(f, n_vertices) for f in patch_faces]) if patch_faces else \
            np.zeros((0, 3), np.int64)
        count = len(joined)
    else:
        joined, count = None, int(sum(patch_faces))
    if count != contents.header["triangles"]:
        raise CorruptArchiveError(f"{_where(contents)}: the connectivity gives {count} triangles, "
                                  f"header says {contents.header['triangles']}")
    return joined


def _require_one_owner(contents: ArchiveContents, owners: np.ndarray, first: int) -> None:
    """Every vertex ``first + i`` is owned by ``owners[i]`` pieces: it must be exactly one."""
    if np.any(owners != 1):
        bad = int(np.flatnonzero(owners != 1)[0])
        raise CorruptArchiveError(f"{_where(contents)}: vertex {first + bad} is owned by {int(owners[bad])} "
                                  f"patches, not one")


#: Vertices' worth of pieces decoded at a time (about this many vertices' results held at once).
DECODE_GROUP_VERTICES = 262_144


def _groups(contents: ArchiveContents, jobs: list):
    """Runs of jobs of about DECODE_GROUP_VERTICES vertices. A piece holds at most the header's
    ``chunk_vertices`` where the version has that field, else every vertex."""
    h = contents.header
    per_piece = version_field(h, "chunk_vertices", h["vertices"])
    per_group = max(1, DECODE_GROUP_VERTICES // per_piece)
    for first in range(0, len(jobs), per_group):
        yield jobs[first:first + per_group]


def coefficients(contents: ArchiveContents, map_fn=serial_map) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Quantized coefficients (V, N) in original vertex order (int32 unless some value needs
    more), the faces (T, 3) and every vertex's cell (V,) int32; N is the header's basis_size,
    the largest cell's (a vertex of a smaller cell has zeros past its cell's N_k).

    ``map_fn(function, items)`` runs the pieces' decoding (serially by default), a group of
    pieces at a time so that only one group's results are held besides the (V, N) array."""
    h = contents.header
    jobs, mesh_faces = patch_jobs(contents)
    of_job = job_cells(contents, jobs)
    out = np.zeros((h["vertices"], h["basis_size"]), dtype=np.int32)
    owners = np.zeros(h["vertices"], dtype=np.int32)
    vertex_cells = np.zeros(h["vertices"], dtype=np.int32)
    faces, done = [], 0
    for group in _groups(contents, jobs):
        known = [job.vertices for job in group]
        vertices = sum(known) if None not in known else None
        for patch in map_fn(patch_task, group, stage="patch decoding", vertices=vertices):
            owners[patch.owned] += 1
            vertex_cells[patch.owned] = of_job[done]
            done += 1
            if out.dtype == np.int32 and patch.quantized.size and np.abs(patch.quantized).max() >= 2 ** 31:
                out = out.astype(np.int64)
            out[patch.owned, :patch.quantized.shape[1]] = patch.quantized
            faces.append(patch.faces)
    _require_one_owner(contents, owners, 0)
    return out, _faces(contents, mesh_faces, faces), vertex_cells


def decode_to_scratch(contents: ArchiveContents, map_fn, scratch, block: int, faces: bool = True):
    """Decode the archive's pieces into ``scratch`` (a CoefficientScratch), as
    :func:`block_coefficients` reads them back ``block`` vertices at a time, so that no process
    holds the (V, N) coefficients. Returns (counts (pieces, blocks), itemsizes, faces); ``faces``
    False: None for the faces where the pieces give them (an output without faces)."""
    n_vertices = contents.header["vertices"]
    n_blocks = -(-n_vertices // block)
    jobs, mesh_faces = patch_jobs(contents)
    of_job = job_cells(contents, jobs)
    width = contents.header["basis_size"]
    items = [(scratch, p, block, n_blocks, int(of_job[p]), job, width, faces) for p, job in enumerate(jobs)]
    results = map_fn(patch_to_scratch_task, items, stage="patch decoding", vertices=n_vertices)
    faces = _faces(contents, mesh_faces, [f for _, _, f in results], faces)
    counts = np.stack([c for c, _, _ in results])
    return counts, np.array([size for _, size, _ in results], dtype=np.int64), faces


def block_coefficients(contents: ArchiveContents, scratch, counts, itemsizes, c: int,
                       block: int) -> tuple[np.ndarray, np.ndarray]:
    """Quantized coefficients of vertices ``c * block`` onward (one block) and their cells, read
    from what :func:`decode_to_scratch` wrote; checks every vertex is owned exactly once."""
    h = contents.header
    start, stop = c * block, min(h["vertices"], (c + 1) * block)
    rows = scratch.read(c, counts, itemsizes, h["basis_size"] + 2)
    local = rows[:, 0] - start
    # The ids lie in the block: the scratch sorted them so.
    _require_one_owner(contents, np.bincount(local, minlength=stop - start), start)
    cells = np.empty(stop - start, dtype=np.int32)
    cells[local] = rows[:, 1]
    out = np.empty((stop - start, h["basis_size"]), dtype=rows.dtype)
    out[local] = rows[:, 2:]
    return out, cells


def frame_range(frames: int, selection: tuple[int, int] | None) -> tuple[int, int]:
    """Validated [start, stop) of a frame selection (None: every frame)."""
    if selection is None:
        return 0, frames
    start, stop = selection
    if not (0 <= start < stop <= frames):
        raise FormatError(f"frames {start}:{stop} outside the archive's 0:{frames}")
    return start, stop


@dataclass
class SegmentState:
    """What rebuilding one segment's frames takes: its (V, N) coefficients (quantized, or
    already scaled when ``steps`` is None), every vertex's cell, and its cells' bases and steps."""

    coefficients: np.ndarray
    cells: np.ndarray
    bases: list
    steps: list | None

    def rebuild(self, rows: slice, out: np.ndarray, threads: int = 1) -> np.ndarray:
        """Rows ``rows`` of its trajectories (its own frames' rows) into ``out``."""
        return reconstruct_cells(self.coefficients, self.cells, self.bases, rows, self.steps, threads, out)


class BlockedSegment:
    """A segment's coefficients decoded into a scratch (a CoefficientScratch) by vertex block of
    ``block``, with its bases and steps: its frames rebuilt one vertex block at a time
    (:meth:`state`), so that no process holds its (V, N) coefficients. ``view``: the segment as
    an archive (:func:`coddyac_batch.codec.readers.segment_views`, or a whole archive); ``faces``
    False: its faces are not gathered where its pieces give them (``faces`` is then None)."""

    def __init__(self, view: ArchiveContents, map_fn, scratch, block: int, faces: bool = True):
        self.view, self.scratch, self.block = view, scratch, block
        self.counts, self.itemsizes, self.faces = decode_to_scratch(view, map_fn, scratch, block, faces)
        self.bases, self.steps = stored_bases(view), cell_steps(view)

    def state(self, c: int) -> SegmentState:
        """Vertex block c's coefficients (vertices ``c * block`` onward)."""
        values, cells = block_coefficients(self.view, self.scratch, self.counts, self.itemsizes, c, self.block)
        return SegmentState(values, cells, self.bases, self.steps)


class SegmentCoefficients:
    """An archive's segments decoded on demand (format version 8; one segment before it),
    keeping the ``keep`` last asked for: a run of frames needs at most two at once, so a long
    sequence never holds more than two segments' coefficients. ``prepare(state)`` may change
    each state once decoded (e.g. scale its coefficients). Thread-safe."""

    def __init__(self, contents: ArchiveContents, map_fn=serial_map, keep: int = 2, prepare=None):
        self.views, self.segments = segment_views(contents), segments(contents.header)
        self.map_fn, self.keep, self.prepare = map_fn, keep, prepare
        self.faces = None
        self._states: dict[int, SegmentState] = {}
        self._lock = threading.Lock()

    def __getitem__(self, k: int) -> SegmentState:
        with self._lock:
            if k not in self._states:
                view = self.views[k]
                quantized, self.faces, cells = coefficients(view, self.map_fn)
                state = SegmentState(quantized, cells, stored_bases(view), cell_steps(view))
                self._states[k] = self.prepare(state) if self.prepare else state
                while len(self._states) > self.keep:
                    del self._states[next(iter(self._states))]
            return self._states[k]

    def decode_faces(self, k: int) -> np.ndarray:
        """The mesh's faces: from its streams where the archive codes the mesh whole (versions 5
        on; no coefficient is decoded), else by decoding segment k (the first one needed)."""
        if self.faces is None:
            _, mesh_faces = patch_jobs(self.views[k])
            if mesh_faces is None:
                self.__getitem__(k)
            else:
                self.faces = mesh_faces
        return self.faces

    def decode_first(self, k: int) -> np.ndarray:
        """The mesh's faces and segment k's coefficients and basis (the first segment needed):
        their streams check the header's vertex and frame counts against the bytes, before
        anything those counts size is allocated."""
        faces = self.decode_faces(k)
        self.__getitem__(k)
        return faces

    def rebuild(self, start: int, stop: int, out: np.ndarray, threads: int = 1) -> np.ndarray:
        """Frames ``start .. stop - 1`` into ``out`` ((stop - start, V, 3) float32)."""
        return rebuild_frames(self.segments, start, stop,
                              lambda k, rows, target: self[k].rebuild(rows, target, threads), out)


def rebuild_frames(segment_list: list, start: int, stop: int, rebuild, out: np.ndarray) -> np.ndarray:
    """Frames ``start .. stop - 1`` of a sequence of segments into ``out`` ((stop - start, v, 3)
    float32, C-contiguous): ``rebuild(k, rows, target)`` fills ``target`` with rows ``rows`` of
    segment k's own trajectories; frames two segments share are cross-faded
    (:func:`coddyac_batch.codec.segments.blend`)."""
    for a, b, k, later in pieces(segment_list, start, stop):
        target = out[a - start:b - start]
        rebuild(k, _local_rows(segment_list[k], a, b), target)
        if later is not None:
            other = np.empty_like(target)
            rebuild(later, _local_rows(segment_list[later], a, b), other)
            weights = later_weights(segment_list[k], segment_list[later])
            offset = a - segment_list[later].first
            blend(target, other, weights[offset:offset + (b - a)])
    return out


def _local_rows(segment, a: int, b: int) -> slice:
    """The trajectory rows of frames ``a .. b - 1`` (the sequence's) in a segment's basis."""
    return slice(3 * (a - segment.first), 3 * (b - segment.first))


def polygons(contents: ArchiveContents) -> tuple[np.ndarray, np.ndarray] | None:
    """The input's polygons, where the archive holds them (format versions 9 and 10): (sizes (P,)
    int32, corners (sum(sizes),) int64), each polygon's corners in the input's cyclic order from
    its first corner, the polygons in the decoder's order (the faces of :func:`decode` are their
    triangles). None for an archive of triangles."""
    return mesh_polygons(contents, _where(contents))


def decode(contents: ArchiveContents, frames: tuple[int, int] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Decompress archive contents (only the segments holding the frames asked for).

    Parameters
    ----------
    contents : ArchiveContents
    frames : (start, stop) to decode only frames start..stop-1; None for all

    Returns
    -------
    vertices : (F', V, 3) float32 in the input's vertex order
    faces : (T, 3) int64, the input's faces (orientation kept, canonical order)
    """
    start, stop = frame_range(contents.header["frames"], frames)
    decoded = SegmentCoefficients(contents)
    # The faces first: reading the pieces checks the header's sizes against the bytes, before
    # the output those sizes declare is allocated.
    faces = decoded.decode_first(covering(decoded.segments, start, stop)[0])
    out = np.empty((stop - start, contents.header["vertices"], 3), dtype=np.float32)
    decoded.rebuild(start, stop, out)
    return out, faces
