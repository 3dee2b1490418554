"""fsspec URLs (``file://``, ``s3://`` ...) for trajectory stores and archives.

Local paths keep their atomic rename. A remote archive is written in place by the job's tasks
(archive/writer.py), its root ``zarr.json`` (the header) last; a remote trajectory store is
written locally first and then uploaded, every file but the group's ``zarr.json`` first. Either
way an interrupted job never leaves something that looks complete.

Every read and write of archives, stores and scratches goes through :func:`storage_call`: a
failure of the storage itself (an I/O error, a timeout, a lost connection, a 5xx answer) is
retried a few times, then raised as :class:`~coddyac_batch.errors.StorageError`, so that it is
never taken for bad bytes (a corrupt archive) or for something missing.
"""

from __future__ import annotations

import errno
import functools
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

from coddyac_batch.errors import CoddyacError, InputError, OutputExistsError, StorageError

#: Pauses (seconds) before the second, third and fourth try of a storage operation that failed
#: in a way that may pass: 4 tries over 3.5 s. It comes on top of the retries s3fs and botocore
#: make of each request themselves, and keeps a job that the storage has really failed short.
STORAGE_RETRY_DELAYS = (0.5, 1.0, 2.0)

#: Failures that say something is missing or present: the caller's business (an incomplete
#: archive, a missing input, an existing output), not a failure of the storage.
_NOT_STORAGE = (FileNotFoundError, NotADirectoryError, IsADirectoryError, FileExistsError)

#: errno values that a retry does not change: the storage refuses, it has not failed.
_PERMANENT_ERRNOS = frozenset({errno.EACCES, errno.EPERM, errno.EROFS, errno.ENOSPC, errno.EDQUOT})


def _client_error_types() -> tuple[type, ...]:
    """The exception bases of HTTP and object-store clients that do not derive from OSError
    (http.client's, aiohttp's, botocore's); of those clients only the ones already imported,
    since the others cannot have raised anything (and importing http.client costs 0.01-0.03 s of
    every command)."""
    found = []
    for module, names in (("http.client", ("HTTPException",)), ("aiohttp", ("ClientError",)),
                          ("botocore.exceptions", ("BotoCoreError", "ClientError")),
                          ("botocore.parsers", ("ResponseParserError",))):
        loaded = sys.modules.get(module)
        found += [getattr(loaded, name) for name in names if hasattr(loaded, name)]
    return tuple(found)


def storage_failure(exc: BaseException) -> bool:
    """Whether ``exc`` says the storage failed (an I/O error, a timeout, a lost connection, a
    server error, a refused access) rather than that the data are bad or something is missing."""
    return isinstance(exc, (OSError, *_client_error_types())) and not isinstance(exc, _NOT_STORAGE)


def _may_pass(exc: BaseException) -> bool:
    return not isinstance(exc, PermissionError) and getattr(exc, "errno", None) not in _PERMANENT_ERRNOS


def _storage_message(location, part: str, exc: BaseException, tries: int) -> str:
    detail = " ".join(f"{type(exc).__name__}: {exc}".split())  # foreign messages may wrap
    if not _may_pass(exc):
        return f"{location}: {part}: the storage refused ({detail})"
    return f"{location}: {part}: the storage failed {tries} times ({detail}); retry later"


