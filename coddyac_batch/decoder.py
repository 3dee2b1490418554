"""The CoDDyaC decoder: connectivity first, then the coefficients at each new vertex, then
trajectories = basis x coefficients (+ mean). Reads format versions 1 to 5."""

from __future__ import annotations

import numpy as np

from . import connectivity, entropy
from .archive import ArchiveContents
from .archive.blob import patch_spans
from .errors import CorruptArchiveError, FormatError
from .patches import compact_faces, mesh_patches, partition
from .pca import reconstruct
from .pca.storage import decode_columns
from .predict import coding_slots, coefficients_from_residuals, plan_for
from .tasks import patch_task, patch_to_scratch_task, serial_map


def stored_basis(contents: ArchiveContents) -> tuple[np.ndarray, np.ndarray]:
    """The basis (3F, N) and mean (3F,) as float64, whichever way they are stored."""
    h = contents.header
    rows = 3 * h["frames"]
    if h["basis_codec"] == "quantized":
        basis = decode_columns(contents.streams["basis"], rows, h["basis_size"], "basis")
        mean = decode_columns(contents.streams["mean"], rows, 1, "mean")[:, 0] if h["mean"] else np.zeros(rows)
        return basis, mean
    basis = contents.basis.astype(np.float64)
    mean = contents.mean.astype(np.float64) if contents.mean is not None else np.zeros(rows)
    return basis, mean


def _where(contents: ArchiveContents) -> str:
    return contents.path or "archive"


def _coefficients_v1(contents: ArchiveContents) -> tuple[np.ndarray, np.ndarray]:
    """Quantized coefficients (V, N) and faces of a version-1 archive (one traversal)."""
    h = contents.header
    n_vertices, n = h["vertices"], h["basis_size"]
    decoded, d2o = _decoded_mesh(contents)
    try:
        slot_of_decoded, original_of_slot = coding_slots(d2o, n_vertices)
    except ValueError as exc:
        raise CorruptArchiveError(f"{_where(contents)}: stream 'order': {exc}") from None
    plan = plan_for(h["predictor"], decoded, slot_of_decoded, n_vertices)
    residuals = entropy.decode_residual_matrix(contents.streams["residuals"], n_vertices, n)
    quantized = np.empty((n_vertices, n), dtype=np.int64)
    quantized[original_of_slot] = coefficients_from_residuals(residuals, plan)
    return quantized, connectivity.restore_faces(decoded, d2o)


def _decoded_mesh(contents: ArchiveContents):
    """The decoded connectivity and ``decoded_to_original`` of the archive's whole-mesh streams
    (versions 1 and 5)."""
    version = contents.header["format_version"]
    decoded = connectivity.decode_connectivity(contents.streams["connectivity"], version)
    order = connectivity.decode_vertex_order(contents.streams["order"], decoded, contents.header["vertices"],
                                             format_version=version)
    return decoded, order


def _mesh_v5(contents: ArchiveContents) -> tuple[np.ndarray, list]:
    """Version 5: the mesh's faces, and every patch's (faces, owned ids) from their partition."""
    h = contents.header
    faces = connectivity.restore_faces(*_decoded_mesh(contents))
    _check_triangles(contents, faces)
    parts = partition(h["vertices"], faces, h["chunk_vertices"])
    if parts.n_patches != h["patches"]:
        raise CorruptArchiveError(f"{_where(contents)}: the mesh cuts into {parts.n_patches} patches of at most "
                                  f"{h['chunk_vertices']} vertices, the header says {h['patches']}")
    faces = compact_faces(faces, h["vertices"])
    return faces, mesh_patches(parts, faces)


def _blob_refs(contents: ArchiveContents) -> list:
    """What each patch task gets to find its blob."""
    h = contents.header
    if h["format_version"] == 2:
        blob = contents.streams["patches"]
        spans = patch_spans(contents.streams["patch_index"], h["patches"], len(blob), _where(contents))
        return [blob[o:o + length] for o, length in spans]
    patches = contents.patches
    if isinstance(patches, list):
        return patches
    return [(patches, p) for p in range(len(patches))]


