"""The compress job: any input (npz, OBJ/PLY frames, PC2/MDD with a faces mesh, trajectory store)
read chunk by chunk, the encoder's passes run as dask tasks, each patch task writing its own part
of the archive, the header written last."""

from __future__ import annotations

from pathlib import Path

from coddyac_batch.api import inspect_archive, refuse_existing
from coddyac_batch.archive import ArchiveBuilder
from coddyac_batch.codec.encoder import encode_source, job_footprint
from coddyac_batch.codec.settings import Settings
from coddyac_batch.errors import OutputExistsError
from coddyac_batch.io import open_source
from coddyac_batch.storage.atomic import publish_directory, remove_stale_temporaries
from coddyac_batch.storage.remote import exists, is_url, local_form, remove_location

from .resume import finish, input_fingerprint, job_lock, resumable, staging_directory, work_directory
from .scheduler import cluster_address, dask_map, require_fit


def compress(source_path, archive, settings: Settings = Settings(), faces=None, overwrite: bool = False,
             address: str | None = None, workers: int | None = None, quiet: bool = True,
             storage_options: dict | None = None, input_options: dict | None = None) -> dict:
    """Compress ``source_path`` into ``archive`` (either may be an fsspec URL, opened with
    ``storage_options``); returns the archive's inspect summary. ``input_options``: the
    keywords of :func:`~coddyac_batch.io.open_source` that pick what a USD or glTF file holds
    (``prim``, ``animation``, ``mesh``, ``fps``).

    A local archive is built in the job's work directory beside it (where a rerun of a killed
    job finds the finished tasks) and renamed into place at the end; the job holds the work
    directory's lock throughout (:func:`~pipelines.resume.job_lock`), so a second job on the same
    output stops at once with OutputBusyError. A URL archive is written in place (an object store
    cannot rename), any old one deleted first, and unlocked: object stores have no locks. In both,
    the header is written last, so a partial archive never opens as complete."""
    archive = local_form(archive)
    if is_url(archive):
        if exists(archive, storage_options):
            if not overwrite:
                raise OutputExistsError(f"{archive}: output exists (use --overwrite to replace it)")
            remove_location(archive, storage_options)
        builder = ArchiveBuilder(archive, storage_options)
        with open_source(source_path, faces=faces, storage_options=storage_options, **(input_options or {})) \
                as source, dask_map(address, workers, quiet) as map_fn:
            require_fit(map_fn, job_footprint(source, settings))
            result = encode_source(source, settings, map_fn, builder, _segments_at_once(address))
        builder.finish(result.contents)
        return inspect_archive(archive, storage_options)
    archive = Path(archive)
    refuse_existing(archive, overwrite)
    workdir = work_directory(archive)
    with job_lock(workdir, archive):
        refuse_existing(archive, overwrite)  # again: the job that held the lock may have made it
        remove_stale_temporaries(archive)
        # The options choose what is read (a clip, a prim): a rerun with others is another input.
        fingerprint = input_fingerprint(source_path) + (f"|{sorted(input_options.items())}" if input_options else "")
        builder = ArchiveBuilder(staging_directory(workdir, fingerprint, settings))
        with open_source(source_path, faces=faces, storage_options=storage_options, **(input_options or {})) \
                as source, dask_map(address, workers, quiet) as map_fn:
            require_fit(map_fn, job_footprint(source, settings))
            result = encode_source(source, settings, resumable(map_fn, fingerprint, workdir), builder,
                                   _segments_at_once(address))
        builder.finish(result.contents)
        publish_directory(builder.root, archive, overwrite=overwrite)
        finish(workdir)
    return inspect_archive(archive)


#: Temporal segments coded side by side on a cluster, whose workers then take several segments'
#: tasks while the driver chooses one's N and q (the driver holds that many segments' rate
#: controls). A local pool codes one at a time: its cores are the driver's, already busy.
SEGMENTS_ON_A_CLUSTER = 4


def _segments_at_once(address: str | None) -> int:
    return SEGMENTS_ON_A_CLUSTER if cluster_address(address) else 1