def storage_call(operation, location, part: str, otherwise=None):
    """``operation()``, tried again after a failure of the storage that may pass.

    Parameters
    ----------
    operation : callable
        Takes no argument; it must be safe to repeat (a read, or a write of whole objects).
    location : str or path-like
        The URL or path it reads or writes, for the message.
    part : str
        What of it, for the message (``"patch 3"``, ``"writing patch 3"``).
    otherwise : callable, optional
        Exception -> exception: what any other failure means (bad bytes, for instance); by
        default such a failure propagates. Errors of this library always propagate as they are.

    Returns
    -------
    What ``operation`` returns.

    Raises
    ------
    StorageError
        The storage still fails after ``len(STORAGE_RETRY_DELAYS) + 1`` tries, or refuses
        outright (permission, read-only, full: not retried).
    """
    for tries, pause in enumerate((*STORAGE_RETRY_DELAYS, None), start=1):
        try:
            return operation()
        except CoddyacError:
            raise
        except Exception as exc:
            if not storage_failure(exc):
                if otherwise is None:
                    raise
                raise otherwise(exc) from None
            if pause is None or not _may_pass(exc):
                raise StorageError(_storage_message(location, part, exc, tries)) from exc
        time.sleep(pause)


def is_url(location) -> bool:
    return "://" in os.fspath(location) if isinstance(location, (str, os.PathLike)) else False


def filesystem(url: str, storage_options: dict | None = None):
    """(fsspec filesystem, path within it) of ``url``."""
    import fsspec
    try:
        return fsspec.core.url_to_fs(url, **(storage_options or {}))
    except (ImportError, ValueError) as exc:
        raise InputError(f"{url}: cannot open this URL ({exc})") from None


def url_options(location, storage_options: dict | None) -> dict | None:
    """The fsspec options a location needs: ``storage_options`` for a URL, none for a path."""
    return storage_options if is_url(location) else None


def local_form(location):
    """``file://`` URLs as plain paths (they can be renamed into place); anything else as it is."""
    text = os.fspath(location) if isinstance(location, (str, os.PathLike)) else location
    if isinstance(text, str) and text.startswith("file://"):
        return Path(text[len("file://"):])
    return location


def exists(location, storage_options: dict | None = None) -> bool:
    if not is_url(location):
        return storage_call(Path(location).exists, location, "looking it up")
    fs, root = filesystem(os.fspath(location), storage_options)
    return storage_call(functools.partial(fs.exists, root), location, "looking it up")


def remove_location(location, storage_options: dict | None = None) -> None:
    """Delete everything under a URL or local directory (nothing when it does not exist)."""
    if not is_url(location):
        shutil.rmtree(location, ignore_errors=True)
        return
    fs, root = filesystem(os.fspath(location), storage_options)
    # Repeatable: a retry deletes what the failed try left.
    storage_call(lambda: fs.exists(root) and fs.rm(root, recursive=True), location, "deleting it")


def sizes(url: str, storage_options: dict | None = None) -> dict[str, int]:
    """Byte size of every object under ``url``, by path relative to it."""
    fs, root = filesystem(url, storage_options)
    found = storage_call(functools.partial(fs.find, root, detail=True), url, "listing its objects")
    return {name[len(root):].lstrip("/"): int(info["size"]) for name, info in found.items()}


def upload_directory(local: Path, url: str, storage_options: dict | None = None,
                     overwrite: bool = False) -> None:
    """Copy a local archive directory to ``url``, the root ``zarr.json`` last."""
    if exists(url, storage_options):
        if not overwrite:
            raise OutputExistsError(f"{url}: output exists (use --overwrite to replace it)")
        remove_location(url, storage_options)
    fs, root = filesystem(url, storage_options)
    files = sorted(p for p in local.rglob("*") if p.is_file())
    last = local / "zarr.json"
    for path in [p for p in files if p != last] + [last]:
        name = path.relative_to(local).as_posix()
        target = f"{root}/{name}"
        fs.makedirs(target.rsplit("/", 1)[0], exist_ok=True)  # a no-op on object stores
        storage_call(functools.partial(fs.put_file, str(path), target), url, f"uploading {name}")


class LocalStaging:
    """A local temporary directory for an output that ends up at a URL."""

    def __enter__(self) -> Path:
        self.dir = Path(tempfile.mkdtemp(prefix="coddyac-"))
        return self.dir / "out.zarr"

    def __exit__(self, *exc) -> None:
        shutil.rmtree(self.dir, ignore_errors=True)
