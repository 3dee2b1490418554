"""The mesh cut into patches out of core, for format version 11: nothing the size of the mesh's
faces is ever held.

* **Cells** by spatial bisection of the first frame's positions (read by vertex blocks): the
  vertices of a run of ``k`` cells are split across the longest side of their bounding box,
  the first ``round(size * (k // 2) / k)`` along it (ties by id) to the left ``k // 2`` cells,
  and so on down to one cell each (``_spatial_kernels.kd_cells``). The geodesic bisection of
  :mod:`.partition` needs the vertex graph of the whole mesh; this needs 12 bytes a vertex of
  positions, for the time of the cut.
* **Faces** are read by blocks: each goes to the patch of the lowest cell among its corners
  (as in :mod:`.partition`), and is written, with its block's others, to a scratch sorted by
  patch, from which a patch's task reads its own.
* **Owners**: a vertex is owned by the patch of its cell when that patch codes one of its faces
  (or it has none), else by the lowest patch among its faces' (two passes of the face blocks;
  the geodesic partition's "most of its faces" would need every vertex's faces at once).

Unlike the geodesic partition, the decoder never runs this cut: every standalone patch names
its own vertices (:mod:`.standalone`). It is deterministic all the same (archives do not depend
on the scheduler).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from coddyac_batch.archive.format import PATCH_MESHES_VERSION
from coddyac_batch.common.kernels import Kernels
from coddyac_batch.patches.coding import compact_faces
from coddyac_batch.patches.standalone import PatchMesh, PatchView, encode_patch_mesh, patch_view
from coddyac_batch.storage.remote import storage_call
from coddyac_batch.storage.scratch import BlobScratch, CoefficientScratch, ScratchRows, row_starts

_k = Kernels("coddyac_batch.patches._spatial_kernels")

#: Faces read, assigned and written to the scratch at a time.
FACE_BLOCK = 1 << 20
#: Vertices whose first-frame positions are read at a time, and whose ids are written at a time.
VERTEX_BLOCK = 1 << 20


def face_blocks(faces, block: int = FACE_BLOCK):
    """(first face, (t, 3) int block) of a faces array or of an object with ``blocks(block)``
    (faces kept out of memory) in order."""
    if hasattr(faces, "blocks"):
        yield from faces.blocks(block)
        return
    for a in range(0, len(faces), block):
        yield a, faces[a:a + block]


def spatial_cells(positions: np.ndarray, n_cells: int) -> np.ndarray:
    """The cell (V,) int32 of every vertex of ``positions`` ((V, 3) float32, finite)."""
    positions = np.ascontiguousarray(positions, dtype=np.float32)
    if len(positions) >= 2 ** 31 - 1:
        raise ValueError(f"{len(positions)} vertices: at most 2**31 - 2 supported")
    cell = np.empty(len(positions), dtype=np.int32)
    _k.kd_cells(positions, max(1, int(n_cells)), np.empty(len(positions), dtype=np.int32), cell)
    return cell


def first_frame(source, block: int = VERTEX_BLOCK) -> np.ndarray:
    """The (V, 3) float32 positions of the source's first frame, read by vertex blocks."""
    out = np.empty((source.n_vertices, 3), dtype=np.float32)
    for a in range(0, source.n_vertices, block):
        b = min(source.n_vertices, a + block)
        out[a:b] = source.read_frames(a, b, 0, 1)[0]
    return out