def _check_vertex_count(contents: ArchiveContents, refs: list) -> None:
    """Refuse a header whose vertex count the patch blobs cannot hold, before anything is
    allocated for it: every vertex is owned by a patch, whose residual stream codes N values a
    vertex, at most entropy.INTS_PER_BYTE a byte."""
    h = contents.header
    stored = sum(len(ref) if isinstance(ref, bytes) else ref[0].lengths[ref[1]] for ref in refs)
    if h["vertices"] * h["basis_size"] > entropy.INTS_PER_BYTE * stored:
        raise CorruptArchiveError(f"{_where(contents)}: the header's {h['vertices']} vertices of "
                                  f"{h['basis_size']} coefficients do not fit in {stored} bytes of patches")


def _patch_items(contents: ArchiveContents) -> tuple[list, np.ndarray | None]:
    """One :func:`patch_task` item per patch, and (version 5) the mesh's faces."""
    h = contents.header
    refs = _blob_refs(contents)
    _check_vertex_count(contents, refs)
    faces, mesh = _mesh_v5(contents) if h["format_version"] >= 5 else (None, None)
    # The patch index lists header["patches"] blobs, and the mesh cuts into as many patches.
    fields = (h["format_version"], h["vertices"], h["basis_size"], h["predictor"])
    items = [(ref, *fields, f"{_where(contents)}: patch {p}", *(mesh[p] if mesh is not None else ()))
             for p, ref in enumerate(refs)]
    return items, faces


def _joined_faces(contents: ArchiveContents, faces: list) -> np.ndarray:
    """The patches' faces together, checked against the header's triangle count."""
    joined = np.concatenate(faces) if faces else np.zeros((0, 3), np.int64)
    _check_triangles(contents, joined)
    return joined


def _check_triangles(contents: ArchiveContents, faces: np.ndarray) -> None:
    if len(faces) != contents.header["triangles"]:
        raise CorruptArchiveError(f"{_where(contents)}: the connectivity gives {len(faces)} triangles, "
                                  f"header says {contents.header['triangles']}")


#: Patch blobs decoded at a time (about this many vertices' results held at once).
DECODE_GROUP_VERTICES = 262_144


