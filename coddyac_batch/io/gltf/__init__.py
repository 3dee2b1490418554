"""glTF 2.0 animations (``.glb``, ``.gltf``): evaluated into frames on input, written as one morph
target per frame on output.

**Input** (:func:`read_gltf`, :class:`GltfSource`). A glTF file holds a rest mesh and animation
curves, not frames; the reader evaluates one clip (an entry of ``animations``) into an in-memory
:class:`~coddyac_batch.io.animation.Animation`, in float64, rounded to float32 at the end:

- node TRS animation through the node hierarchy (a node's ``matrix`` is used as it is; animating
  such a node is refused, as the specification forbids it);
- morph targets: ``POSITION`` targets only, weighted by the node's animated ``weights``, else the
  node's ``weights``, else the mesh's ``weights``, else zeros; applied before skinning;
- skins: linear blend skinning ``v' = sum_k w_k (G(joint_k) IBM_k) v`` over ``JOINTS_0`` /
  ``WEIGHTS_0`` (and ``JOINTS_1`` / ``WEIGHTS_1`` when present), ``G`` a joint's world matrix and
  ``IBM`` its inverse bind matrix (identity when the skin has none); as the specification says,
  the skinned mesh's own node transform is ignored. Weights are used as stored (not renormalized);
- unskinned meshes are placed by their node's world matrix: positions are world space;
- samplers: ``STEP``; ``LINEAR`` (spherical linear interpolation, slerp, along the shorter arc for
  rotations); ``CUBICSPLINE`` (the specification's Hermite spline with its in / out tangents
  scaled by the key interval). Rotations are normalized after interpolation. Before its first key
  and after its last, a channel holds its first / last value.

The mesh instances are the nodes with a ``mesh`` in the default scene (``scene``, else the first;
every node when the file has no scene), in node index order, each mesh's primitives in order;
their vertices are concatenated and their faces re-indexed (vertices are not welded: glTF splits
vertices along UV and normal seams, and they stay split). ``mesh=`` picks some of them.

**Sampling.** The clip spans ``[start, end]``, the smallest and largest key time of its samplers.
Frame ``k`` is the pose at ``t_k = start + k / fps`` for ``k = 0 .. K``, with
``K = ceil((end - start) * fps - 0.01)``: the shortest uniform grid from the start that reaches
the end (to within 1 % of a frame, so that a float32 key time a hair past a grid point adds no
frame). The last time may lie past the end by less than a frame; every channel holds its last
value there, so the last frame is the clip's end pose. A ``STEP`` sampler takes a frame time
within 1 % of a frame before a key for that key (float32 key times fall a hair off the grid).
Default ``fps``: when every key time of the clip lies on a grid ``start + n g`` (to within 1 % of
``g``) and ``g`` is at least 1 ms, ``1 / g``, snapped to the nearest multiple of 0.001 when within
5e-7 of it relatively (24, not the 24.0000005 of float32 key times); else :data:`DEFAULT_FPS`.
``metadata["times"]`` lists the ``t_k``.

**Output** (:class:`GltfSink`): a ``.glb`` whose mesh is frame 0 with one morph target per frame
(target ``k`` = frame ``k`` - frame 0, so target 0 is zero), and one animation whose ``STEP``
sampler sets weight 1 on target ``k`` and 0 on the others at ``k / fps``. The targets are float32
differences, so frame ``k`` comes back as ``frame_0 + (frame_k - frame_0)`` rounded to float32:
within half a float32 step of the difference's magnitude, not always bit-exact.

Every error about a file is a one-line :class:`~coddyac_batch.errors.InputError` naming the file
and the mesh, primitive, clip, sampler, accessor or field at fault.

The parts: :mod:`.document` (the container and its accessors), :mod:`.sampler` (animation
samplers and frame times), :mod:`.skinning` (node transforms, primitives, morph targets, skins),
:mod:`.source` (the reader), :mod:`.writer` (the writer).
"""

from __future__ import annotations

from coddyac_batch.io.gltf.document import DEFAULT_FPS, GLTF_SUFFIXES
from coddyac_batch.io.gltf.source import GltfSource, read_gltf
from coddyac_batch.io.gltf.writer import GltfSink

__all__ = ["DEFAULT_FPS", "GLTF_SUFFIXES", "GltfSink", "GltfSource", "read_gltf"]
