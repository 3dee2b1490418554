"""glTF 2.0 animations (``.glb``, ``.gltf``): evaluated into frames on input, written as one morph
target per frame on output.

**Input** (:func:`read_gltf`, :class:`GltfSource`). A glTF file holds a rest mesh and animation
curves, not frames; the reader evaluates one clip (an entry of ``animations``) into an in-memory
:class:`~.animation.Animation`, in float64, rounded to float32 at the end:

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
"""

from __future__ import annotations

import base64
import binascii
import json
import math
import os
import struct
import urllib.parse
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from coddyac_batch.common.validate import one_line
from coddyac_batch.errors import InputError, OutputExistsError
from coddyac_batch.io.animation import Animation
from coddyac_batch.io.base import AnimationSource, Sink, check_faces, open_input
from coddyac_batch.storage.atomic import _prepare, atomic_file

__all__ = ["DEFAULT_FPS", "GLTF_SUFFIXES", "GltfSink", "GltfSource", "read_gltf"]

#: Frames per second of a clip whose key times are not on a uniform grid, and of an output whose
#: input's rate is unknown.
DEFAULT_FPS = 30.0

#: The file suffixes of glTF inputs (``.glb`` is also the output suffix).
GLTF_SUFFIXES = (".glb", ".gltf")

_GLB_MAGIC = b"glTF"
_GLB_HEADER = struct.Struct("<4sII")
_CHUNK_HEADER = struct.Struct("<II")
_CHUNK_JSON = 0x4E4F534A
_CHUNK_BIN = 0x004E4942

_FLOAT, _BYTE, _UBYTE, _SHORT, _USHORT, _UINT = 5126, 5120, 5121, 5122, 5123, 5125
_COMPONENT_DTYPES = {
    _BYTE: np.dtype("<i1"), _UBYTE: np.dtype("<u1"), _SHORT: np.dtype("<i2"),
    _USHORT: np.dtype("<u2"), _UINT: np.dtype("<u4"), _FLOAT: np.dtype("<f4"),
}
_COMPONENT_NAMES = {
    _BYTE: "BYTE", _UBYTE: "UNSIGNED_BYTE", _SHORT: "SHORT", _USHORT: "UNSIGNED_SHORT",
    _UINT: "UNSIGNED_INT", _FLOAT: "FLOAT",
}
_TYPE_SIZES = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}

# What each use of an accessor allows, as (componentType, normalized) pairs.
_FLOATS = frozenset({(_FLOAT, False)})
_NORMALIZED = frozenset({(c, True) for c in (_BYTE, _UBYTE, _SHORT, _USHORT)})
_NORMALIZED_UNSIGNED = frozenset({(_UBYTE, True), (_USHORT, True)})
_INDICES = frozenset({(_UBYTE, False), (_USHORT, False), (_UINT, False)})
_JOINTS = frozenset({(_UBYTE, False), (_USHORT, False)})
_QUANTIZED = frozenset({(c, n) for c in (_BYTE, _UBYTE, _SHORT, _USHORT) for n in (False, True)})

_TRIANGLES = 4
_MODE_NAMES = {0: "POINTS", 1: "LINES", 2: "LINE_LOOP", 3: "LINE_STRIP", 4: "TRIANGLES",
               5: "TRIANGLE_STRIP", 6: "TRIANGLE_FAN"}
_INTERPOLATIONS = ("LINEAR", "STEP", "CUBICSPLINE")
_PATH_COMPONENTS = {"translation": 3, "rotation": 4, "scale": 3}

# Required extensions that change what the geometry is; any other (materials, textures, lights)
# leaves the positions as read here.
_GEOMETRY_EXTENSIONS = frozenset({
    "KHR_draco_mesh_compression", "EXT_meshopt_compression", "KHR_meshopt_compression",
    "EXT_mesh_gpu_instancing", "KHR_animation_pointer",
})
_QUANTIZATION = "KHR_mesh_quantization"

# A key time within this fraction of a frame of a grid point lies on it (float32 key times).
_GRID_TOLERANCE = 0.01
# A key-grid rate within this relative distance of a multiple of 1 / _FPS_SNAP_UNITS is that
# multiple (24, not 24.0000005).
_FPS_SNAP = 5e-7
_FPS_SNAP_UNITS = 1000
# Key times on a grid finer than this rate are not frames (two keys a hair apart, say).
_MAX_KEY_FPS = 1000.0

# Elements an accessor without a buffer view (zeros but for its sparse values) may have: a count
# beyond is corrupt, not a mesh (which would need the memory of its positions too).
_MAX_ZEROS = 2 ** 28

# Frames a clip may give: beyond, a key time is surely corrupt (1e30 s) or the rate absurd.
_MAX_FRAMES = 1_000_000

# glTF's own limits: a GLB's lengths are uint32.
_GLB_LIMIT = 2 ** 32 - 1


def _fail(source: str, message: str) -> InputError:
    return InputError(f"{source}: {one_line(message)}")


