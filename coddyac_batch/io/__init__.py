"""Reading and writing animations: ``.npz`` archives and directories of OBJ / PLY frames.

:func:`read_animation` and :func:`write_animation` pick the format from the path; the format
modules (:mod:`.npz`, :mod:`.frames`) can be used directly. Inputs are never modified; outputs are
written under a temporary name and renamed into place, so an interrupted write never leaves a
complete-looking output.

The out-of-core path streams inputs too large for memory: :func:`open_source` opens any input
(also ``.pc2`` / ``.mdd`` point caches with ``faces=MESH``, one clip of a ``.glb`` / ``.gltf``
file evaluated into frames (:mod:`.gltf`), one mesh of a USD file read time sample by time
sample (:mod:`.usd`), and the trajectory store of
:mod:`.store`) as a :class:`VertexSource` read by vertex ranges (and frame ranges of them:
:class:`FrameWindow` is one temporal segment as a source); :func:`write_store` ingests one
into a store chunk by chunk (chunked by frames too for long sequences:
:func:`store_chunk_frames`); :func:`open_sink` opens an output written block by block.

The modules, in the order they import each other (no module imports one after it):

- :mod:`.animation`: the in-memory :class:`Animation`;
- :mod:`.triangulate`: polygons cut into triangles for coding (every reader of polygon faces');
- :mod:`.source`: the base class :class:`VertexSource` of every input and what every reader
  shares (block validation, polygon faces as a source's ``polygons``, :func:`iter_blocks`);
- :mod:`.sink`: the base class :class:`Sink` of every output and what every writer shares (the
  staging of writes, face and polygon checks, :class:`~.sink.WriteBehind`);
- :mod:`.mesh`: one OBJ / PLY mesh file read through trimesh (its polygons kept);
- :mod:`.frame_major`: what the PC2 and MDD point caches share (frame-major float32 blocks, the
  faces mesh);
- the formats, each with its reader and its writer, importing only the modules above:
  :mod:`.npz`, :mod:`.frames`, :mod:`.pc2`, :mod:`.mdd`, and the packages :mod:`.gltf`,
  :mod:`.usd`, :mod:`.store` (whose parts import each other, never another format);
- :mod:`.dispatch`: the kind of a path, :func:`open_source`, :func:`open_sink`,
  :func:`read_animation`, :func:`write_animation`.
"""

from __future__ import annotations

import importlib

#: Each name this package exports, and the module it comes from: imported on first use, so that
#: a command that reads no animation (inspect, --help) does not import every format (issue 26).
_EXPORTS = {
    "Animation": "animation",
    "open_sink": "dispatch",
    "open_source": "dispatch",
    "read_animation": "dispatch",
    "write_animation": "dispatch",
    "FRAME_FORMATS": "frames",
    "FramesSink": "frames",
    "list_frame_files": "frames",
    "read_frames": "frames",
    "write_frames": "frames",
    "GltfSink": "gltf",
    "GltfSource": "gltf",
    "read_gltf": "gltf",
    "MDDInfo": "mdd",
    "MDDSource": "mdd",
    "MDDWriter": "mdd",
    "read_mdd_header": "mdd",
    "write_mdd": "mdd",
    "NpzSink": "npz",
    "read_npz": "npz",
    "write_npz": "npz",
    "PC2Info": "pc2",
    "PC2Source": "pc2",
    "PC2Writer": "pc2",
    "read_pc2_header": "pc2",
    "write_pc2": "pc2",
    "Sink": "sink",
    "AnimationSource": "source",
    "DEFAULT_CHUNK_VERTICES": "source",
    "FrameWindow": "source",
    "VertexSource": "source",
    "iter_blocks": "source",
    "DEFAULT_CHUNK_FRAMES": "store",
    "StoreSource": "store",
    "StoreWriter": "store",
    "store_chunk_frames": "store",
    "write_store": "store",
    "USDSink": "usd",
    "USDSource": "usd",
}


def __getattr__(name):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value
    return value

__all__ = [
    "Animation",
    "AnimationSource",
    "DEFAULT_CHUNK_FRAMES",
    "DEFAULT_CHUNK_VERTICES",
    "FRAME_FORMATS",
    "FrameWindow",
    "FramesSink",
    "GltfSink",
    "GltfSource",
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
    "USDSink",
    "USDSource",
    "VertexSource",
    "iter_blocks",
    "list_frame_files",
    "open_sink",
    "open_source",
    "read_animation",
    "read_frames",
    "read_gltf",
    "read_mdd_header",
    "read_npz",
    "read_pc2_header",
    "store_chunk_frames",
    "write_animation",
    "write_frames",
    "write_mdd",
    "write_npz",
    "write_pc2",
    "write_store",
]
