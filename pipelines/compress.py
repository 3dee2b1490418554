"""The compress job: any input (npz, OBJ/PLY frames, PC2/MDD with a faces mesh, trajectory store)
read chunk by chunk, the encoder's passes run as dask tasks, the archive written at the end."""

from __future__ import annotations

from pathlib import Path

from coddyac_batch.api import inspect_archive, refuse_existing
from coddyac_batch.archive import write_archive
from coddyac_batch.encoder import encode_source
from coddyac_batch.errors import OutputExistsError
from coddyac_batch.io import open_source
from coddyac_batch.remote import LocalStaging, exists, is_url, upload_directory
from coddyac_batch.settings import Settings

from .resume import finish, input_fingerprint, resumable, work_directory
from .scheduler import dask_map


def compress(source_path, archive, settings: Settings = Settings(), faces=None, overwrite: bool = False,
             address: str | None = None, workers: int | None = None, quiet: bool = True,
             storage_options: dict | None = None) -> dict:
    """Compress ``source_path`` into ``archive`` (either may be an fsspec URL, opened with
    ``storage_options``); returns the archive's inspect summary."""
    remote = is_url(archive)
    if not remote:
        archive = Path(archive)
        refuse_existing(archive, overwrite)
    elif exists(archive, storage_options) and not overwrite:
        raise OutputExistsError(f"{archive}: output exists (use --overwrite to replace it)")
    # Finished tasks are kept beside a local output until the job succeeds: a rerun of a killed
    # job resumes them.
    workdir = None if remote else work_directory(archive)
    with open_source(source_path, faces=faces, storage_options=storage_options) as source, \
            dask_map(address, workers, quiet) as map_fn:
        if workdir is not None:
            map_fn = resumable(map_fn, input_fingerprint(source_path), workdir)
        result = encode_source(source, settings, map_fn)
    if not remote:
        write_archive(archive, result.contents, overwrite=overwrite)
        finish(workdir)
        return inspect_archive(archive)
    with LocalStaging() as local:
        write_archive(local, result.contents)
        upload_directory(local, archive, storage_options, overwrite=overwrite)
    return inspect_archive(archive, storage_options)
