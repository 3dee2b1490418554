"""What an archive holds, as the writer takes it and the reader gives it back."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class ArchiveContents:
    """Everything an archive holds.

    Attributes
    ----------
    header : dict -- the header fields of docs/FORMAT.md (without ``streams`` and ``checksum``,
        which the writer derives)
    streams : dict name -> bytes: its version's ``layout(v).streams``, plus "basis" and "mean" when the basis
        codec is "quantized"
    basis : (3F, N) float64 or float32 array, or None when the basis is a stream
    mean : (3F,) float32 array, or None when there is no mean or it is a stream
    patches : where the version's patch blobs are rows of an array (feature "patch_rows"): the
        blobs, a list of bytes (in memory), an
        :class:`~coddyac_batch.archive.chunks.ArchivePatches` (read from an archive on demand),
        or None when tasks already wrote them
    description : dict or None -- what the input said of itself (a USD or glTF reader's
        ``metadata``: its timing, file, prim, clip), kept in the attribute ``coddyac_source``
        (:mod:`coddyac_batch.archive.description`)
    """

    header: dict
    streams: dict
    basis: np.ndarray | None = None
    mean: np.ndarray | None = None
    path: str | None = field(default=None, compare=False)
    patches: object = field(default=None, compare=False)
    #: What decoding derives from the streams that several views share (segments: the mesh and
    #: its partitions, the same for every segment), filled by the readers.
    derived: dict = field(default_factory=dict, compare=False, repr=False)
    description: dict | None = None
