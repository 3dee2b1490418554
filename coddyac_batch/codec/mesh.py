"""The mesh pass of the encoder: the connectivity, the vertex order and (for an input of polygons)
the polygon stream of the whole mesh, coded once for every temporal segment, and the levels of
cells the rate policy weighs, cut from the faces as the decoder restores them.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from coddyac_batch import connectivity
from coddyac_batch.codec.ratecontrol import policy
from coddyac_batch.codec.ratecontrol.policy import LevelOption
from coddyac_batch.codec.ratecontrol.sample import RateSample, samples_every_patch
from coddyac_batch.codec.settings import PROFILES, Settings
from coddyac_batch.codec.tasks import patch_mesh_task
from coddyac_batch.connectivity.polygon_stream import encode_mesh_polygons
from coddyac_batch.patches import Partition, code_connectivity
from coddyac_batch.patches.cells import CellLevel, cell_levels, leaf_count
from coddyac_batch.patches.spatial import PatchMeshes, split_task


@dataclass
class CodedMesh:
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
    #: Standalone patches (format version 11): the mesh is in the patch blobs, which hold
    #: ``patch_mesh_bytes`` of it together, and there are no whole-mesh streams or faces.
    standalone: PatchMeshes | None = None
    patch_mesh_bytes: int = 0

    def streams(self) -> dict:
        if self.standalone is not None:
            return {}
        polygons = {} if self.polygons is None else {"polygons": self.polygons}
        return {"connectivity": self.connectivity, "order": self.order.result(), **polygons}

    def nbytes(self) -> int:
        """Bytes of the mesh in the archive (the streams, or the patch blobs' mesh parts)."""
        return self.patch_mesh_bytes + sum(len(s) for s in self.streams().values())

    def header_fields(self) -> dict:
        """What the header says of the mesh: its triangles (and polygons)."""
        if self.standalone is not None:
            return {"triangles": int(self.standalone.n_triangles)}
        polygons = {} if self.polygons is None else {"polygons": self.n_polygons}
        return {"triangles": int(len(self.faces)), **polygons}


def codes_patch_meshes(source, settings: Settings, segments: int) -> bool:
    """Whether the mesh is coded as standalone patches (format version 11): from
    ``Settings.patch_meshes_from`` vertices, for a sequence of triangles in one segment (the
    others keep the whole-mesh versions, which code their mesh in fewer bits)."""
    return (settings.patch_meshes_from is not None and source.n_vertices >= settings.patch_meshes_from
            and getattr(source, "polygons", None) is None and segments == 1)


def cut_runs_on_a_worker(source) -> bool:
    """Whether the cut into standalone patches is a task of its own: where the faces are on disk
    (a spooled faces file travels to a worker as its path), else it runs beside them, here."""
    return hasattr(source.faces, "blocks")


def code_patch_meshes(source, settings: Settings, map_fn, scratch_root: str, storage_options) -> CodedMesh:
    """The mesh cut out of core into standalone patches (:mod:`coddyac_batch.patches.spatial`),
    each patch's mesh coded by a task of its own into the scratch; one level of cells (one basis),
    rate-sampled like any other."""
    profile = PROFILES[settings.profile]
    n_vertices = source.n_vertices
    n_patches = max(1, -(-n_vertices // settings.patch_vertices))
    job = (source, n_patches, scratch_root, storage_options)
    if cut_runs_on_a_worker(source):
        meshes, = map_fn(split_task, [job], stage="cut into patches", vertices=n_vertices)
    else:
        meshes = split_task(job)
    patches = meshes.patches()
    coded = map_fn(patch_mesh_task, patches, stage="patch meshes", vertices=n_vertices)
    items = [(patch, None, profile.predictor) for patch in patches]
    sample = RateSample.choose(items, n_patches, n_vertices, map_fn)
    parts = Partition(meshes.owner, None, n_patches)
    level = CellLevel(1, settings.patch_vertices, None)
    option = LevelOption(level, parts, items, sample, np.zeros(n_vertices, dtype=np.int32), [n_patches])
    return CodedMesh(None, None, None, [option], 1, None, sample.mask, standalone=meshes,
                     patch_mesh_bytes=int(sum(nbytes for nbytes, _ in coded)))


def code_mesh(source, settings: Settings, frames: int, map_fn) -> CodedMesh:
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
    options = policy.level_options(levels, n_vertices, faces, profile.predictor, map_fn)
    n_leaves = levels[-1].cells
    mask = np.logical_or.reduce([option.sample.mask for option in options])
    return CodedMesh(connectivity_stream, faces, order_stream, options, n_leaves,
                 levels[-1].bisection if n_leaves > 1 else None, mask, polygon_stream,
                 0 if polygons is None else len(polygons[0]))