@dataclass(frozen=True)
class StandalonePatch:
    """One patch of a :class:`PatchMeshes`, as its tasks find it: its faces and owned ids in
    the scratches (picklable: locations, offsets and counts), and where its coded mesh goes."""

    p: int
    faces: ScratchRows
    owned: ScratchRows
    parts: BlobScratch
    n_vertices: int

    @property
    def what(self) -> str:
        return f"patch {self.p}"

    def owned_ids(self) -> np.ndarray:
        """Its owned vertices' global ids, increasing."""
        return self.owned.load()[:, 0]

    def code_mesh(self) -> tuple[int, int]:
        """Code its mesh part into the scratch; returns (its bytes, its owned vertices)."""
        mesh = encode_patch_mesh(self.faces.load(), self.owned_ids(), self.n_vertices)
        self.parts.write(self.p, mesh.pack())
        return mesh.nbytes, mesh.n_owned

    def mesh(self) -> PatchMesh:
        return PatchMesh.unpack(self.parts.read(self.p))

    def view(self, predictor: str, mesh: PatchMesh | None = None) -> PatchView:
        """Its coding as the decoder rebuilds it from the coded mesh part."""
        return patch_view(mesh or self.mesh(), self.n_vertices, predictor, self.what, PATCH_MESHES_VERSION)


@dataclass
class PatchMeshes:
    """The mesh cut into standalone patches, its faces and owned ids in scratches.

    owner : OwnerFile, the patch owning each vertex (in a scratch)
    n_patches, n_triangles : int
    """

    owner: OwnerFile
    n_patches: int
    n_triangles: int
    faces_scratch: CoefficientScratch
    faces_counts: np.ndarray
    faces_sizes: np.ndarray
    owned_scratch: CoefficientScratch
    owned_counts: np.ndarray
    owned_sizes: np.ndarray
    parts: BlobScratch

    def patches(self) -> list[StandalonePatch]:
        faces_starts, owned_starts = row_starts(self.faces_counts), row_starts(self.owned_counts)
        return [StandalonePatch(p, ScratchRows(self.faces_scratch, p, self.faces_counts, self.faces_sizes, 3,
                                               faces_starts),
                                ScratchRows(self.owned_scratch, p, self.owned_counts, self.owned_sizes, 1,
                                            owned_starts),
                                self.parts, len(self.owner))
                for p in range(self.n_patches)]


class OwnerFile:
    """The patch owning each vertex, (V,) int32, in a scratch by blocks of :data:`VERTEX_BLOCK`
    vertices (the cut's task writes it; pass 3's tasks read their chunk's), so that no driver
    holds it. Slices are lazy (an :class:`OwnerRange`): read by whoever turns them into an array.
    Picklable: a location and a count."""

    def __init__(self, scratch: CoefficientScratch, n_vertices: int):
        self.scratch, self.n_vertices = scratch, int(n_vertices)

    def write(self, owner: np.ndarray) -> None:
        for c, a in enumerate(range(0, len(owner), VERTEX_BLOCK)):
            data = np.ascontiguousarray(owner[a:a + VERTEX_BLOCK], dtype=np.int32).tobytes()
            storage_call(functools.partial(self.scratch._write_file, c, data), self.scratch.root,
                         f"writing scratch owner block {c}")

    def read(self, start: int, stop: int) -> np.ndarray:
        """The owners of the vertices ``start .. stop - 1``."""
        start, stop = max(0, start), min(self.n_vertices, stop)
        out = np.empty(max(0, stop - start), dtype=np.int32)
        at = start
        while at < stop:
            c, offset = divmod(at, VERTEX_BLOCK)
            count = min(stop - at, VERTEX_BLOCK - offset)
            data = storage_call(functools.partial(self.scratch._read_span, c, 4 * offset, 4 * count),
                                self.scratch.root, f"scratch owner block {c}")
            out[at - start:at - start + count] = np.frombuffer(data, dtype=np.int32)
            at += count
        return out

    def __len__(self) -> int:
        return self.n_vertices

    def __getitem__(self, key: slice) -> OwnerRange:
        start, stop, step = key.indices(self.n_vertices)
        if step != 1:
            raise IndexError("an OwnerFile is sliced by ranges of vertices")
        return OwnerRange(self, start, stop)

    def __array__(self, dtype=None, copy=None):
        return self.read(0, self.n_vertices) if dtype is None else self.read(0, self.n_vertices).astype(dtype)


