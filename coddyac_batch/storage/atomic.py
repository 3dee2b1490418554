"""Write-to-temporary-then-rename helpers shared by the writers.

An output is only ever seen under its final name once it is complete: files and directories are
built under a hidden temporary sibling name (``.NAME.PID-XXXX.tmp``, same directory, hence same
file system, so the rename is atomic) and renamed into place at the end.  A write that fails or
is interrupted removes its temporary; one killed outright leaves only a hidden ``*.tmp`` entry,
which no reader takes for an output, and which the next write of the same output removes once
the process that made it (the PID in its name) is gone: a rerun starts cleanly.
"""

from __future__ import annotations

import contextlib
import os
import secrets
import shutil
from collections.abc import Iterator
from pathlib import Path

from coddyac_batch.errors import OutputExistsError

__all__ = ["atomic_file", "atomic_directory", "make_temporary_directory", "prepare_file", "prepare_output",
           "publish_directory", "publish_file", "remove_stale_temporaries", "scratch_directory"]


def prepare_output(path: Path, overwrite: bool) -> None:
    """Refuse an existing ``path`` unless ``overwrite``; make its folder; clear temporaries a
    killed writer of it left (:func:`remove_stale_temporaries`)."""
    if os.path.lexists(path) and not overwrite:
        raise OutputExistsError(f"{path}: output exists (pass overwrite=True to replace it)")
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(path)


def _temporary_name(path: Path, suffix: str) -> Path:
    return path.parent / f".{path.name}.{os.getpid()}-{secrets.token_hex(6)}{suffix}"


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_stale_temporaries(path: str | os.PathLike) -> list[Path]:
    """Remove the temporaries of ``path`` left by writers that were killed; returns them."""
    path = Path(path)
    removed = []
    prefix = f".{path.name}."
    try:
        entries = list(path.parent.iterdir())
    except OSError:
        return removed
    for entry in entries:
        name = entry.name
        if not (name.startswith(prefix) and name.endswith((".tmp", ".old"))):
            continue
        pid_text = name[len(prefix):].split("-", 1)[0]
        if not pid_text.isdigit() or _alive(int(pid_text)):
            continue
        if entry.is_dir() and not entry.is_symlink():
            shutil.rmtree(entry, ignore_errors=True)
        else:
            with contextlib.suppress(OSError):
                entry.unlink()
        removed.append(entry)
    return removed


def _make_temporary_file(path: Path) -> tuple[int, Path]:
    # Not tempfile.mkstemp: its 0o600 mode would be kept by the renamed output; os.open with
    # 0o666 gives the permissions of an ordinary new file (the umask applies).
    while True:
        tmp = _temporary_name(path, ".tmp")
        try:
            return os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666), tmp
        except FileExistsError:
            continue


def make_temporary_directory(path: Path, suffix: str) -> Path:
    """A new, empty directory beside ``path``, named after it and this process (the name
    :func:`remove_stale_temporaries` recognises)."""
    # Not tempfile.mkdtemp, for the same reason (0o700).
    while True:
        tmp = _temporary_name(path, suffix)
        try:
            os.mkdir(tmp, 0o777)
            return tmp
        except FileExistsError:
            continue


def _fsync_dir(directory: Path) -> None:
    # Makes the rename durable; not every platform / file system allows opening a directory.
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_file(path: str | os.PathLike, *, overwrite: bool = False) -> Iterator:
    """Open a temporary binary file that becomes ``path`` when the block ends without error.

    Raises
    ------
    OutputExistsError
        ``path`` exists and ``overwrite`` is false (checked before anything is written).
    """
    path = Path(path)
    prepare_file(path, overwrite)
    fd, tmp = _make_temporary_file(path)
    try:
        with os.fdopen(fd, "wb") as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        publish_file(tmp, path, overwrite=overwrite)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


def prepare_file(path: Path, overwrite: bool) -> None:
    """Check, before anything is written, that a file may be written at ``path``.

    Raises
    ------
    OutputExistsError
        ``path`` exists and ``overwrite`` is false, or it is a directory.
    """
    prepare_output(path, overwrite)
    if os.path.isdir(path):
        raise OutputExistsError(f"{path}: output exists and is a directory, not a file")


def publish_file(built: Path, path: Path, *, overwrite: bool = False) -> None:
    """Rename the finished file ``built`` (already on disk: the caller has synced it; same file
    system) to ``path``, and sync the directory.

    Raises
    ------
    OutputExistsError
        ``path`` appeared meanwhile and ``overwrite`` is false.
    """
    if not overwrite and os.path.lexists(path):
        raise OutputExistsError(f"{path}: output appeared while it was being written")
    os.replace(built, path)
    _fsync_dir(path.parent)


@contextlib.contextmanager
def atomic_directory(path: str | os.PathLike, *, overwrite: bool = False) -> Iterator[Path]:
    """Yield a temporary directory that becomes ``path`` when the block ends without error
    (:func:`publish_directory`).

    Raises
    ------
    OutputExistsError
        ``path`` exists and ``overwrite`` is false (checked before anything is written).
    """
    path = Path(path)
    prepare_output(path, overwrite)
    tmp = make_temporary_directory(path, ".tmp")
    try:
        yield tmp
        publish_directory(tmp, path, overwrite=overwrite)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def publish_directory(built: str | os.PathLike, path: str | os.PathLike, *, overwrite: bool = False) -> None:
    """Rename the finished directory ``built`` (on the same file system) to ``path``.

    With ``overwrite``, an existing ``path`` is renamed aside just before the new directory is
    renamed in, and deleted after: ``path`` is the old output, briefly absent, or the new one,
    never a partial one. Should the second rename fail, the old output is put back.

    Raises
    ------
    OutputExistsError
        ``path`` exists and ``overwrite`` is false.
    """
    built, path = Path(built), Path(path)
    old = None
    if os.path.lexists(path):
        if not overwrite:
            raise OutputExistsError(f"{path}: output appeared while it was being written")
        old = _temporary_name(path, ".old")
        os.rename(path, old)
    try:
        os.rename(built, path)
    except BaseException:
        if old is not None:
            os.rename(old, path)
        raise
    _fsync_dir(path.parent)
    if old is not None:
        if old.is_dir() and not old.is_symlink():
            shutil.rmtree(old, ignore_errors=True)
        else:
            with contextlib.suppress(OSError):
                old.unlink()


@contextlib.contextmanager
def scratch_directory(path: str | os.PathLike) -> Iterator[Path]:
    """A hidden temporary directory beside ``path`` (same file system, so workers that see the
    output see it too), removed when the block ends; one a killed job left is removed by the
    next write of ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(path)
    tmp = make_temporary_directory(path, ".tmp")
    try:
        yield tmp
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