def _is_int(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def check_fps(fps) -> float:
    """A frame rate a caller gives: a positive finite number (ValueError otherwise)."""
    try:
        value = float(fps)
    except (TypeError, ValueError):
        raise ValueError(f"fps must be a positive number, got {fps!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"fps must be a positive number, got {fps!r}")
    return value


# --------------------------------------------------------------------------------------------
# The container: GLB chunks or JSON text, buffers, and typed access to the JSON.


class _Document:
    """A parsed glTF file: its JSON, its buffers (read on first use), and checked field access.

    Every method that finds the file at fault raises a one-line InputError naming the file and
    the field (``where``, e.g. ``"meshes[0].primitives[1].indices"``).
    """

    def __init__(self, source: str, gltf: dict, binary_chunk: bytes | None) -> None:
        self.source = source
        self.json = gltf
        self._binary_chunk = binary_chunk
        self._buffers: dict[int, bytes] = {}
        used = self.names_list(gltf, "extensionsUsed", "extensionsUsed")
        required = self.names_list(gltf, "extensionsRequired", "extensionsRequired")
        refused = sorted(set(required) & _GEOMETRY_EXTENSIONS)
        if refused:
            raise self.error(f"requires the extension {refused[0]}, which is not supported")
        self.quantized = _QUANTIZATION in used or _QUANTIZATION in required

    def error(self, message: str) -> InputError:
        return _fail(self.source, message)

    def names_list(self, obj: dict, key: str, where: str) -> list[str]:
        value = obj.get(key, [])
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise self.error(f"{where} must be a list of names")
        return value

    def items(self, collection: str) -> list:
        value = self.json.get(collection, [])
        if not isinstance(value, list):
            raise self.error(f"'{collection}' must be a list, got {type(value).__name__}")
        return value

    def item(self, collection: str, index, where: str) -> dict:
        """``collection[index]``, an object, with ``index`` checked (``where`` refers to it)."""
        items = self.items(collection)
        if not _is_int(index) or not 0 <= index < len(items):
            raise self.error(f"{where} refers to {collection}[{index!r}], but the file has "
                             f"{len(items)} {collection}")
        value = items[index]
        if not isinstance(value, dict):
            raise self.error(f"{collection}[{index}] must be an object")
        return value

    def integer(self, obj: dict, key: str, where: str, default=None, minimum: int = 0) -> int:
        value = obj.get(key, default)
        if value is None:
            raise self.error(f"{where}.{key} is missing")
        if not _is_int(value) or value < minimum:
            raise self.error(f"{where}.{key} must be an integer >= {minimum}, got {value!r}")
        return value

    def numbers(self, obj: dict, key: str, where: str, size: int | None, default):
        """A list of finite numbers (of ``size`` entries when given) as float64, or ``default``."""
        value = obj.get(key)
        if value is None:
            return default
        if (not isinstance(value, list) or not all(_is_number(v) for v in value)
                or (size is not None and len(value) != size)):
            expected = f"{size} numbers" if size is not None else "a list of numbers"
            raise self.error(f"{where}.{key} must be {expected}, got {_short_repr(value)}")
        try:
            array = np.asarray(value, dtype=np.float64)
        except OverflowError:  # an integer beyond float64
            raise self.error(f"{where}.{key} holds a number beyond float64") from None
        if not np.isfinite(array).all():
            raise self.error(f"{where}.{key} holds a non-finite number")
        return array

    def buffer(self, index: int, where: str) -> bytes:
        if index not in self._buffers:
            self._buffers[index] = self._load_buffer(index, where)
        return self._buffers[index]

    def _load_buffer(self, index: int, where: str) -> bytes:
        spec = self.item("buffers", index, where)
        name = f"buffers[{index}]"
        length = self.integer(spec, "byteLength", name, minimum=1)
        uri = spec.get("uri")
        if uri is None:
            # Only the first buffer of a GLB may be its binary chunk.
            if index != 0 or self._binary_chunk is None:
                raise self.error(f"{name} has no uri and the file has no binary chunk for it")
            data = self._binary_chunk
        elif not isinstance(uri, str):
            raise self.error(f"{name}.uri must be a string")
        elif uri.startswith("data:"):
            data = _data_uri(uri, self, name)
        else:
            data = self._external_file(uri, name)
        if len(data) < length:
            raise self.error(f"{name} is truncated: byteLength {length}, but only {len(data)} "
                             "bytes are there")
        return data

    def _external_file(self, uri: str, name: str) -> bytes:
        parsed = urllib.parse.urlsplit(uri)
        if parsed.scheme or os.path.isabs(urllib.parse.unquote(parsed.path)):
            raise self.error(f"{name}.uri {uri!r} is not a relative file path (only files beside "
                             "the .gltf are read)")
        path = Path(self.source).parent / urllib.parse.unquote(parsed.path)
        try:
            return path.read_bytes()
        except OSError as exc:
            raise self.error(f"{name}.uri {uri!r}: cannot read {path}: "
                             f"{exc.strerror or exc}") from None

    # Accessors ---------------------------------------------------------------------------

    def accessor(self, index, where: str, types: tuple[str, ...], allowed: frozenset) -> np.ndarray:
        """The elements of ``accessors[index]`` as a (count, components) array.

        Floats and normalized integers come back as float64 (normalized per the specification),
        other integers as int64. ``types`` and ``allowed`` ((componentType, normalized) pairs)
        are what the use (``where``) accepts.
        """
        spec = self.item("accessors", index, where)
        name = f"{where} (accessors[{index}])"
        kind = spec.get("type")
        component = spec.get("componentType")
        normalized = spec.get("normalized", False)
        if (not isinstance(kind, str) or kind not in _TYPE_SIZES or not _is_int(component)
                or component not in _COMPONENT_DTYPES or not isinstance(normalized, bool)):
            raise self.error(f"{name} has an invalid type {kind!r}, componentType {component!r} "
                             f"or normalized {normalized!r}")
        if kind not in types or (component, normalized) not in allowed:
            got = f"{kind} {_COMPONENT_NAMES[component]}{' normalized' if normalized else ''}"
            raise self.error(f"{name} is {got}; expected {' or '.join(types)} of "
                             f"{_allowed_text(allowed)}")
        count = self.integer(spec, "count", f"accessors[{index}]", minimum=1)
        size = _TYPE_SIZES[kind]
        dtype = _COMPONENT_DTYPES[component]
        if kind in ("MAT2", "MAT3") and dtype.itemsize < 4:
            raise self.error(f"{name}: {kind} of {_COMPONENT_NAMES[component]} (padded columns) "
                             "is not supported")
        if "bufferView" in spec:
            raw = self._view_elements(spec["bufferView"], self.integer(
                spec, "byteOffset", f"accessors[{index}]", default=0), count, size, dtype, name)
        elif count * size > _MAX_ZEROS:
            raise self.error(f"{name} has no bufferView and a count of {count}: too large")
        else:
            # The specification: an accessor without a buffer view is all zeros (until sparse).
            raw = np.zeros((count, size), dtype)
        if "sparse" in spec:
            raw = self._apply_sparse(spec["sparse"], raw, index, name)
        if component == _FLOAT:
            values = raw.astype(np.float64)
            bad = ~np.isfinite(values)
            if bad.any():
                element = int(np.argmax(bad.any(axis=1)))
                raise self.error(f"{name}: element {element} is not finite "
                                 f"({_short_repr(values[element].tolist())})")
            return values
        if normalized:
            return _normalized_values(raw, dtype)
        return raw.astype(np.int64)

    def _view_elements(self, view_index, offset: int, count: int, size: int, dtype: np.dtype,
                       name: str, strided: bool = True) -> np.ndarray:
        view = self.item("bufferViews", view_index, f"{name}.bufferView")
        view_name = f"bufferViews[{view_index}]"
        buffer_index = self.integer(view, "buffer", view_name)
        data = self.buffer(buffer_index, f"{view_name}.buffer")
        view_offset = self.integer(view, "byteOffset", view_name, default=0)
        view_length = self.integer(view, "byteLength", view_name, minimum=1)
        if view_offset + view_length > len(data):
            raise self.error(f"{view_name} (bytes {view_offset} .. {view_offset + view_length}) "
                             f"runs past the end of buffers[{buffer_index}] ({len(data)} bytes)")
        element = size * dtype.itemsize
        stride = self.integer(view, "byteStride", view_name, default=element) if strided else element
        if stride < element:
            raise self.error(f"{view_name}.byteStride {stride} is smaller than the {element}-byte "
                             f"elements of {name}")
        needed = offset + stride * (count - 1) + element
        if needed > view_length:
            raise self.error(f"{name} needs {needed} bytes of {view_name}, which has "
                             f"{view_length} (count, byteOffset or byteStride too large)")
        elements = np.ndarray((count, size), dtype, buffer=data, offset=view_offset + offset,
                              strides=(stride, dtype.itemsize))
        return np.array(elements)  # a copy: the buffer's bytes are not kept alive by the result

    def _apply_sparse(self, sparse, raw: np.ndarray, index: int, name: str) -> np.ndarray:
        where = f"accessors[{index}].sparse"
        if not isinstance(sparse, dict) or not isinstance(sparse.get("indices"), dict) or (
                not isinstance(sparse.get("values"), dict)):
            raise self.error(f"{where} must be an object with 'count', 'indices' and 'values'")
        count = self.integer(sparse, "count", where, minimum=1)
        spec_i, spec_v = sparse["indices"], sparse["values"]
        component = spec_i.get("componentType")
        if not _is_int(component) or (component, False) not in _INDICES:
            raise self.error(f"{where}.indices.componentType must be UNSIGNED_BYTE, "
                             f"UNSIGNED_SHORT or UNSIGNED_INT, got {component!r}")
        # Sparse indices and values are tightly packed: their views' byteStride does not apply.
        positions = self._view_elements(
            spec_i.get("bufferView"), self.integer(spec_i, "byteOffset", f"{where}.indices", 0),
            count, 1, _COMPONENT_DTYPES[component], f"{where}.indices", strided=False)[:, 0]
        positions = positions.astype(np.int64)
        values = self._view_elements(
            spec_v.get("bufferView"), self.integer(spec_v, "byteOffset", f"{where}.values", 0),
            count, raw.shape[1], raw.dtype, f"{where}.values", strided=False)
        if (np.diff(positions) <= 0).any() or positions[-1] >= raw.shape[0]:
            raise self.error(f"{where}.indices must be strictly increasing and below the "
                             f"accessor's count {raw.shape[0]}")
        raw = raw.copy()
        raw[positions] = values
        return raw


def _short_repr(value, limit: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _allowed_text(allowed: frozenset) -> str:
    names = sorted(f"{_COMPONENT_NAMES[c]}{' normalized' if n else ''}" for c, n in allowed)
    return ", ".join(names)


def _normalized_values(raw: np.ndarray, dtype: np.dtype) -> np.ndarray:
    # The specification's decoding: c / (2^b - 1) unsigned, max(c / (2^(b-1) - 1), -1) signed.
    info = np.iinfo(dtype)
    values = raw.astype(np.float64) / float(info.max)
    return np.maximum(values, -1.0) if info.min < 0 else values


def _data_uri(uri: str, doc: _Document, name: str) -> bytes:
    header, comma, payload = uri.partition(",")
    if not comma or not header.endswith(";base64"):
        raise doc.error(f"{name}.uri is a data URI that is not base64-encoded")
    try:
        return base64.b64decode(payload, validate=True)
    except (binascii.Error, ValueError) as exc:
        raise doc.error(f"{name}.uri: bad base64 data: {exc}") from None


def _load_document(path) -> _Document:
    source = os.fspath(path)
    with open_input(source, "a glTF file") as fh:
        data = fh.read()
    if data[:4] == _GLB_MAGIC:
        text, binary_chunk = _glb_chunks(data, source)
    elif Path(source).suffix.lower() == ".glb":
        raise _fail(source, f"not a GLB file (bad magic {data[:4]!r}, expected b'glTF')")
    else:
        text, binary_chunk = data, None
    try:
        gltf = json.loads(text.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise _fail(source, f"the glTF JSON is not valid: {exc}") from None
    if not isinstance(gltf, dict):
        raise _fail(source, "the glTF JSON is not an object")
    asset = gltf.get("asset")
    version = asset.get("version") if isinstance(asset, dict) else None
    if not isinstance(version, str) or version.split(".")[0] != "2":
        raise _fail(source, f"asset.version is {version!r}; only glTF 2.x is read")
    return _Document(source, gltf, binary_chunk)


def _glb_chunks(data: bytes, source: str) -> tuple[bytes, bytes | None]:
    """The JSON chunk and the binary chunk (or None) of a GLB file."""
    if len(data) < _GLB_HEADER.size:
        raise _fail(source, f"truncated GLB: {len(data)} bytes, shorter than its 12-byte header")
    _, version, length = _GLB_HEADER.unpack_from(data)
    if version != 2:
        raise _fail(source, f"GLB container version {version}; only version 2 is read")
    if length > len(data):
        raise _fail(source, f"truncated GLB: the header says {length} bytes, the file has "
                            f"{len(data)}")
    chunks = []
    offset = _GLB_HEADER.size
    while offset < length:
        if offset + _CHUNK_HEADER.size > length:
            raise _fail(source, f"truncated GLB: a chunk header at byte {offset} runs past the end")
        size, kind = _CHUNK_HEADER.unpack_from(data, offset)
        start = offset + _CHUNK_HEADER.size
        if start + size > length:
            raise _fail(source, f"truncated GLB: chunk {len(chunks)} ({size} bytes at byte "
                                f"{start}) runs past the end ({length} bytes)")
        chunks.append((kind, data[start:start + size]))
        offset = start + size + (-size % 4)
    if not chunks or chunks[0][0] != _CHUNK_JSON:
        raise _fail(source, "the GLB's first chunk is not its JSON chunk")
    binary = chunks[1][1] if len(chunks) > 1 and chunks[1][0] == _CHUNK_BIN else None
    return chunks[0][1], binary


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


class _Hierarchy:
    """The nodes: parents, an order with parents before children, and rest transforms."""

    def __init__(self, doc: _Document) -> None:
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

    def _read_rest(self, doc: _Document, node: dict, i: int) -> None:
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

    def _parents_first(self, doc: _Document) -> list[int]:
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
# Animation samplers.


@dataclass(frozen=True)
class _Channel:
    """One animated property of one node: key times (K,) and key values (K, C), or (K, 3, C)
    (in-tangent, value, out-tangent) for a cubic spline."""

    node: int
    path: str
    interpolation: str
    times: np.ndarray
    values: np.ndarray

    def sample(self, t: np.ndarray, tolerance: float) -> np.ndarray:
        """The values (F, C) at times ``t`` (F,).

        A STEP sampler takes a time within ``tolerance`` (seconds) before a key for that key: a
        frame time meant to be on a key may fall a hair before the float32 key time.
        """
        if self.interpolation == "STEP":
            key = np.searchsorted(self.times, t + tolerance, side="right") - 1
            return self.values[np.clip(key, 0, len(self.times) - 1)]
        points = self.values[:, 1] if self.interpolation == "CUBICSPLINE" else self.values
        if len(self.times) == 1:
            return np.repeat(points, len(t), axis=0)
        key = np.clip(np.searchsorted(self.times, t, side="right") - 1, 0, len(self.times) - 2)
        interval = self.times[key + 1] - self.times[key]
        s = np.clip((t - self.times[key]) / interval, 0.0, 1.0)[:, None]
        if self.interpolation == "CUBICSPLINE":
            value = _hermite(points[key], self.values[key, 2], points[key + 1],
                             self.values[key + 1, 0], s, interval[:, None])
        elif self.path == "rotation":
            value = _slerp(points[key], points[key + 1], s)
        else:
            value = (1.0 - s) * points[key] + s * points[key + 1]
        if self.path == "rotation":
            value = value / np.maximum(np.linalg.norm(value, axis=1, keepdims=True), 1e-300)
        return value


def _hermite(p0, out_tangent, p1, in_tangent, s, interval):
    # The glTF cubic spline: tangents are per second, so they are scaled by the key interval.
    s2, s3 = s * s, s * s * s
    return ((2 * s3 - 3 * s2 + 1) * p0 + interval * (s3 - 2 * s2 + s) * out_tangent
            + (-2 * s3 + 3 * s2) * p1 + interval * (s3 - s2) * in_tangent)


def _slerp(q0: np.ndarray, q1: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Spherical linear interpolation of unit quaternions (n, 4) along the shorter arc."""
    q0 = q0 / np.linalg.norm(q0, axis=1, keepdims=True)
    q1 = q1 / np.linalg.norm(q1, axis=1, keepdims=True)
    dot = np.sum(q0 * q1, axis=1, keepdims=True)
    q1 = np.where(dot < 0, -q1, q1)
    dot = np.abs(dot)
    angle = np.arccos(np.clip(dot, -1.0, 1.0))
    sine = np.sin(angle)
    # Nearly equal quaternions: sin(angle) -> 0, and the linear blend is exact to rounding.
    close = sine < 1e-9
    safe = np.where(close, 1.0, sine)
    a = np.where(close, 1.0 - s, np.sin((1.0 - s) * angle) / safe)
    b = np.where(close, s, np.sin(s * angle) / safe)
    return a * q0 + b * q1


@dataclass(frozen=True)
class _Clip:
    index: int
    name: str | None
    channels: list[_Channel]

    @property
    def label(self) -> str:
        return _label("animations", self.index, self.name)

    def key_times(self) -> np.ndarray:
        return np.unique(np.concatenate([c.times for c in self.channels]))


def _label(collection: str, index: int, name) -> str:
    return f"{collection}[{index}] {name!r}" if name else f"{collection}[{index}]"


def _read_clip(doc: _Document, index: int, target_counts: dict[int, int]) -> _Clip:
    where = f"animations[{index}]"
    spec = doc.item("animations", index, where)
    name = spec.get("name") if isinstance(spec.get("name"), str) else None
    label = _label("animations", index, name)
    samplers, channel_specs = spec.get("samplers"), spec.get("channels")
    if not isinstance(samplers, list) or not isinstance(channel_specs, list) or not channel_specs:
        raise doc.error(f"{label} must have a list of samplers and a non-empty list of channels")
    channels = []
    for c, channel in enumerate(channel_specs):
        at = f"{label}.channels[{c}]"
        if not isinstance(channel, dict) or not isinstance(channel.get("target"), dict):
            raise doc.error(f"{at} must be an object with a target")
        target = channel["target"]
        if "node" not in target:
            continue  # a channel for an extension (no node): nothing this reader animates
        node = target["node"]
        doc.item("nodes", node, f"{at}.target.node")
        path = target.get("path")
        if path not in ("translation", "rotation", "scale", "weights"):
            raise doc.error(f"{at}.target.path is {path!r}; expected translation, rotation, "
                            "scale or weights")
        if path != "weights" and "matrix" in doc.items("nodes")[node]:
            raise doc.error(f"{at} animates nodes[{node}], which has a matrix (glTF allows "
                            "animating TRS nodes only)")
        sampler_index = channel.get("sampler")
        if not _is_int(sampler_index) or not 0 <= sampler_index < len(samplers) or not isinstance(
                samplers[sampler_index], dict):
            raise doc.error(f"{at}.sampler {sampler_index!r} is not one of the "
                            f"{len(samplers)} samplers")
        if path == "weights":
            components = target_counts.get(node, 0)
            if components == 0:
                raise doc.error(f"{at} animates the weights of nodes[{node}], whose mesh has no "
                                "morph targets")
        else:
            components = _PATH_COMPONENTS[path]
        channels.append(_read_sampler(doc, samplers[sampler_index], f"{label}.samplers"
                                      f"[{sampler_index}]", node, path, components))
    if not channels:
        raise doc.error(f"{label} animates no node")
    return _Clip(index, name, channels)


def _read_sampler(doc: _Document, sampler: dict, where: str, node: int, path: str,
                  components: int) -> _Channel:
    interpolation = sampler.get("interpolation", "LINEAR")
    if interpolation not in _INTERPOLATIONS:
        raise doc.error(f"{where}.interpolation is {interpolation!r}; expected "
                        f"{', '.join(_INTERPOLATIONS)}")
    times = doc.accessor(sampler.get("input"), f"{where}.input", ("SCALAR",), _FLOATS)[:, 0]
    if (np.diff(times) <= 0).any():
        key = int(np.argmax(np.diff(times) <= 0)) + 1
        raise doc.error(f"{where}.input: key times are not strictly increasing (key {key})")
    if path == "weights":
        values = doc.accessor(sampler.get("output"), f"{where}.output", ("SCALAR",),
                              _FLOATS | _NORMALIZED)
    else:
        allowed = _FLOATS | _NORMALIZED if path == "rotation" else _FLOATS
        kind = "VEC4" if path == "rotation" else "VEC3"
        values = doc.accessor(sampler.get("output"), f"{where}.output", (kind,), allowed)
    per_key = 3 if interpolation == "CUBICSPLINE" else 1
    expected = len(times) * per_key * (components if path == "weights" else 1)
    if values.shape[0] != expected:
        raise doc.error(f"{where}: the output holds {values.shape[0]} elements, but "
                        f"{len(times)} {interpolation} keys of {path} need {expected}")
    shape = (len(times), 3, components) if per_key == 3 else (len(times), components)
    values = values.reshape(shape)
    if path == "rotation":
        points = values[:, 1] if per_key == 3 else values
        zero = np.linalg.norm(points, axis=-1) == 0
        if zero.any():
            raise doc.error(f"{where}.output: key {int(np.argmax(zero))} is the zero quaternion")
    return _Channel(node, path, interpolation, times, values)


# --------------------------------------------------------------------------------------------
# Meshes.


@dataclass(frozen=True)
class _Primitive:
    """One triangle primitive: rest positions (V, 3), local faces (T, 3), morph targets
    (M, V, 3) and skin influences (V, K) (None when unskinned)."""

    positions: np.ndarray
    faces: np.ndarray
    targets: np.ndarray
    joints: np.ndarray | None
    weights: np.ndarray | None


@dataclass(frozen=True)
class _Instance:
    """A node with a mesh: its primitives, its skin (joint nodes and inverse bind matrices) and
    its default morph weights."""

    node: int
    node_name: str | None
    mesh: int
    mesh_name: str | None
    primitives: list[_Primitive]
    skin_joints: np.ndarray | None
    inverse_binds: np.ndarray | None
    default_weights: np.ndarray

    @property
    def label(self) -> str:
        return self.node_name or self.mesh_name or f"node {self.node}"


def _mesh_name(doc: _Document, index: int):
    name = doc.item("meshes", index, f"meshes[{index}]").get("name")
    return name if isinstance(name, str) and name else None


def _node_name(doc: _Document, index: int):
    name = doc.item("nodes", index, f"nodes[{index}]").get("name")
    return name if isinstance(name, str) and name else None


def _target_counts(doc: _Document) -> dict[int, int]:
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


def _read_primitive(doc: _Document, mesh: dict, m: int, p: int, skinned: bool,
                    n_targets: int) -> _Primitive:
    where = f"{_label('meshes', m, _mesh_name(doc, m))}.primitives[{p}]"
    spec = mesh["primitives"][p]
    if not isinstance(spec, dict) or not isinstance(spec.get("attributes"), dict):
        raise doc.error(f"{where} must be an object with attributes")
    mode = spec.get("mode", _TRIANGLES)
    if mode != _TRIANGLES:
        raise doc.error(f"{where} has mode {mode!r} ({_MODE_NAMES.get(mode, 'unknown')}); only "
                        "triangles (mode 4) are read")
    attributes = spec["attributes"]
    if "POSITION" not in attributes:
        raise doc.error(f"{where} has no POSITION attribute")
    position_types = _FLOATS | (_QUANTIZED if doc.quantized else frozenset())
    positions = doc.accessor(attributes["POSITION"], f"{where}.attributes.POSITION", ("VEC3",),
                             position_types)
    count = positions.shape[0]
    faces = _read_faces(doc, spec, where, count)
    targets = _read_targets(doc, spec, where, count, n_targets, position_types)
    joints = weights = None
    if skinned:
        joints, weights = _read_influences(doc, attributes, where, count)
    return _Primitive(positions, faces, targets, joints, weights)


def _read_faces(doc: _Document, spec: dict, where: str, count: int) -> np.ndarray:
    if "indices" in spec:
        indices = doc.accessor(spec["indices"], f"{where}.indices", ("SCALAR",), _INDICES)[:, 0]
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


def _read_targets(doc: _Document, spec: dict, where: str, count: int, n_targets: int,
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


def _same_count(doc: _Document, values: np.ndarray, count: int, where: str) -> np.ndarray:
    if values.shape[0] != count:
        raise doc.error(f"{where} has {values.shape[0]} elements, but POSITION has {count}")
    return values


def _read_influences(doc: _Document, attributes: dict, where: str, count: int):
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
            attributes[joint_key], f"{where}.attributes.{joint_key}", ("VEC4",), _JOINTS),
            count, f"{where}.attributes.{joint_key}"))
        weights.append(_same_count(doc, doc.accessor(
            attributes[weight_key], f"{where}.attributes.{weight_key}", ("VEC4",),
            _FLOATS | _NORMALIZED_UNSIGNED), count, f"{where}.attributes.{weight_key}"))
    return np.concatenate(joints, axis=1), np.concatenate(weights, axis=1)


def _read_skin(doc: _Document, index, where: str):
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
                            ("MAT4",), _FLOATS)
    if matrices.shape[0] < len(joints):
        raise doc.error(f"{name}.inverseBindMatrices has {matrices.shape[0]} matrices for "
                        f"{len(joints)} joints")
    return np.asarray(joints, dtype=np.int64), _column_major(matrices[: len(joints)])


def _read_instance(doc: _Document, node_index: int, n_targets: int) -> _Instance:
    node = doc.item("nodes", node_index, f"nodes[{node_index}]")
    m = node["mesh"]
    mesh = doc.item("meshes", m, f"nodes[{node_index}].mesh")
    label = _label("meshes", m, _mesh_name(doc, m))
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
    return _Instance(node_index, _node_name(doc, node_index), m, _mesh_name(doc, m), primitives,
                     skin_joints, inverse_binds, weights)


# --------------------------------------------------------------------------------------------
# Choosing the clip and the meshes.


def _decimal(text: str) -> int | None:
    """``text`` as an index when it is one ("2"), else None: options from a command line are text."""
    stripped = text.strip()
    return int(stripped) if stripped.isdigit() else None


def _choose_clip(doc: _Document, choice) -> int:
    """The index of the clip ``animation=`` names (a name or an index; None: the only one)."""
    clips = doc.items("animations")
    if not clips:
        raise doc.error("no animation: the file holds no clip to sample ('animations' is empty "
                        "or absent)")
    names = [c.get("name") if isinstance(c, dict) and isinstance(c.get("name"), str) else None
             for c in clips]
    listed = ", ".join(_label("animations", i, n) for i, n in enumerate(names))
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
    if not _is_int(choice):
        raise ValueError(f"animation must be a clip name or index, got {choice!r}")
    if not 0 <= choice < len(clips):
        raise doc.error(f"no clip {choice}; the file has {listed}")
    return choice


def _scene_nodes(doc: _Document, hierarchy: _Hierarchy) -> list[int]:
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


def _choose_instances(doc: _Document, hierarchy: _Hierarchy, choice) -> list[int]:
    """The mesh nodes ``mesh=`` picks: by node or mesh name, or by mesh index (None: all)."""
    mesh_of = {n: doc.items("nodes")[n]["mesh"] for n in _scene_nodes(doc, hierarchy)
               if "mesh" in doc.items("nodes")[n]}
    if not mesh_of:
        raise doc.error("no mesh: no node of the scene has a mesh")
    if choice is None:
        return list(mesh_of)
    listed = ", ".join(f"{_label('nodes', n, _node_name(doc, n))} "
                       f"({_label('meshes', m, _mesh_name(doc, m))})" for n, m in mesh_of.items())
    if isinstance(choice, str):
        named = [n for n, m in mesh_of.items() if choice in (_node_name(doc, n), _mesh_name(doc, m))]
        if named:
            return named
        if _decimal(choice) is None:
            raise doc.error(f"no mesh or mesh node named {choice!r}; the scene has {listed}")
        choice = _decimal(choice)
    if not _is_int(choice):
        raise ValueError(f"mesh must be a mesh name, node name or mesh index, got {choice!r}")
    chosen = [n for n, m in mesh_of.items() if m == choice]
    if not chosen:
        raise doc.error(f"no node of the scene has mesh {choice}; the scene has {listed}")
    return chosen


# --------------------------------------------------------------------------------------------
# Sampling and evaluation.


def _clip_fps(key_times: np.ndarray) -> float:
    """The rate of the uniform grid the key times lie on, or DEFAULT_FPS (see the module)."""
    if len(key_times) < 2:
        return DEFAULT_FPS
    span = key_times[-1] - key_times[0]
    # The smallest gap says how fine the grid is; the whole span gives its step precisely.
    steps = round(span / np.min(np.diff(key_times)))
    step = span / steps
    offsets = (key_times - key_times[0]) / step
    if np.max(np.abs(offsets - np.round(offsets))) > _GRID_TOLERANCE or step * _MAX_KEY_FPS < 1:
        return DEFAULT_FPS
    fps = 1.0 / step
    # Float32 key times give the rate to about 1e-7: 24.0000005 is 24, 12.5000011 is 12.5, but
    # 29.97003 (30000 / 1001) stays what it is.
    snapped = round(fps * _FPS_SNAP_UNITS) / _FPS_SNAP_UNITS
    return float(snapped) if abs(fps - snapped) <= _FPS_SNAP * fps else float(fps)


def _sample_times(doc: _Document, clip: _Clip, key_times: np.ndarray, fps: float) -> np.ndarray:
    """The times of the frames (see the module)."""
    start, end = float(key_times[0]), float(key_times[-1])
    last = max(0, math.ceil((end - start) * fps - _GRID_TOLERANCE))
    if last >= _MAX_FRAMES:
        raise doc.error(f"{clip.label} spans {start:g} .. {end:g} s: {last + 1} frames at {fps:g} "
                        f"fps, more than the {_MAX_FRAMES} read")
    return start + np.arange(last + 1) / fps


def _evaluate(hierarchy: _Hierarchy, clip: _Clip, instances: list[_Instance],
              times: np.ndarray) -> np.ndarray:
    """World-space positions (F, V, 3) float64 of the instances' vertices at ``times``."""
    frames = len(times)
    translation = np.repeat(hierarchy.translation[None], frames, axis=0)
    rotation = np.repeat(hierarchy.rotation[None], frames, axis=0)
    scale = np.repeat(hierarchy.scale[None], frames, axis=0)
    trs = {"translation": translation, "rotation": rotation, "scale": scale}
    weights: dict[int, np.ndarray] = {}
    # A frame a hair before a key (float32 key times) is on it, for the STEP samplers.
    tolerance = _GRID_TOLERANCE * (times[1] - times[0]) if len(times) > 1 else 0.0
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
            points = _morph(primitive, morph)
            if instance.skin_joints is None:
                parts.append(_transform(world[:, instance.node], points))
            else:
                joint_matrices = world[:, instance.skin_joints] @ instance.inverse_binds
                parts.append(_skin(points, primitive.joints, primitive.weights, joint_matrices))
    return np.concatenate(parts, axis=1)


def _morph(primitive: _Primitive, weights: np.ndarray) -> np.ndarray:
    """Morphed positions: (V, 3) when nothing morphs, else (F, V, 3)."""
    active = np.flatnonzero(np.any(weights != 0, axis=0))
    if active.size == 0:
        return primitive.positions
    return primitive.positions + np.einsum("ft,tvc->fvc", weights[:, active],
                                           primitive.targets[active])


def _transform(matrices: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Points (V, 3) or (F, V, 3) through matrices (F, 4, 4): (F, V, 3)."""
    linear, offset = matrices[:, :3, :3], matrices[:, None, :3, 3]
    if points.ndim == 2:
        return np.einsum("fij,vj->fvi", linear, points) + offset
    return np.einsum("fij,fvj->fvi", linear, points) + offset


def _skin(points: np.ndarray, joints: np.ndarray, weights: np.ndarray,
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
    doc = _load_document(path)
    # Absurd but finite values (a translation of 1e300) overflow in the products; validating the
    # positions then names the frame and the vertex, which numpy's warnings would only repeat.
    with np.errstate(over="ignore", invalid="ignore"):
        hierarchy = _Hierarchy(doc)
        target_counts = _target_counts(doc)
        clip = _read_clip(doc, _choose_clip(doc, animation), target_counts)
        instances = [_read_instance(doc, n, target_counts[n])
                     for n in _choose_instances(doc, hierarchy, mesh)]
        key_times = clip.key_times()
        rate = _clip_fps(key_times) if rate is None else rate
        times = _sample_times(doc, clip, key_times, rate)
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


def _merged_faces(instances: list[_Instance]) -> tuple[np.ndarray, list[dict]]:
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


def _mesh_choice(choice, instances: list[_Instance]) -> str | None:
    """``metadata["mesh"]``: the name chosen by, the chosen mesh's name (or "mesh INDEX") when
    chosen by index, the one mesh node's name when there is one, else None (several merged)."""
    if choice is None:
        return instances[0].label if len(instances) == 1 else None
    if any(choice in (i.node_name, i.mesh_name) for i in instances):
        return choice
    return instances[0].mesh_name or f"mesh {instances[0].mesh}"


# --------------------------------------------------------------------------------------------
# The writer.


def _glb_layout(n_frames: int, n_vertices: int, n_faces: int) -> dict:
    """Byte offsets of the binary chunk's parts: indices, base positions, targets, times, weights."""
    index_size = 2 if n_vertices <= 65535 else 4
    layout = {"index_size": index_size}
    offset = 0
    for name, size in (("indices", 3 * n_faces * index_size),
                       ("vertices", 12 * n_vertices * (1 + n_frames)),
                       ("times", 4 * n_frames), ("weights", 4 * n_frames * n_frames)):
        layout[name] = (offset, size)
        offset += size + (-size % 4)
    layout["length"] = offset
    return layout


def _glb_json(frames: np.ndarray, faces: np.ndarray, fps: float, layout: dict) -> dict:
    n_frames, n_vertices = frames.shape[:2]
    accessors = [
        {"bufferView": 0, "componentType": _USHORT if layout["index_size"] == 2 else _UINT,
         "count": 3 * len(faces), "type": "SCALAR"},
        {"bufferView": 1, "byteOffset": 0, "componentType": _FLOAT, "count": n_vertices,
         "type": "VEC3", "min": frames[0].min(axis=0).tolist(),
         "max": frames[0].max(axis=0).tolist()},
    ]
    for k in range(n_frames):
        delta = frames[k] - frames[0]
        accessors.append({
            "bufferView": 1, "byteOffset": 12 * n_vertices * (k + 1), "componentType": _FLOAT,
            "count": n_vertices, "type": "VEC3",
            "min": delta.min(axis=0).tolist(), "max": delta.max(axis=0).tolist()})
    times = np.arange(n_frames, dtype=np.float32) / np.float32(fps)
    accessors.append({"bufferView": 2, "componentType": _FLOAT, "count": n_frames,
                      "type": "SCALAR", "min": [float(times[0])], "max": [float(times[-1])]})
    accessors.append({"bufferView": 3, "componentType": _FLOAT, "count": n_frames * n_frames,
                      "type": "SCALAR"})
    views = [
        {"buffer": 0, "byteOffset": layout["indices"][0], "byteLength": layout["indices"][1],
         "target": 34963},
        {"buffer": 0, "byteOffset": layout["vertices"][0], "byteLength": layout["vertices"][1],
         "byteStride": 12, "target": 34962},
        {"buffer": 0, "byteOffset": layout["times"][0], "byteLength": layout["times"][1]},
        {"buffer": 0, "byteOffset": layout["weights"][0], "byteLength": layout["weights"][1]},
    ]
    weights = [0.0] * n_frames
    weights[0] = 1.0
    return {
        "asset": {"version": "2.0", "generator": "coddyac-batch"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"name": "animation", "mesh": 0}],
        "meshes": [{
            "name": "animation",
            "primitives": [{"attributes": {"POSITION": 1}, "indices": 0, "mode": _TRIANGLES,
                            "targets": [{"POSITION": 2 + k} for k in range(n_frames)]}],
            "weights": weights,
            "extras": {"targetNames": [f"frame_{k:05d}" for k in range(n_frames)]},
        }],
        "animations": [{
            "name": "frames",
            "samplers": [{"input": 2 + n_frames, "output": 3 + n_frames, "interpolation": "STEP"}],
            "channels": [{"sampler": 0, "target": {"node": 0, "path": "weights"}}],
        }],
        "accessors": accessors,
        "bufferViews": views,
        "buffers": [{"byteLength": layout["length"]}],
    }


def _write_glb(fh, frames: np.ndarray, faces: np.ndarray, fps: float) -> None:
    """Write the GLB of frames (F, V, 3) float32 and faces to the binary file ``fh``."""
    n_frames = frames.shape[0]
    layout = _glb_layout(n_frames, frames.shape[1], len(faces))
    text = json.dumps(_glb_json(frames, faces, fps, layout), separators=(",", ":")).encode()
    text += b" " * (-len(text) % 4)
    total = _GLB_HEADER.size + 2 * _CHUNK_HEADER.size + len(text) + layout["length"]
    if total > _GLB_LIMIT:
        raise ValueError(f"the GLB would be {total} bytes, beyond the format's 4 GiB")
    fh.write(_GLB_HEADER.pack(_GLB_MAGIC, 2, total))
    fh.write(_CHUNK_HEADER.pack(len(text), _CHUNK_JSON))
    fh.write(text)
    fh.write(_CHUNK_HEADER.pack(layout["length"], _CHUNK_BIN))
    index_type = "<u2" if layout["index_size"] == 2 else "<u4"
    _write_padded(fh, faces.astype(index_type).tobytes())
    fh.write(frames[0].astype("<f4").tobytes())
    for k in range(n_frames):
        # One target at a time: the differences never exist for every frame at once.
        fh.write((frames[k] - frames[0]).astype("<f4").tobytes())
    _write_padded(fh, (np.arange(n_frames, dtype=np.float32) / np.float32(fps)).tobytes())
    for k in range(n_frames):
        row = np.zeros(n_frames, dtype="<f4")
        row[k] = 1.0
        fh.write(row.tobytes())


def _write_padded(fh, data: bytes) -> None:
    fh.write(data)
    fh.write(b"\0" * (-len(data) % 4))


class GltfSink(Sink):
    """A ``.glb`` output (see the module), gathered in memory and written at :meth:`close`.

    Parameters
    ----------
    path : str or path-like
    n_frames, n_vertices : int
    faces : (T, 3) array_like of integers
    fps : float, optional
        Frames per second of the animation (the input's when known); default
        :data:`DEFAULT_FPS`.
    overwrite : bool
        Replace an existing output (only once the new one is complete).

    Raises
    ------
    ValueError
        Bad shape, faces or ``fps``, or an output beyond the 4 GiB a GLB can hold.
    OutputExistsError
        ``path`` exists and ``overwrite`` is false.
    """

    axis = "frames"

    def __init__(self, path, n_frames, n_vertices, faces, *, fps=None,
                 overwrite: bool = False) -> None:
        super().__init__(path, n_frames, n_vertices)
        self.faces = check_faces(faces, self.n_vertices)
        self.fps = DEFAULT_FPS if fps is None else check_fps(fps)
        layout = _glb_layout(self.n_frames, self.n_vertices, len(self.faces))
        # The JSON (per-target min / max and accessors) is small beside the binary chunk; the
        # check errs on the side of refusing only outputs that certainly cannot fit.
        if layout["length"] > _GLB_LIMIT:
            raise ValueError(f"{self.path}: {self.n_frames} frames of {self.n_vertices} vertices "
                             "as morph targets exceed the 4 GiB a GLB can hold")
        self._overwrite = bool(overwrite)
        _prepare(Path(self.path), self._overwrite)  # OutputExistsError now, not at the end
        if os.path.isdir(self.path):
            raise OutputExistsError(f"{self.path}: output exists and is a directory, not a file")
        self._frames = np.zeros((self.n_frames, self.n_vertices, 3), dtype=np.float32)

    def _write(self, start, stop, block) -> None:
        self._frames[start:stop] = block

    def _finish(self) -> None:
        with atomic_file(self.path, overwrite=self._overwrite) as fh:
            _write_glb(fh, self._frames, self.faces, self.fps)
        self._frames = None

    def _discard(self) -> None:
        self._frames = None