@dataclass(frozen=True)
class OwnerRange:
    """The owners of the vertices ``start .. stop - 1`` of an :class:`OwnerFile`, read when made an array."""

    owners: OwnerFile
    start: int
    stop: int

    def __len__(self) -> int:
        return self.stop - self.start

    def __array__(self, dtype=None, copy=None):
        block = self.owners.read(self.start, self.stop)
        return block if dtype is None else block.astype(dtype)


def split_task(job) -> PatchMeshes:
    """The cut of a source's mesh, as a task: ``job`` is (source, n_patches, scratch_root,
    storage_options). On a cluster it runs on a worker, which reads the first frame by blocks
    and the faces from their file (a source's spooled faces travel as their path)."""
    source, n_patches, scratch_root, storage_options = job
    cell = spatial_cells_of(source, n_patches)
    return split_faces(cell, source.faces, n_patches, scratch_root, storage_options)


def spatial_cells_of(source, n_cells: int) -> np.ndarray:
    """The cells of a source's first frame (its positions let go of on return)."""
    return spatial_cells(first_frame(source), n_cells)


def split_mesh(positions: np.ndarray, faces, n_patches: int, scratch_root: str,
               storage_options: dict | None = None) -> PatchMeshes:
    """Cut a mesh into ``n_patches`` standalone patches (cells from ``positions``, the first
    frame's), writing their faces, owned ids and owners under ``scratch_root``.

    Parameters
    ----------
    positions : (V, 3) float32
    faces : (T, 3) int array, validated, or an object with ``blocks(block)`` and ``len``
    n_patches : int >= 1
    scratch_root : a local directory or a URL prefix the patch tasks can read
    """
    return split_faces(spatial_cells(positions, n_patches), faces, n_patches, scratch_root, storage_options)


def split_faces(cell: np.ndarray, faces, n_patches: int, scratch_root: str,
                storage_options: dict | None = None) -> PatchMeshes:
    """:func:`split_mesh` from the vertices' cells."""
    n_vertices = len(cell)
    has_own = np.zeros(n_vertices, dtype=np.uint8)
    owner = np.full(n_vertices, n_patches, dtype=np.int32)
    faces_scratch = CoefficientScratch(f"{scratch_root}/faces", storage_options)
    counts, sizes, n_triangles = [], [], 0
    for b, (_, block) in enumerate(face_blocks(faces)):
        block = np.ascontiguousarray(compact_faces(np.asarray(block), n_vertices))
        face_patch = np.empty(len(block), dtype=np.int32)
        _k.assign_faces(block, cell, face_patch, has_own, owner)
        count, size = faces_scratch.write(b, face_patch, block, n_patches)
        counts.append(count)
        sizes.append(size)
        n_triangles += len(block)
    _k.owners(cell, has_own, owner, n_patches)
    del cell, has_own
    owned_scratch = CoefficientScratch(f"{scratch_root}/owned", storage_options)
    owned_counts, owned_sizes = [], []
    for c, a in enumerate(range(0, n_vertices, VERTEX_BLOCK)):
        b = min(n_vertices, a + VERTEX_BLOCK)
        ids = np.arange(a, b, dtype=np.int32 if n_vertices < 2 ** 31 else np.int64)[:, None]
        count, size = owned_scratch.write(c, owner[a:b], ids, n_patches)
        owned_counts.append(count)
        owned_sizes.append(size)
    owners = OwnerFile(CoefficientScratch(f"{scratch_root}/owner", storage_options), n_vertices)
    owners.write(owner)
    empty = np.zeros((0, n_patches), dtype=np.int64)
    return PatchMeshes(owners, n_patches, n_triangles, faces_scratch,
                       np.stack(counts) if counts else empty, np.array(sizes, dtype=np.int64),
                       owned_scratch, np.stack(owned_counts) if owned_counts else empty,
                       np.array(owned_sizes, dtype=np.int64), BlobScratch(f"{scratch_root}/parts", storage_options))
