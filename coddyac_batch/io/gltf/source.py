"""The glTF reader: the clip and the mesh nodes chosen, evaluated frame by frame into an
:class:`~coddyac_batch.io.animation.Animation` (:func:`read_gltf`, :class:`GltfSource`).
"""

from __future__ import annotations

import os

import numpy as np

from coddyac_batch.io.animation import Animation
from coddyac_batch.io.gltf.document import GRID_TOLERANCE, Document, check_fps, is_int, item_label, load_document
from coddyac_batch.io.gltf.sampler import Clip, clip_fps, read_clip, sample_times
from coddyac_batch.io.gltf.skinning import (
    Hierarchy,
    Instance,
    apply_morph,
    apply_skin,
    apply_transform,
    count_targets,
    mesh_name,
    node_name,
    read_instance,
)
from coddyac_batch.io.source import AnimationSource

# --------------------------------------------------------------------------------------------
# Choosing the clip and the meshes.


def _decimal(text: str) -> int | None:
    """``text`` as an index when it is one ("2"), else None: options from a command line are text."""
    stripped = text.strip()
    return int(stripped) if stripped.isdigit() else None


def _choose_clip(doc: Document, choice) -> int:
    """The index of the clip ``animation=`` names (a name or an index; None: the only one)."""
    clips = doc.items("animations")
    if not clips:
        raise doc.error("no animation: the file holds no clip to sample ('animations' is empty "
                        "or absent)")
    names = [c.get("name") if isinstance(c, dict) and isinstance(c.get("name"), str) else None
             for c in clips]
    listed = ", ".join(item_label("animations", i, n) for i, n in enumerate(names))
    if choice is None:
        if len(clips) > 1:
            raise doc.error(f"several clips ({listed}); choose one with animation=NAME or INDEX")
        return 0
    if isinstance(choice, str):
        named = [i for i, name in enumerate(names) if name == choice]
        if len(named) > 1:
            raise doc.error(f"several clips are named {choice!r}; choose one by index ({listed})")
        if named:
            return named[0]
        if _decimal(choice) is None:
            raise doc.error(f"no clip named {choice!r}; the file has {listed}")
        choice = _decimal(choice)
    if not is_int(choice):
        raise ValueError(f"animation must be a clip name or index, got {choice!r}")
    if not 0 <= choice < len(clips):
        raise doc.error(f"no clip {choice}; the file has {listed}")
    return choice


def _scene_nodes(doc: Document, hierarchy: Hierarchy) -> list[int]:
    """The nodes of the default scene (every node when there is no scene), in index order."""
    scenes = doc.items("scenes")
    if not scenes:
        return list(range(len(hierarchy.parent)))
    index = doc.json.get("scene", 0)
    scene = doc.item("scenes", index, "scene")
    roots = scene.get("nodes", [])
    if not isinstance(roots, list):
        raise doc.error(f"scenes[{index}].nodes must be a list")
    for r, root in enumerate(roots):
        doc.item("nodes", root, f"scenes[{index}].nodes[{r}]")
    return hierarchy.descendants(roots)


def _choose_instances(doc: Document, hierarchy: Hierarchy, choice) -> list[int]:
    """The mesh nodes ``mesh=`` picks: by node or mesh name, or by mesh index (None: all)."""
    mesh_of = {n: doc.items("nodes")[n]["mesh"] for n in _scene_nodes(doc, hierarchy)
               if "mesh" in doc.items("nodes")[n]}
    if not mesh_of:
        raise doc.error("no mesh: no node of the scene has a mesh")
    if choice is None:
        return list(mesh_of)
    listed = ", ".join(f"{item_label('nodes', n, node_name(doc, n))} "
                       f"({item_label('meshes', m, mesh_name(doc, m))})" for n, m in mesh_of.items())
    if isinstance(choice, str):
        named = [n for n, m in mesh_of.items() if choice in (node_name(doc, n), mesh_name(doc, m))]
        if named:
            return named
        if _decimal(choice) is None:
            raise doc.error(f"no mesh or mesh node named {choice!r}; the scene has {listed}")
        choice = _decimal(choice)
    if not is_int(choice):
        raise ValueError(f"mesh must be a mesh name, node name or mesh index, got {choice!r}")
    chosen = [n for n, m in mesh_of.items() if m == choice]
    if not chosen:
        raise doc.error(f"no node of the scene has mesh {choice}; the scene has {listed}")
    return chosen