def _coefficients_patched(contents: ArchiveContents, map_fn=serial_map,
                          scaled: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Coefficients (V, N) and faces of a patched (version 2 to 5) archive, decoded in groups of
    patches so that only one group's results are held besides the (V, N) array: quantized
    integers (int32 unless some value needs more), or with ``scaled`` float32 values times the
    step."""
    h = contents.header
    n_vertices, n = h["vertices"], h["basis_size"]
    items, mesh_faces = _patch_items(contents)  # first: it checks the vertex count
    coefficients = np.empty((n_vertices, n), dtype=np.float32 if scaled else np.int32)
    seen = np.zeros(n_vertices, dtype=bool)
    faces = []
    per_group = max(1, DECODE_GROUP_VERTICES // max(h["chunk_vertices"], 1))
    for first in range(0, len(items), per_group):
        group = items[first:first + per_group]
        # A version-5 item ends with the ids its patch owns; older ones do not say.
        owned = sum(len(item[-1]) for item in group) if h["format_version"] >= 5 else None
        decoded = map_fn(patch_task, group, stage="patch decoding", vertices=owned)
        for p, patch in enumerate(decoded, start=first):
            if seen[patch.owned].any():
                raise CorruptArchiveError(f"{_where(contents)}: patch {p}: owns a vertex another patch owns")
            seen[patch.owned] = True
            if scaled:
                coefficients[patch.owned] = patch.quantized * h["step"]
            else:
                if coefficients.dtype == np.int32 and patch.quantized.size and np.abs(patch.quantized).max() >= 2 ** 31:
                    coefficients = coefficients.astype(np.int64)
                coefficients[patch.owned] = patch.quantized
            faces.append(compact_faces(patch.faces, n_vertices))
        items[first:first + per_group] = [None] * len(items[first:first + per_group])
    if not seen.all():
        raise CorruptArchiveError(f"{_where(contents)}: vertex {int(np.argmin(seen))} belongs to no patch")
    return coefficients, mesh_faces if mesh_faces is not None else _joined_faces(contents, faces)


def decode_to_scratch(contents: ArchiveContents, map_fn, scratch, block: int):
    """Decode a patched archive's patches into ``scratch`` (a CoefficientScratch), as
    :func:`block_coefficients` reads them back ``block`` vertices at a time, so that no process
    holds the (V, N) coefficients. Returns (counts (patches, blocks), itemsizes, faces)."""
    n_blocks = -(-contents.header["vertices"] // block)
    items, mesh_faces = _patch_items(contents)
    items = [(scratch, p, block, n_blocks, *item) for p, item in enumerate(items)]
    results = map_fn(patch_to_scratch_task, items, stage="patch decoding", vertices=contents.header["vertices"])
    faces = mesh_faces if mesh_faces is not None else _joined_faces(contents, [f for _, _, f in results])
    counts = np.stack([c for c, _, _ in results])
    return counts, np.array([size for _, size, _ in results], dtype=np.int64), faces


def block_coefficients(contents: ArchiveContents, scratch, counts, itemsizes, c: int, block: int) -> np.ndarray:
    """float32 coefficients (quantized x step) of vertices ``c * block`` onward (one block), read
    from what :func:`decode_to_scratch` wrote; checks every vertex is owned exactly once."""
    h = contents.header
    start, stop = c * block, min(h["vertices"], (c + 1) * block)
    rows = scratch.read(c, counts, itemsizes, h["basis_size"] + 1)
    local = rows[:, 0] - start
    owners = np.bincount(local, minlength=stop - start)  # ids lie in the block: the scratch sorted them so
    if np.any(owners != 1):
        bad = int(np.flatnonzero(owners != 1)[0])
        raise CorruptArchiveError(f"{_where(contents)}: vertex {start + bad} is owned by {int(owners[bad])} "
                                  f"patches, not one")
    out = np.empty((stop - start, h["basis_size"]), dtype=np.float32)
    out[local] = rows[:, 1:] * h["step"]
    return out


def frame_range(frames: int, selection: tuple[int, int] | None) -> tuple[int, int]:
    """Validated [start, stop) of a frame selection (None: every frame)."""
    if selection is None:
        return 0, frames
    start, stop = selection
    if not (0 <= start < stop <= frames):
        raise FormatError(f"frames {start}:{stop} outside the archive's 0:{frames}")
    return start, stop


def coefficients(contents: ArchiveContents, map_fn=serial_map, scaled: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Coefficients (V, N) in original vertex order, and the faces (T, 3).

    Quantized integers, or with ``scaled`` float32 values (quantized x step: what the trajectories
    are rebuilt from; their rounding, 1e-7 relative, is far below the step). ``map_fn(function,
    items)`` runs the per-patch decoding (serially by default)."""
    h = contents.header
    if h["format_version"] != 1:
        return _coefficients_patched(contents, map_fn, scaled)
    quantized, faces = _coefficients_v1(contents)
    _check_triangles(contents, faces)
    if scaled:
        quantized = (quantized * h["step"]).astype(np.float32)
    return quantized, faces


def decode(contents: ArchiveContents, frames: tuple[int, int] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Decompress archive contents.

    Parameters
    ----------
    contents : ArchiveContents
    frames : (start, stop) to decode only frames start..stop-1; None for all

    Returns
    -------
    vertices : (F', V, 3) float32 in the input's vertex order
    faces : (T, 3) int64, the input's faces (orientation kept, canonical order)
    """
    h = contents.header
    start, stop = frame_range(h["frames"], frames)
    quantized, faces = coefficients(contents)
    basis, mean = stored_basis(contents)
    rows = slice(3 * start, 3 * stop)
    vertices = reconstruct(quantized * h["step"], basis[rows], mean[rows])
    return vertices, faces
