"""Choosing the reader or the writer from a path: the one module that knows every kind.

Inputs (:func:`open_source`, every kind read by vertex ranges; :func:`read_animation`, the kinds
read whole into memory):

- ``NAME.pc2`` (:class:`~.pc2.PC2Source`) and ``NAME.mdd`` (:class:`~.mdd.MDDSource`): one seek
  and one read per frame; the faces come from ``faces=MESH``;
- a directory holding ``zarr.json``, the trajectory store (:class:`~.store.StoreSource`): the
  zarr chunks that overlap the range;
- ``NAME.npz`` and directories of OBJ / PLY frames (:class:`~coddyac_batch.io.source.AnimationSource`): read whole
  into memory once (an ``.npz`` cannot be streamed; large frame sequences should be ingested into
  a store);
- ``NAME.glb`` and ``NAME.gltf`` (:class:`~.gltf.GltfSource`): one glTF 2.0 clip evaluated into
  frames in memory (``animation=``, ``mesh=``, ``fps=``; see :mod:`.gltf`);
- ``NAME.usd``, ``.usda``, ``.usdc``, ``.usdz`` (:class:`~.usd.USDSource`): one mesh's time
  samples, one ``Get`` per frame read (``prim=``, ``fps=``; see :mod:`.usd`).

Outputs (:func:`open_sink`, written block by block; :func:`write_animation`, written whole):

- ``NAME.pc2`` (:class:`~.pc2.PC2Writer`) and ``NAME.mdd`` (:class:`~.mdd.MDDWriter`): point
  caches (faces are not stored), ``axis == "frames"``;
- ``NAME.npz`` (:class:`~.npz.NpzSink`): gathered in memory and written at
  :meth:`~coddyac_batch.io.sink.Sink.close` (the input's polygons when given them), ``axis == "frames"``;
- ``NAME.zarr`` (:class:`~.store.StoreWriter`): a trajectory store (docs/format/store.md),
  ``axis == "vertices"``;
- ``NAME.glb`` and ``NAME.gltf`` (:class:`~.gltf.GltfSink`): frame 0 with one morph target per
  frame and a step animation of their weights, gathered in memory, ``axis == "frames"``; a
  ``.gltf`` is JSON text with its buffer in ``NAME.bin`` beside it;
- ``NAME.usd``, ``.usdc``, ``.usda``, ``.usdz`` (:class:`~.usd.USDSink`): the mesh with a time
  sample per frame (the input's polygons and timing when given them), ``axis == "frames"``;
- a path without a suffix, one ending in a path separator, or an existing directory
  (:class:`~.frames.FramesSink`): a directory of OBJ (default) or PLY frame files (the input's
  polygons when given them), ``axis == "frames"``.

Any other suffix is refused (:class:`OutputKindError`, naming the kinds written): ``out.abc``
silently becoming a directory of OBJ frames named ``out.abc`` is never what was meant.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

from coddyac_batch.common.validate import one_line
from coddyac_batch.errors import InputError, OutputKindError
from coddyac_batch.io.animation import Animation
from coddyac_batch.io.frames import FRAME_FORMATS, FramesSink, read_frames, write_frames
from coddyac_batch.io.gltf import GLTF_SUFFIXES, GltfSink, read_gltf
from coddyac_batch.io.mdd import MDDSource, MDDWriter
from coddyac_batch.io.npz import NpzSink, read_npz, write_npz
from coddyac_batch.io.pc2 import PC2Source, PC2Writer
from coddyac_batch.io.sink import Sink
from coddyac_batch.io.source import DEFAULT_CHUNK_VERTICES, AnimationSource, VertexSource
from coddyac_batch.io.store import StoreSource, StoreWriter
from coddyac_batch.io.usd import USD_SUFFIXES, USDSink, USDSource
from coddyac_batch.storage.remote import is_url

__all__ = [
    "OutputKindError",
    "input_kind",
    "open_sink",
    "open_source",
    "read_animation",
    "sink_kind",
    "stat_input",
    "write_animation",
]

# What the "unknown input" message says is expected, by whether the streamed kinds (point caches,
# trajectory stores: open_source only) are accepted.
_EXPECTED = {
    True: "expected a .pc2 or .mdd point cache, a .npz file, a .glb or .gltf file, a .usd, "
          ".usda, .usdc or .usdz file, a trajectory store (a zarr directory) or a directory of "
          ".obj or .ply frame files",
    False: "expected a .npz file or a directory of .obj or .ply frame files",
}

# The input kinds of input_kind, as messages name them.
_INPUT_NAMES = {
    "pc2": "PC2",
    "mdd": "MDD",
    "npz": ".npz file",
    "store": "trajectory store",
    "gltf": "glTF file",
    "usd": "USD file",
    "frames": "directory of frame files",
}

# The input kinds each of open_source's reading options applies to (and how messages name them).
_OPTION_KINDS = {
    "animation": {"gltf": "glTF"},
    "mesh": {"gltf": "glTF"},
    "fps": {"gltf": "glTF", "usd": "USD"},
    "prim": {"usd": "USD"},
}

_SUFFIX_KINDS = {".pc2": "pc2", ".mdd": "mdd", ".npz": "npz", ".zarr": "zarr", ".glb": "glb",
                ".gltf": "gltf", **{suffix: "usd" for suffix in USD_SUFFIXES}}

#: The outputs open_sink writes, as the message refusing another kind lists them.
OUTPUT_KINDS = ("a .npz file, a .pc2 or .mdd point cache, a trajectory store (NAME.zarr), a .usd, "
                ".usda, .usdc or .usdz file, a .glb or .gltf file, or a directory of .obj or .ply "
                "frames (a path without a suffix)")

# Why some kinds people ask for are not written, and what to write instead.
_NOT_WRITTEN = {
    ".abc": "Alembic is not written; write USD instead (NAME.usdc)",
    ".fbx": "FBX is not written; write glTF (NAME.glb) or USD (NAME.usdc) instead",
}


def stat_input(path) -> tuple[str, int]:
    """(path as str, st_mode) of an input, or a one-line InputError naming it."""
    name = os.fspath(path)
    try:
        return name, os.stat(name).st_mode
    except FileNotFoundError:
        raise InputError(f"{name}: no such file or directory") from None
    except OSError as exc:
        raise InputError(f"{name}: cannot access: {one_line(exc.strerror or exc)}") from None


def input_kind(path, streamed: bool = True) -> tuple[str, str]:
    """What a local input is, from its suffix and whether it is a file or a directory.

    Parameters
    ----------
    path : str or path-like
    streamed : bool
        Whether the kinds only :func:`open_source` reads (point caches, glTF files, trajectory
        stores) are recognised; when false (:func:`read_animation`) every directory is a frame
        directory.

    Returns
    -------
    name : str
        ``path`` as a string.
    kind : {"pc2", "mdd", "npz", "gltf", "usd", "store", "frames"}

    Raises
    ------
    InputError
        ``path`` does not exist, is a single OBJ / PLY mesh, or is of an unknown kind; the
        message names it (and, when unknown, what is expected).
    """
    name, mode = stat_input(path)
    suffix = Path(name).suffix.lower()
    if stat.S_ISDIR(mode):
        if streamed and (os.path.exists(os.path.join(name, "zarr.json")) or suffix == ".zarr"):
            return name, "store"
        return name, "frames"
    regular = stat.S_ISREG(mode)
    if regular and (suffix == ".npz" or (streamed and suffix in (".pc2", ".mdd"))):
        return name, suffix[1:]
    if regular and streamed and suffix in GLTF_SUFFIXES:
        return name, "gltf"
    if regular and streamed and suffix in USD_SUFFIXES:
        return name, "usd"
    if regular and suffix[1:] in FRAME_FORMATS:
        hint = " (or use it as --faces of a point cache)" if streamed else ""
        raise InputError(
            f"{name}: a single {suffix} mesh is not an animation; give the directory holding "
            f"one such file per frame{hint}"
        )
    what = f"'{suffix}' file" if regular and suffix else "input"
    raise InputError(f"{name}: unknown {what}; {_EXPECTED[streamed]}")


def read_animation(path: str | os.PathLike) -> Animation:
    """Read an animation, choosing the reader from what ``path`` is.

    Parameters
    ----------
    path : str or path-like
        A ``.npz`` file (see :func:`~.npz.read_npz`) or a directory of ``.obj`` or ``.ply``
        frame files (see :func:`~.frames.read_frames`).

    Returns
    -------
    Animation

    Raises
    ------
    InputError
        ``path`` does not exist, is of an unknown kind (naming it), or its reader rejects it.
    """
    name, kind = input_kind(path, streamed=False)
    return read_npz(name) if kind == "npz" else read_frames(name)


def open_source(
    path: str | os.PathLike, faces=None, storage_options: dict | None = None, *,
    animation=None, mesh=None, fps=None, prim=None,
) -> VertexSource:
    """Open any input as a :class:`~coddyac_batch.io.source.VertexSource`, choosing the reader from the path.

    Parameters
    ----------
    path : str or path-like
        A ``.pc2`` or ``.mdd`` point cache, a trajectory store (a directory holding
        ``zarr.json``, see docs/format/store.md, or an fsspec URL of one), a ``.npz`` file, a
        ``.glb`` or ``.gltf`` file (one clip evaluated into frames in memory, see
        :func:`~.gltf.read_gltf`), a ``.usd``, ``.usda``, ``.usdc`` or ``.usdz`` file (one mesh,
        read frame by frame, see :class:`~.usd.USDSource`), or a directory of ``.obj`` or
        ``.ply`` frames. The ``.npz`` and the frames are read whole into memory (``.npz``
        cannot be streamed; mesh text formats are slow to parse): ingest large frame
        sequences into a store once (:func:`~coddyac_batch.io.store.write_store`) and read that.
    faces : str or path-like, optional
        Required for point caches (which hold no faces), refused for the kinds that carry their
        own: an ``.obj`` or ``.ply`` mesh whose vertices are the cache's points, in the same order.
        An integer ``(T, 3)`` array is also accepted.
    storage_options : dict, optional
        fsspec options of a store URL.
    animation, mesh : str or int, optional
        glTF inputs only: the clip (required when the file has several) and the mesh nodes
        (default all, merged), by name or index.
    fps : float, optional
        glTF inputs only: the frame rate to sample the clip at (default the rate of its key
        times when they lie on a uniform grid, else 30). USD inputs: the frame rate to resample
        the stage's time range at (default the authored time samples, see :mod:`.usd`).
    prim : str, optional
        USD inputs only: the path of the mesh to read (default the only animated one).

    Returns
    -------
    VertexSource
        For a glTF input a :class:`~.gltf.GltfSource`, whose ``metadata`` dict records the rate,
        the times sampled, the file, the clip and the meshes. For a USD input a
        :class:`~.usd.USDSource`, with ``metadata`` (timing, prim, space) and ``polygons``.

    Raises
    ------
    InputError
        Missing or unknown input (naming it), ``faces`` missing for a point cache or given for
        another kind, a reading option given for a kind it does not apply to, or any error of the kind's reader
        (one line, naming the file and field).
    """
    if is_url(path):
        # Only trajectory stores are read through fsspec: they are the chunked, streamable kind.
        name, kind = os.fspath(path), "store"
    else:
        name, kind = input_kind(path)
    options = {"animation": animation, "mesh": mesh, "fps": fps, "prim": prim}
    misplaced = [key for key, value in options.items() if value is not None and kind not in _OPTION_KINDS[key]]
    if misplaced:
        key = misplaced[0]
        raise InputError(f"{name}: {key} applies only to {' and '.join(_OPTION_KINDS[key].values())} inputs, "
                         f"not to a {_INPUT_NAMES[kind]}")
    if kind in ("usd", "gltf") and faces is not None:
        raise InputError(f"{name}: a {_INPUT_NAMES[kind]} carries its own faces; --faces is only for .pc2 and "
                         ".mdd point caches")
    if kind == "usd":
        return USDSource(name, prim=prim, fps=fps)
    if kind == "gltf":
        return read_gltf(name, animation=animation, mesh=mesh, fps=fps)
    if kind in ("pc2", "mdd"):
        if faces is None:
            raise InputError(
                f"{name}: a {_INPUT_NAMES[kind]} point cache holds no faces; give the "
                "connectivity with --faces MESH (an .obj or .ply file with the same vertices)"
            )
        return (PC2Source if kind == "pc2" else MDDSource)(name, faces)
    if faces is not None:
        raise InputError(
            f"{name}: a {_INPUT_NAMES[kind]} carries its own faces; --faces is only for .pc2 and "
            ".mdd point caches"
        )
    if kind == "store":
        return StoreSource(name, storage_options)
    return AnimationSource(read_npz(name) if kind == "npz" else read_frames(name))


def _frames_need_a_directory(name: str, fmt: str, suffix: str) -> ValueError:
    return ValueError(
        f"{name}: format {fmt!r} writes a directory of frames, but the path ends in {suffix}"
    )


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
        Output. With ``fmt=None``: a path ending in ``.npz`` gets an archive
        (:func:`~.npz.write_npz`), any other path a directory of OBJ frames
        (:func:`~.frames.write_frames`).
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
            raise _frames_need_a_directory(os.fspath(path), fmt, ".npz")
        write_frames(path, animation, fmt, overwrite=overwrite)
    else:
        raise ValueError(f"unknown animation format {fmt!r}, expected 'npz', 'obj' or 'ply'")


def sink_kind(path, fmt: str | None = None) -> str:
    """The kind of output :func:`open_sink` writes at ``path``: pc2, mdd, npz, zarr, glb, gltf,
    usd, obj or ply.

    Raises
    ------
    OutputKindError
        The path's suffix is not one of an output written (and the path neither ends in a
        separator nor is an existing directory), or it ends in ``.obj`` / ``.ply`` (a single
        mesh file cannot hold an animation).
    ValueError
        ``fmt`` is unknown or contradicts the path's suffix.
    """
    name = os.fspath(path)
    stripped = name.rstrip("/\\") or name
    suffix = Path(stripped).suffix.lower()
    by_path = _SUFFIX_KINDS.get(suffix, "frames")
    if by_path == "frames" and suffix[1:] in FRAME_FORMATS:
        raise OutputKindError(
            f"{name}: a single {suffix} file cannot hold an animation; give a directory for the "
            f"frames (fmt={suffix[1:]!r})"
        )
    meant_as_directory = stripped != name or os.path.isdir(name)
    if by_path == "frames" and suffix and not meant_as_directory:
        why = _NOT_WRITTEN.get(suffix, f"'{suffix}' is not an output kind")
        raise OutputKindError(f"{name}: {why}; expected {OUTPUT_KINDS}")
    if fmt is None:
        return "obj" if by_path == "frames" else by_path
    kind = str(fmt).lower()
    if kind in FRAME_FORMATS:
        if by_path != "frames":
            raise _frames_need_a_directory(name, kind, suffix)
        return kind
    if kind in _SUFFIX_KINDS.values():
        if by_path != kind:
            raise ValueError(f"{name}: format {kind!r} needs a path ending in .{kind}")
        return kind
    raise ValueError(
        f"unknown output format {fmt!r}, expected one of pc2, mdd, npz, zarr, glb, gltf, usd, obj, ply"
    )


#: Output kinds whose sink takes frame blocks or vertex blocks, as asked.
EITHER_AXIS = ("pc2", "mdd")


def open_sink(
    path,
    n_frames: int,
    n_vertices: int,
    faces,
    fmt: str | None = None,
    overwrite: bool = False,
    *,
    chunk_vertices: int | None = None,
    chunk_frames: int | None = None,
    source: str = "<memory>",
    axis: str | None = None,
    fps: float | None = None,
    polygons=None,
    metadata: dict | None = None,
) -> Sink:
    """Open an output to be written block by block, choosing its kind from the path.

    Parameters
    ----------
    path : str or path-like
        ``.pc2``, ``.mdd``, ``.npz``, ``.zarr`` (a trajectory store), ``.glb`` or ``.gltf``
        (morph targets, see :class:`~.gltf.GltfSink`), ``.usd`` / ``.usdc`` / ``.usda`` /
        ``.usdz`` (see :class:`~.usd.USDSink`), or a path without a suffix (or an existing
        directory): a directory of frame files. Missing parents are created.
    n_frames, n_vertices : int
        Shape ``(F, V, 3)`` of the animation to write.
    faces : (T, 3) array_like of integers, or None
        Triangles; ignored (may be None) for point caches, which store none.
    fmt : {None, "obj", "ply", "pc2", "mdd", "npz", "zarr", "glb", "gltf", "usd"}
        For a frame directory, ``"obj"`` (default) or ``"ply"``; other values must agree with
        the path.
    overwrite : bool
        Replace an existing output (only once the new one is complete).
    chunk_vertices : int, optional
        Store outputs only: vertices per chunk (default 8192).
    chunk_frames : int, optional
        Store outputs only: frames per chunk; None: the rule of
        :func:`~coddyac_batch.io.store.store_chunk_frames` (256 above 1024 frames, else every
        frame in one chunk, a store version 1).
    source : str
        Store outputs only: the ``source`` recorded in the store's attributes.
    axis : {None, "frames", "vertices"}
        The blocks :meth:`~coddyac_batch.io.sink.Sink.write` is to take, where the kind can take either
        (:data:`EITHER_AXIS`: point caches); None: the kind's own (its sink's ``axis``).
    fps : float, optional
        glTF outputs only: the frame rate of the animation (the input's, when known); default
        30. USD outputs: the frame rate when ``metadata`` has none.
    polygons : (sizes, corners), optional
        USD, ``.npz`` and frame-directory outputs: the faces as the input had them (a source's
        or an archive's ``polygons``, which ``faces`` triangulates), written instead of
        ``faces``; the other kinds hold triangles and ignore them.
    metadata : dict, optional
        USD outputs only: the input's timing and placement (``USDSource.metadata``, its
        ``time_codes`` cut to the frames written; see :class:`~.usd.USDSink`).

    Returns
    -------
    Sink
        Use as a context manager (close on success, abort on an exception) or call
        :meth:`~coddyac_batch.io.sink.Sink.close` / :meth:`~coddyac_batch.io.sink.Sink.abort`.

    Raises
    ------
    OutputExistsError
        ``path`` exists and ``overwrite`` is false (raised here, before anything is written).
    OutputKindError
        A path of a kind that is not written (see :func:`sink_kind`).
    ValueError
        Bad shape, faces, ``fmt``, ``chunk_vertices`` or ``chunk_frames``.
    """
    kind = sink_kind(path, fmt)
    own_axis = {"npz": NpzSink, "zarr": StoreWriter, "glb": GltfSink, "gltf": GltfSink,
                "usd": USDSink}.get(kind, FramesSink).axis
    if axis not in (None, own_axis) and kind not in EITHER_AXIS:
        raise ValueError(f"{os.fspath(path)}: a {kind} output takes {own_axis} blocks, not {axis} blocks")
    if kind in EITHER_AXIS:
        writer = PC2Writer if kind == "pc2" else MDDWriter
        return writer(path, n_frames, n_vertices, overwrite=overwrite, axis=axis or "frames")
    if kind == "npz":
        return NpzSink(path, n_frames, n_vertices, faces, overwrite=overwrite, polygons=polygons)
    if kind in ("glb", "gltf"):
        return GltfSink(path, n_frames, n_vertices, faces, fps=fps, overwrite=overwrite)
    if kind == "usd":
        timing = dict(metadata or {})
        if fps is not None:
            timing.setdefault("fps", fps)
        return USDSink(path, n_frames, n_vertices, faces, polygons=polygons, metadata=timing,
                       overwrite=overwrite)
    if kind == "zarr":
        return StoreWriter(
            path, n_frames, n_vertices, faces,
            chunk_vertices=DEFAULT_CHUNK_VERTICES if chunk_vertices is None else chunk_vertices,
            chunk_frames=chunk_frames, source=source, overwrite=overwrite,
        )
    return FramesSink(path, n_frames, n_vertices, faces, kind, overwrite=overwrite, polygons=polygons)