def _evaluate(hierarchy: Hierarchy, clip: Clip, instances: list[Instance],
              times: np.ndarray) -> np.ndarray:
    """World-space positions (F, V, 3) float64 of the instances' vertices at ``times``."""
    frames = len(times)
    translation = np.repeat(hierarchy.translation[None], frames, axis=0)
    rotation = np.repeat(hierarchy.rotation[None], frames, axis=0)
    scale = np.repeat(hierarchy.scale[None], frames, axis=0)
    trs = {"translation": translation, "rotation": rotation, "scale": scale}
    weights: dict[int, np.ndarray] = {}
    # A frame a hair before a key (float32 key times) is on it, for the STEP samplers.
    tolerance = GRID_TOLERANCE * (times[1] - times[0]) if len(times) > 1 else 0.0
    for channel in clip.channels:
        values = channel.sample(times, tolerance)
        if channel.path == "weights":
            weights[channel.node] = values
        else:
            trs[channel.path][:, channel.node] = values
    world = hierarchy.world_matrices(translation, rotation, scale)
    parts = []
    for instance in instances:
        morph = weights.get(instance.node, np.broadcast_to(instance.default_weights,
                                                            (frames, len(instance.default_weights))))
        for primitive in instance.primitives:
            points = apply_morph(primitive, morph)
            if instance.skin_joints is None:
                parts.append(apply_transform(world[:, instance.node], points))
            else:
                joint_matrices = world[:, instance.skin_joints] @ instance.inverse_binds
                parts.append(apply_skin(points, primitive.joints, primitive.weights, joint_matrices))
    return np.concatenate(parts, axis=1)


# --------------------------------------------------------------------------------------------
# The public reader.


class GltfSource(AnimationSource):
    """A glTF clip evaluated in memory (see :func:`read_gltf`).

    Attributes
    ----------
    metadata : dict
        What the frames were made from, all JSON types: ``fps`` (float), ``times`` (list of the
        sampled times, seconds), ``source_file`` (the file's name), ``animation`` (the clip's name,
        or None when unnamed), ``animation_index`` (int), ``mesh`` (the chosen mesh's name as
        given, or the one mesh node's name; None when several were merged) and ``parts`` (a list,
        one entry per mesh node merged, in vertex order: ``node``, ``name``, ``mesh``,
        ``vertices``, ``faces``).
    """

    def __init__(self, animation: Animation, metadata: dict) -> None:
        super().__init__(animation)
        self.metadata = metadata


def read_gltf(path, *, animation=None, mesh=None, fps=None) -> GltfSource:
    """Evaluate one clip of a glTF 2.0 file (``.glb`` or ``.gltf``) into frames.

    Parameters
    ----------
    path : str or path-like
        The file; a ``.gltf``'s buffers are data URIs or files beside it.
    animation : str or int, optional
        The clip, by name or index; required when the file has several.
    mesh : str or int, optional
        The mesh nodes to keep, by node name, mesh name or mesh index; default every mesh node of
        the scene, merged.
    fps : float, optional
        Frames per second; default the rate of the clip's key times when they lie on a uniform
        grid, else :data:`DEFAULT_FPS` (see the module for the exact sampling rule).

    Returns
    -------
    GltfSource
        Its ``metadata`` records the rate, the times, the file, the clip and the meshes.

    Raises
    ------
    InputError
        The file is unreadable or malformed, has no animation, several clips and none chosen, no
        clip or mesh by the name given, a non-triangle primitive, or a bad accessor (one line,
        naming the file and the field at fault).
    ValueError
        ``fps`` is not a positive number, or ``animation`` / ``mesh`` neither a name nor an index.
    """
    rate = None if fps is None else check_fps(fps)
    doc = load_document(path)
    # Absurd but finite values (a translation of 1e300) overflow in the products; validating the
    # positions then names the frame and the vertex, which numpy's warnings would only repeat.
    with np.errstate(over="ignore", invalid="ignore"):
        hierarchy = Hierarchy(doc)
        target_counts = count_targets(doc)
        clip = read_clip(doc, _choose_clip(doc, animation), target_counts)
        instances = [read_instance(doc, n, target_counts[n])
                     for n in _choose_instances(doc, hierarchy, mesh)]
        key_times = clip.key_times()
        rate = clip_fps(key_times) if rate is None else rate
        times = sample_times(doc, clip, key_times, rate)
        positions = _evaluate(hierarchy, clip, instances, times)
    faces, parts = _merged_faces(instances)
    source = os.fspath(path)
    metadata = {
        "fps": rate,
        "times": [float(t) for t in times],
        "source_file": os.path.basename(source),
        "animation": clip.name,
        "animation_index": clip.index,
        "mesh": _mesh_choice(mesh, instances),
        "parts": parts,
    }
    return GltfSource(Animation.from_arrays(positions, faces, source), metadata)


def _merged_faces(instances: list[Instance]) -> tuple[np.ndarray, list[dict]]:
    """The faces of every primitive re-indexed into the merged vertices, and the ``parts``."""
    faces, parts, offset = [], [], 0
    for instance in instances:
        for primitive in instance.primitives:
            faces.append(primitive.faces + offset)
            offset += primitive.positions.shape[0]
        parts.append({
            "node": instance.node, "name": instance.node_name, "mesh": instance.mesh,
            "vertices": sum(p.positions.shape[0] for p in instance.primitives),
            "faces": sum(p.faces.shape[0] for p in instance.primitives),
        })
    return np.concatenate(faces), parts


def _mesh_choice(choice, instances: list[Instance]) -> str | None:
    """``metadata["mesh"]``: the name chosen by, the chosen mesh's name (or "mesh INDEX") when
    chosen by index, the one mesh node's name when there is one, else None (several merged)."""
    if choice is None:
        return instances[0].label if len(instances) == 1 else None
    if any(choice in (i.node_name, i.mesh_name) for i in instances):
        return choice
    return instances[0].mesh_name or f"mesh {instances[0].mesh}"
