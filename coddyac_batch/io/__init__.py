"""Reading and writing animations: ``.npz`` archives and directories of OBJ / PLY frames.

:func:`read_animation` and :func:`write_animation` pick the format from the path; the format
modules (:mod:`.npz`, :mod:`.frames`) can be used directly. Inputs are never modified; outputs are
written under a temporary name and renamed into place, so an interrupted write never leaves a
complete-looking output.

The out-of-core path streams inputs too large for memory: :func:`open_source` opens any input
(also ``.pc2`` / ``.mdd`` point caches with ``faces=MESH``, and the trajectory store of
:mod:`.store`) as a :class:`VertexSource` read by vertex ranges; :func:`write_store` ingests one
into a store chunk by chunk; :func:`open_sink` opens an output written block by block.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

from coddyac_batch.errors import InputError
from coddyac_batch.io.animation import Animation
from coddyac_batch.io.frames import FRAME_FORMATS, list_frame_files, read_frames, write_frames
from coddyac_batch.io.npz import read_npz, write_npz
from coddyac_batch.io.sinks import FramesSink, NpzSink, Sink, open_sink
from coddyac_batch.io.sources import (
    DEFAULT_CHUNK_VERTICES,
    AnimationSource,
    VertexSource,
    iter_chunks,
    open_source,
    stat_input,
)
from coddyac_batch.io.pc2 import PC2Info, PC2Source, PC2Writer, read_pc2_header, write_pc2
from coddyac_batch.io.mdd import MDDInfo, MDDSource, MDDWriter, read_mdd_header, write_mdd
from coddyac_batch.io.store import StoreSource, StoreWriter, write_store

__all__ = [
    "Animation",
    "AnimationSource",
    "DEFAULT_CHUNK_VERTICES",
    "FRAME_FORMATS",
    "FramesSink",
    "MDDInfo",
    "MDDSource",
    "MDDWriter",
    "NpzSink",
    "PC2Info",
    "PC2Source",
    "PC2Writer",
    "Sink",
    "StoreSource",
    "StoreWriter",
    "VertexSource",
    "iter_chunks",
    "list_frame_files",
    "open_sink",
    "open_source",
    "read_animation",
    "read_frames",
    "read_mdd_header",
    "read_npz",
    "read_pc2_header",
    "write_animation",
    "write_frames",
    "write_mdd",
    "write_npz",
    "write_pc2",
    "write_store",
]

_KINDS = "expected a .npz file or a directory of .obj or .ply frame files"


def read_animation(path: str | os.PathLike) -> Animation:
    """Read an animation, choosing the reader from what ``path`` is.

    Parameters
    ----------
    path : str or path-like
        A ``.npz`` file (see :func:`read_npz`) or a directory of ``.obj`` or ``.ply`` frame files
        (see :func:`read_frames`).

    Returns
    -------
    Animation

    Raises
    ------
    InputError
        ``path`` does not exist, is of an unknown kind (naming it), or its reader rejects it.
    """
    source, mode = stat_input(path)
    if stat.S_ISDIR(mode):
        return read_frames(source)
    suffix = Path(source).suffix.lower()
    if stat.S_ISREG(mode) and suffix == ".npz":
        return read_npz(source)
    if stat.S_ISREG(mode) and suffix[1:] in FRAME_FORMATS:
        raise InputError(
            f"{source}: a single {suffix} mesh is not an animation; give the directory holding "
            "one such file per frame"
        )
    kind = f"'{suffix}' file" if stat.S_ISREG(mode) and suffix else "input"
    raise InputError(f"{source}: unknown {kind}; {_KINDS}")


def write_animation(
    path: str | os.PathLike,
    animation: Animation,
    fmt: str | None = None,
    *,
    overwrite: bool = False,
) -> None:
    """Write an animation, choosing the format from ``fmt`` or the output path.

    Parameters
    ----------
    path : str or path-like
        Output. With ``fmt=None``: a path ending in ``.npz`` gets an archive (:func:`write_npz`),
        any other path a directory of OBJ frames (:func:`write_frames`).
    animation : Animation
    fmt : {None, "npz", "obj", "ply"}
    overwrite : bool
        Replace an existing output.

    Raises
    ------
    OutputExistsError
        The output exists and ``overwrite`` is false.
    ValueError
        Unknown ``fmt``, or a frame format asked for a path ending in ``.npz``.
    """
    is_npz_path = Path(os.fspath(path)).suffix.lower() == ".npz"
    if fmt is None:
        fmt = "npz" if is_npz_path else "obj"
    fmt = str(fmt).lower()
    if fmt == "npz":
        write_npz(path, animation, overwrite=overwrite)
    elif fmt in FRAME_FORMATS:
        if is_npz_path:
            raise ValueError(
                f"{os.fspath(path)}: format {fmt!r} writes a directory of frames, but the path "
                "ends in .npz"
            )
        write_frames(path, animation, fmt, overwrite=overwrite)
    else:
        raise ValueError(f"unknown animation format {fmt!r}, expected 'npz', 'obj' or 'ply'")
