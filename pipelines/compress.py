"""The compress job: any input (npz, OBJ/PLY frames, PC2/MDD with a faces mesh, trajectory store)
read chunk by chunk, the encoder's passes run as dask tasks, the archive written at the end."""

from __future__ import annotations

from pathlib import Path

from coddyac_batch.api import inspect_archive, refuse_existing
from coddyac_batch.archive import write_archive
from coddyac_batch.encoder import encode_source
from coddyac_batch.io import open_source
from coddyac_batch.settings import Settings

from .scheduler import dask_map


def compress(source_path, archive, settings: Settings = Settings(), faces=None, overwrite: bool = False,
             address: str | None = None, workers: int | None = None, quiet: bool = True) -> dict:
    """Compress ``source_path`` into ``archive``; returns the archive's inspect summary."""
    archive = Path(archive)
    refuse_existing(archive, overwrite)
    with open_source(source_path, faces=faces) as source, dask_map(address, workers, quiet) as map_fn:
        result = encode_source(source, settings, map_fn)
    write_archive(archive, result.contents, overwrite=overwrite)
    return inspect_archive(archive)
