"""File-level operations shared by the command line and the pipelines: what an archive or a
trajectory store holds, and refusing an existing output (compressing is the compress job's,
pipelines/compress.py)."""

from __future__ import annotations

import json
from pathlib import Path

from coddyac_batch.archive import read_archive, stored_bits
from coddyac_batch.archive.description import compact_description
from coddyac_batch.archive.format import header_cells, layout_of, segment_header, version_field
from coddyac_batch.errors import OutputExistsError


def refuse_existing(path: Path, overwrite: bool) -> None:
    if path.exists() and not overwrite:
        raise OutputExistsError(f"{path}: output exists (use --overwrite to replace it)")


def inspect_archive(archive, storage_options: dict | None = None) -> dict:
    """What an archive holds and what it cost, from its header and its stored sizes."""
    contents = read_archive(archive, storage_options)
    h = contents.header
    bits = stored_bits(archive, storage_options, contents)
    segments = _segments(h)
    # The one segment's, or (segmented versions) the first's: every segment's are in "segments".
    first = segment_header(h, 0) if layout_of(h).has("segments") else h
    cells = header_cells(first)
    vertex_frames = max(h["vertices"] * h["frames"], 1)
    return {
        "path": str(archive),
        "format_version": h["format_version"],
        "profile": h["profile"],
        "frames": h["frames"],
        "vertices": h["vertices"],
        # Versions 12 to 15 (--any-order): "traversal", the vertices numbered as the decoder
        # restores them; "input" otherwise.
        "vertex_order": version_field(h, "vertex_order", "input"),
        "triangles": h["triangles"],
        # Versions 9 and 10: the input's polygons (None: triangles only) and their stream's bits.
        "polygons": version_field(h, "polygons", None),
        "polygon_bits": bits["polygons"],
        "basis_size": h["basis_size"],
        # One step where the archive has one basis; every cell's own otherwise.
        "step": cells[0].step if len(cells) == 1 else None,
        "cells": [{"patches": c.patches, "basis_size": c.basis_size, "step": c.step} for c in cells],
        "basis_codec": h["basis_codec"],
        "predictor": first["predictor"],
        # Version 1 has neither field: one patch of every vertex.
        "patches": version_field(h, "patches", 1),
        "chunk_vertices": version_field(first, "chunk_vertices", h["vertices"]),
        "segments": segments,
        "ghost_vertices": bits["ghost_vertices"],
        "bits": {k: bits[k] for k in ("basis", "mean", "residuals", "connectivity", "order", "other")},
        "total_bits": bits["total"],
        "bpvf": bits["total"] / vertex_frames,
        "connectivity_bits_per_triangle": bits["connectivity"] / max(h["triangles"], 1),
        "kg": h["error"]["kg"],
        "mse": h["error"]["mse"],
        "max_error": h["error"]["max_error"],
        "target": h.get("target"),
        # What a USD or glTF input said of itself (timing, file, prim, clip), uniform time lists
        # as {start, step, count}; None for the other inputs.
        "source": None if contents.description is None else compact_description(contents.description),
    }


def _segments(h: dict) -> list[dict]:
    """Each temporal segment's frames and coding (one of every frame in a version without them)."""
    if layout_of(h).has("segments"):
        views, firsts = [segment_header(h, k) for k in range(len(h["segments"]))], [e["first"] for e in h["segments"]]
    else:
        views, firsts = [h], [0]
    return [{"first": first, "frames": v["frames"], "patches": version_field(v, "patches", 1),
             "predictor": v["predictor"],
             "cells": [{"patches": c.patches, "basis_size": c.basis_size, "step": c.step} for c in header_cells(v)]}
            for first, v in zip(firsts, views)]


def inspect_store(path) -> dict:
    """What a trajectory store (made by ``coddyac ingest``) holds."""
    from coddyac_batch.io import StoreSource
    with StoreSource(path) as store:
        on_disk = sum(p.stat().st_size for p in Path(path).rglob("*") if p.is_file())
        return {"path": str(path), "kind": "trajectory store", "frames": store.n_frames,
                "vertices": store.n_vertices, "triangles": store.n_faces,
                "chunk_vertices": store.chunk_vertices, "chunk_frames": store.chunk_frames,
                "store_version": store.version, "bytes": on_disk,
                "bits_per_vertex_frame": 8 * on_disk / max(store.n_vertices * store.n_frames, 1)}


def inspect_path(path, storage_options: dict | None = None) -> dict:
    """:func:`inspect_store` for a trajectory store, else :func:`inspect_archive`."""
    from coddyac_batch.io.store.layout import STORE_ATTRIBUTE
    from coddyac_batch.storage.remote import is_url
    if is_url(path):
        return inspect_archive(path, storage_options)
    meta = Path(path) / "zarr.json"
    try:
        is_store = STORE_ATTRIBUTE in (json.loads(meta.read_text()).get("attributes") or {})
    except (OSError, ValueError, AttributeError):
        is_store = False
    return inspect_store(path) if is_store else inspect_archive(path)
