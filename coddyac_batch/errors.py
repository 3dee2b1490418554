"""One error tree for the whole library.

Everything the library raises on purpose derives from :class:`CoddyacError`, so a caller
(and the command line) can catch one class and print a one-line message.
"""


class CoddyacError(Exception):
    """Base class of every error raised on purpose by coddyac_batch."""


class InputError(CoddyacError):
    """The input animation is missing, unreadable or invalid (names file, frame, vertex or field)."""


class OutputExistsError(CoddyacError):
    """The output path exists and overwriting was not asked for."""


class OutputKindError(CoddyacError, ValueError):
    """An output path of a kind that is not written (the message names the kinds that are); a
    ValueError too, as every other bad argument of ``io.open_sink``."""


class FormatError(CoddyacError):
    """An archive does not follow docs/FORMAT.md (names the part at fault)."""


class CorruptArchiveError(FormatError):
    """An archive's bytes fail a checksum or a stream does not decode (names the part at fault)."""


class IncompleteArchiveError(FormatError):
    """An archive lacks a part, or was never marked complete."""


class UnsupportedVersionError(FormatError):
    """An archive's format version is newer or unknown to this reader."""


class StorageError(CoddyacError):
    """The storage (a file system or an object store) failed a read or a write: an I/O error, a
    timeout, a lost connection, a server error or a refused access. It says nothing about the
    data; it is raised after the retries of :func:`coddyac_batch.storage.remote.storage_call`, naming the
    location and the part."""


class OutputBusyError(CoddyacError):
    """Another job is writing the same output (names its process and host)."""


class WorkerMemoryError(CoddyacError):
    """A dask cluster's workers cannot run the job: a worker's memory limit is below what one
    task needs (names the task's size and the memory it needs), or every worker stayed paused
    at its limit."""


class TargetError(CoddyacError):
    """The error target asked for (``--target-kg``) cannot be met by this input with these
    settings (names the target and the closest error reached)."""
