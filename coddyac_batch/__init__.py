"""coddyac-batch: compression of animated triangle meshes (CoDDyaC). Programs open an archive
with :func:`open_archive`; the batch jobs are in ``pipelines``."""


def _installed_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("coddyac-batch")
    except PackageNotFoundError:  # a source tree that was never installed
        return "0+unknown"


def __getattr__(name):
    # Imported on first use: the command line imports this package and must start quickly
    # (importlib.metadata alone is 35 ms).
    if name == "__version__":
        globals()["__version__"] = _installed_version()
        return globals()["__version__"]
    if name in ("open_archive", "OpenArchive"):
        from coddyac_batch.codec import random_access
        return getattr(random_access, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["OpenArchive", "__version__", "open_archive"]
