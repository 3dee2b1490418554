"""The geometry of a glTF file: node transforms through the hierarchy, the mesh primitives with
their morph targets and skins, and how a pose is made from them (morphing, then skinning or the
node's world matrix).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coddyac_batch.io.gltf.document import (
    FLOATS,
    INDICES,
    JOINTS,
    MODE_NAMES,
    NORMALIZED_UNSIGNED,
    QUANTIZED,
    TRIANGLES,
    Document,
    item_label,
)

# --------------------------------------------------------------------------------------------
# Transforms.


def _quaternion_matrices(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of quaternions (..., 4) in glTF's (x, y, z, w) order."""
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    x, y, z, w = np.moveaxis(q, -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def _trs_matrices(translation, rotation, scale) -> np.ndarray:
    """``T R S`` as (..., 4, 4) matrices."""
    shape = translation.shape[:-1]
    matrices = np.zeros(shape + (4, 4))
    matrices[..., :3, :3] = _quaternion_matrices(rotation) * scale[..., None, :]
    matrices[..., :3, 3] = translation
    matrices[..., 3, 3] = 1.0
    return matrices


def _column_major(values: np.ndarray) -> np.ndarray:
    """(n, 16) column-major glTF matrices as (n, 4, 4)."""
    return values.reshape(-1, 4, 4).transpose(0, 2, 1)


class Hierarchy:
    """The nodes: parents, an order with parents before children, and rest transforms."""

    def __init__(self, doc: Document) -> None:
        nodes = doc.items("nodes")
        count = len(nodes)
        self.parent = np.full(count, -1, dtype=np.int64)
        self.children: list[list[int]] = []
        self.translation = np.zeros((count, 3))
        self.rotation = np.tile([0.0, 0.0, 0.0, 1.0], (count, 1))
        self.scale = np.ones((count, 3))
        self.matrix: dict[int, np.ndarray] = {}
        for i in range(count):
            node = doc.item("nodes", i, f"nodes[{i}]")
            self._read_rest(doc, node, i)
            children = node.get("children", [])
            if not isinstance(children, list):
                raise doc.error(f"nodes[{i}].children must be a list")
            for c, child in enumerate(children):
                doc.item("nodes", child, f"nodes[{i}].children[{c}]")
                if self.parent[child] >= 0 or child == i:
                    raise doc.error(f"nodes[{child}] has two parents or is its own child "
                                    f"(nodes[{i}].children): the nodes are not a forest")
                self.parent[child] = i
            self.children.append(list(children))
        self.order = self._parents_first(doc)

    def _read_rest(self, doc: Document, node: dict, i: int) -> None:
        where = f"nodes[{i}]"
        matrix = doc.numbers(node, "matrix", where, 16, None)
        if matrix is not None:
            self.matrix[i] = _column_major(matrix)[0]
        self.translation[i] = doc.numbers(node, "translation", where, 3, self.translation[i])
        self.scale[i] = doc.numbers(node, "scale", where, 3, self.scale[i])
        rotation = doc.numbers(node, "rotation", where, 4, self.rotation[i])
        if np.linalg.norm(rotation) == 0:
            raise doc.error(f"{where}.rotation is the zero quaternion")
        self.rotation[i] = rotation

    def _parents_first(self, doc: Document) -> list[int]:
        order = [int(i) for i in np.flatnonzero(self.parent < 0)]
        for node in order:  # grows while it is walked: a breadth-first walk from the roots
            order.extend(self.children[node])
        if len(order) < len(self.parent):
            stranded = sorted(set(range(len(self.parent))) - set(order))
            raise doc.error(f"the node hierarchy has a cycle through nodes[{stranded[0]}]")
        return order

    def world_matrices(self, translation, rotation, scale) -> np.ndarray:
        """World matrices (F, N, 4, 4) of every node from local TRS arrays (F, N, 3 / 4 / 3)."""
        local = _trs_matrices(translation, rotation, scale)
        for node, matrix in self.matrix.items():
            local[:, node] = matrix
        world = np.empty_like(local)
        for node in self.order:
            parent = self.parent[node]
            world[:, node] = local[:, node] if parent < 0 else world[:, parent] @ local[:, node]
        return world

    def descendants(self, roots) -> list[int]:
        seen, stack = set(), list(roots)
        while stack:
            node = stack.pop()
            if node not in seen:
                seen.add(node)
                stack.extend(self.children[node])
        return sorted(seen)


# --------------------------------------------------------------------------------------------
# Meshes.


@dataclass(frozen=True)
class Primitive:
    """One triangle primitive: rest positions (V, 3), local faces (T, 3), morph targets
    (M, V, 3) and skin influences (V, K) (None when unskinned)."""

    positions: np.ndarray
    faces: np.ndarray
    targets: np.ndarray
    joints: np.ndarray | None
    weights: np.ndarray | None


@dataclass(frozen=True)
class Instance:
    """A node with a mesh: its primitives, its skin (joint nodes and inverse bind matrices) and
    its default morph weights."""

    node: int
    node_name: str | None
    mesh: int
    mesh_name: str | None
    primitives: list[Primitive]
    skin_joints: np.ndarray | None
    inverse_binds: np.ndarray | None
    default_weights: np.ndarray

    @property
    def label(self) -> str:
        return self.node_name or self.mesh_name or f"node {self.node}"


def mesh_name(doc: Document, index: int):
    name = doc.item("meshes", index, f"meshes[{index}]").get("name")
    return name if isinstance(name, str) and name else None


def node_name(doc: Document, index: int):
    name = doc.item("nodes", index, f"nodes[{index}]").get("name")
    return name if isinstance(name, str) and name else None


def count_targets(doc: Document) -> dict[int, int]:
    """Morph target count of each node's mesh (the length of its weights)."""
    counts = {}
    for i, node in enumerate(doc.items("nodes")):
        if isinstance(node, dict) and "mesh" in node:
            mesh = doc.item("meshes", node["mesh"], f"nodes[{i}].mesh")
            primitives = mesh.get("primitives")
            first = primitives[0] if isinstance(primitives, list) and primitives else {}
            targets = first.get("targets", []) if isinstance(first, dict) else []
            counts[i] = len(targets) if isinstance(targets, list) else 0
    return counts


def _read_primitive(doc: Document, mesh: dict, m: int, p: int, skinned: bool,
                    n_targets: int) -> Primitive:
    where = f"{item_label('meshes', m, mesh_name(doc, m))}.primitives[{p}]"
    spec = mesh["primitives"][p]
    if not isinstance(spec, dict) or not isinstance(spec.get("attributes"), dict):
        raise doc.error(f"{where} must be an object with attributes")
    mode = spec.get("mode", TRIANGLES)
    if mode != TRIANGLES:
        raise doc.error(f"{where} has mode {mode!r} ({MODE_NAMES.get(mode, 'unknown')}); only "
                        "triangles (mode 4) are read")
    attributes = spec["attributes"]
    if "POSITION" not in attributes:
        raise doc.error(f"{where} has no POSITION attribute")
    position_types = FLOATS | (QUANTIZED if doc.quantized else frozenset())
    positions = doc.accessor(attributes["POSITION"], f"{where}.attributes.POSITION", ("VEC3",),
                             position_types)
    count = positions.shape[0]
    faces = _read_faces(doc, spec, where, count)
    targets = _read_targets(doc, spec, where, count, n_targets, position_types)
    joints = weights = None
    if skinned:
        joints, weights = _read_influences(doc, attributes, where, count)
    return Primitive(positions, faces, targets, joints, weights)


def _read_faces(doc: Document, spec: dict, where: str, count: int) -> np.ndarray:
    if "indices" in spec:
        indices = doc.accessor(spec["indices"], f"{where}.indices", ("SCALAR",), INDICES)[:, 0]
        if indices.max() >= count:
            at = int(np.argmax(indices >= count))
            raise doc.error(f"{where}.indices (accessors[{spec['indices']}]): index "
                            f"{int(indices[at])} at position {at} is not below the primitive's "
                            f"{count} vertices")
    else:
        indices = np.arange(count, dtype=np.int64)
    if len(indices) % 3:
        what = "indices" if "indices" in spec else "vertices (no indices)"
        raise doc.error(f"{where}: {len(indices)} {what} is not a multiple of 3 (triangles)")
    return indices.reshape(-1, 3)


def _read_targets(doc: Document, spec: dict, where: str, count: int, n_targets: int,
                  position_types: frozenset) -> np.ndarray:
    targets = spec.get("targets", [])
    if not isinstance(targets, list) or len(targets) != n_targets:
        raise doc.error(f"{where} has {len(targets) if isinstance(targets, list) else 'no list of'}"
                        f" morph targets; the mesh's primitives must all have {n_targets}")
    offsets = np.zeros((n_targets, count, 3))
    for t, target in enumerate(targets):
        if not isinstance(target, dict):
            raise doc.error(f"{where}.targets[{t}] must be an object")
        if "POSITION" in target:
            offsets[t] = _same_count(doc, doc.accessor(
                target["POSITION"], f"{where}.targets[{t}].POSITION", ("VEC3",), position_types),
                count, f"{where}.targets[{t}].POSITION")
    return offsets


def _same_count(doc: Document, values: np.ndarray, count: int, where: str) -> np.ndarray:
    if values.shape[0] != count:
        raise doc.error(f"{where} has {values.shape[0]} elements, but POSITION has {count}")
    return values


def _read_influences(doc: Document, attributes: dict, where: str, count: int):
    """(joints, weights), (V, 4 n), of the primitive's JOINTS_i / WEIGHTS_i sets."""
    if "JOINTS_0" not in attributes or "WEIGHTS_0" not in attributes:
        raise doc.error(f"{where} belongs to a skinned node but has no JOINTS_0 / WEIGHTS_0")
    joints, weights = [], []
    for i in range(2):
        joint_key, weight_key = f"JOINTS_{i}", f"WEIGHTS_{i}"
        if (joint_key in attributes) != (weight_key in attributes):
            raise doc.error(f"{where} has one of {joint_key} and {weight_key} but not the other")
        if joint_key not in attributes:
            break
        joints.append(_same_count(doc, doc.accessor(
            attributes[joint_key], f"{where}.attributes.{joint_key}", ("VEC4",), JOINTS),
            count, f"{where}.attributes.{joint_key}"))
        weights.append(_same_count(doc, doc.accessor(
            attributes[weight_key], f"{where}.attributes.{weight_key}", ("VEC4",),
            FLOATS | NORMALIZED_UNSIGNED), count, f"{where}.attributes.{weight_key}"))
    return np.concatenate(joints, axis=1), np.concatenate(weights, axis=1)


def _read_skin(doc: Document, index, where: str):
    """(joint nodes (J,), inverse bind matrices (J, 4, 4)) of ``skins[index]``."""
    skin = doc.item("skins", index, where)
    name = f"skins[{index}]"
    joints = skin.get("joints")
    if not isinstance(joints, list) or not joints:
        raise doc.error(f"{name}.joints must be a non-empty list of nodes")
    for j, joint in enumerate(joints):
        doc.item("nodes", joint, f"{name}.joints[{j}]")
    if "inverseBindMatrices" not in skin:
        return np.asarray(joints, dtype=np.int64), np.tile(np.eye(4), (len(joints), 1, 1))
    matrices = doc.accessor(skin["inverseBindMatrices"], f"{name}.inverseBindMatrices",
                            ("MAT4",), FLOATS)
    if matrices.shape[0] < len(joints):
        raise doc.error(f"{name}.inverseBindMatrices has {matrices.shape[0]} matrices for "
                        f"{len(joints)} joints")
    return np.asarray(joints, dtype=np.int64), _column_major(matrices[: len(joints)])


def read_instance(doc: Document, node_index: int, n_targets: int) -> Instance:
    node = doc.item("nodes", node_index, f"nodes[{node_index}]")
    m = node["mesh"]
    mesh = doc.item("meshes", m, f"nodes[{node_index}].mesh")
    label = item_label("meshes", m, mesh_name(doc, m))
    if not isinstance(mesh.get("primitives"), list) or not mesh["primitives"]:
        raise doc.error(f"{label} must have a non-empty list of primitives")
    skin_joints = inverse_binds = None
    if "skin" in node:
        skin_joints, inverse_binds = _read_skin(doc, node["skin"], f"nodes[{node_index}].skin")
    primitives = [_read_primitive(doc, mesh, m, p, skin_joints is not None, n_targets)
                  for p in range(len(mesh["primitives"]))]
    if skin_joints is not None:
        for p, primitive in enumerate(primitives):
            if primitive.joints.max() >= len(skin_joints):
                v = int(np.argmax((primitive.joints >= len(skin_joints)).any(axis=1)))
                raise doc.error(f"{label}.primitives[{p}] JOINTS: joint {primitive.joints.max()} "
                                f"(vertex {v}) is not below the {len(skin_joints)} joints of "
                                f"skins[{node['skin']}]")
    zeros = np.zeros(n_targets)
    weights = doc.numbers(node, "weights", f"nodes[{node_index}]", n_targets,
                          doc.numbers(mesh, "weights", label, n_targets, zeros))
    return Instance(node_index, node_name(doc, node_index), m, mesh_name(doc, m), primitives,
                     skin_joints, inverse_binds, weights)


def apply_morph(primitive: Primitive, weights: np.ndarray) -> np.ndarray:
    """Morphed positions: (V, 3) when nothing morphs, else (F, V, 3)."""
    active = np.flatnonzero(np.any(weights != 0, axis=0))
    if active.size == 0:
        return primitive.positions
    return primitive.positions + np.einsum("ft,tvc->fvc", weights[:, active],
                                           primitive.targets[active])


def apply_transform(matrices: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Points (V, 3) or (F, V, 3) through matrices (F, 4, 4): (F, V, 3)."""
    linear, offset = matrices[:, :3, :3], matrices[:, None, :3, 3]
    if points.ndim == 2:
        return np.einsum("fij,vj->fvi", linear, points) + offset
    return np.einsum("fij,fvj->fvi", linear, points) + offset


def apply_skin(points: np.ndarray, joints: np.ndarray, weights: np.ndarray,
          joint_matrices: np.ndarray) -> np.ndarray:
    """Linear blend skinning of points (V, 3) or (F, V, 3) by joint matrices (F, J, 4, 4)."""
    frames, count = joint_matrices.shape[0], joints.shape[0]
    out = np.empty((frames, count, 3))
    for f in range(frames):
        # The blended (V, 3, 4) matrix of each vertex: one frame at a time bounds the memory of
        # the (V, K, 3, 4) gather.
        blended = np.einsum("vk,vkij->vij", weights, joint_matrices[f, :, :3, :][joints])
        p = points if points.ndim == 2 else points[f]
        out[f] = np.einsum("vij,vj->vi", blended[:, :, :3], p) + blended[:, :, 3]
    return out
