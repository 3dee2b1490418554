"""The ingest job: any input into a chunked zarr trajectory store (docs/format/store.md), chunk
by chunk, so that later jobs read it by vertex ranges."""

from __future__ import annotations

from coddyac_batch.io import open_source, write_store


def ingest(source_path, store_path, faces=None, chunk_vertices: int = 8192, overwrite: bool = False) -> dict:
    """Write ``source_path`` as a trajectory store; returns its shape."""
    with open_source(source_path, faces=faces) as source:
        write_store(store_path, source, chunk_vertices=chunk_vertices, overwrite=overwrite)
        return {"path": str(store_path), "frames": source.n_frames, "vertices": source.n_vertices,
                "triangles": source.n_faces, "chunk_vertices": chunk_vertices}
