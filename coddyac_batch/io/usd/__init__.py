"""USD animations (``.usd``, ``.usda``, ``.usdc``, ``.usdz``): one mesh, read and written as time
samples, through Pixar's usd-core (``pxr``, imported only when a USD file is opened).

**Reading** (:class:`USDSource`). One ``UsdGeom.Mesh`` is read: ``prim=PATH``, or else the only
animated mesh of the stage (a mesh whose ``points`` have time samples, or whose own or an
ancestor's transform is animated; a single time sample counts). Its frames are:

- without ``fps``: the authored time samples, the union of those of ``points`` and of every
  animated transform above the mesh (the mesh's own included), in increasing order; a mesh with
  none has one frame, at the stage's start time code;
- with ``fps``: the stage's time range (``startTimeCode .. endTimeCode``, or the first and last
  authored sample when the stage has no range) sampled every ``timeCodesPerSecond / fps`` time
  codes; USD interpolates between the samples.

The space of the points: **world** when a transform of the mesh or of an ancestor is animated
(each frame's points go through ``ComputeLocalToWorldTransform`` at its time, in float64, then
float32), else **local**: the ``points`` exactly as authored, bit for bit, and the static
local-to-world matrix kept in ``metadata["transform"]`` so that an output can place the mesh
where it was.

Faces come from ``faceVertexCounts`` / ``faceVertexIndices`` (constant over time: a topology
that changes is refused). Polygons of four corners or more are cut into triangles for coding by
:func:`~coddyac_batch.io.triangulate.triangulate` (judged on the first frame's points), and kept in ``polygons``; a
``leftHanded`` mesh has its faces' winding reversed, so that ``faces`` and ``polygons`` are
always right-handed (the metadata's ``orientation`` lets an output wind them back).
``holeIndices`` (faces not drawn) are kept in the metadata; primvars (normals, UVs) and UsdSkel
skinning are not read.

Reading follows the rule of every source: a read returns only the frames asked for, calling
``points.Get`` once for each of them (one Get returns every point of a frame; the vertex range
is a slice of it). A read of every frame of a vertex range (:meth:`~coddyac_batch.io.source.VertexSource.read`)
therefore gets every frame: to keep a pass over the vertex blocks (the one ``write_store``
makes of a short sequence) from getting every frame once for each block, the source keeps the
frames it got for the blocks ahead, up to ``cache_bytes`` (:data:`DEFAULT_CACHE_BYTES`): a pass
costs ``ceil(F x V x 12 / cache_bytes)`` gets of every frame. Between reads no file or memory map
is held for a binary (crate) file, which USD maps into memory; a text ``.usda`` file is parsed
into memory once and kept while the source is open (reparsing it for each read would cost more
than the points it holds).

**Writing** (:class:`USDSink`, ``axis == "frames"``): a stage with ``defaultPrim``, ``upAxis``,
``metersPerUnit``, ``timeCodesPerSecond``, ``framesPerSecond``, ``startTimeCode`` and
``endTimeCode``, and the mesh with its faces, a ``points`` time sample and an ``extent`` time sample
per frame. It is built as a binary crate file in a hidden temporary directory beside the output,
saved every ``save_bytes`` (:data:`DEFAULT_SAVE_BYTES`) of points so that its memory stays
bounded (USD appends each save to the crate file), and renamed into place at close (a ``.usda``
is exported from it then, holding the animation in memory while it is written as text; a
``.usdz`` is packaged from it).

The parts: :mod:`.common` (suffixes, defaults, stages and their errors), :mod:`.reader`,
:mod:`.writer`.
"""

from __future__ import annotations

from coddyac_batch.io.usd.common import (
    DEFAULT_CACHE_BYTES,
    DEFAULT_SAVE_BYTES,
    DEFAULT_TIME_CODES_PER_SECOND,
    USD_SUFFIXES,
)
from coddyac_batch.io.usd.reader import USDSource
from coddyac_batch.io.usd.writer import USDSink

__all__ = [
    "DEFAULT_CACHE_BYTES",
    "DEFAULT_SAVE_BYTES",
    "DEFAULT_TIME_CODES_PER_SECOND",
    "USD_SUFFIXES",
    "USDSink",
    "USDSource",
]
