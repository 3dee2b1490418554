"""fsspec URLs (``file://``, ``s3://`` ...) for trajectory stores and archives.

Local paths keep their atomic rename. A remote archive is written in place by the job's tasks
(archive/store.py), its root ``zarr.json`` (the header) last; a remote trajectory store is
written locally first and then uploaded, every file but the group's ``zarr.json`` first. Either
way an interrupted job never leaves something that looks complete.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

from .errors import InputError, OutputExistsError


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
        return Path(location).exists()
    fs, root = filesystem(os.fspath(location), storage_options)
    return fs.exists(root)


def remove_location(location, storage_options: dict | None = None) -> None:
    """Delete everything under a URL or local directory (nothing when it does not exist)."""
    if not is_url(location):
        shutil.rmtree(location, ignore_errors=True)
        return
    fs, root = filesystem(os.fspath(location), storage_options)
    if fs.exists(root):
        fs.rm(root, recursive=True)


def sizes(url: str, storage_options: dict | None = None) -> dict[str, int]:
    """Byte size of every object under ``url``, by path relative to it."""
    fs, root = filesystem(url, storage_options)
    found = fs.find(root, detail=True)
    return {name[len(root):].lstrip("/"): int(info["size"]) for name, info in found.items()}


def upload_directory(local: Path, url: str, storage_options: dict | None = None,
                     overwrite: bool = False) -> None:
    """Copy a local archive directory to ``url``, the root ``zarr.json`` last."""
    fs, root = filesystem(url, storage_options)
    if fs.exists(root):
        if not overwrite:
            raise OutputExistsError(f"{url}: output exists (use --overwrite to replace it)")
        fs.rm(root, recursive=True)
    files = sorted(p for p in local.rglob("*") if p.is_file())
    last = local / "zarr.json"
    for path in [p for p in files if p != last] + [last]:
        target = f"{root}/{path.relative_to(local).as_posix()}"
        fs.makedirs(target.rsplit("/", 1)[0], exist_ok=True)  # a no-op on object stores
        fs.put_file(str(path), target)


class LocalStaging:
    """A local temporary directory for an output that ends up at a URL."""

    def __enter__(self) -> Path:
        self.dir = Path(tempfile.mkdtemp(prefix="coddyac-"))
        return self.dir / "out.zarr"

    def __exit__(self, *exc) -> None:
        shutil.rmtree(self.dir, ignore_errors=True)
