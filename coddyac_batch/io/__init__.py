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

from coddyac_batch.io.animation import Animation
from coddyac_batch.io.dispatch import open_sink, open_source, read_animation, write_animation
from coddyac_batch.io.frames import (
    FRAME_FORMATS,
    FramesSink,
    list_frame_files,
    read_frames,
    write_frames,
)
from coddyac_batch.io.gltf import GltfSink, GltfSource, read_gltf
from coddyac_batch.io.mdd import MDDInfo, MDDSource, MDDWriter, read_mdd_header, write_mdd
from coddyac_batch.io.npz import NpzSink, read_npz, write_npz
from coddyac_batch.io.pc2 import PC2Info, PC2Source, PC2Writer, read_pc2_header, write_pc2
from coddyac_batch.io.sink import Sink
from coddyac_batch.io.source import DEFAULT_CHUNK_VERTICES, AnimationSource, FrameWindow, VertexSource, iter_blocks
from coddyac_batch.io.store import (
    DEFAULT_CHUNK_FRAMES,
    StoreSource,
    StoreWriter,
    store_chunk_frames,
    write_store,
)
from coddyac_batch.io.usd import USDSink, USDSource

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
