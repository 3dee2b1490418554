"""The glTF container: GLB chunks or JSON text, its buffers, and typed access to its JSON and
accessors (:class:`Document`), with the constants of the format that the reader and the writer
share.
"""

from __future__ import annotations

import base64
import binascii
import json
import math
import os
import struct
import urllib.parse
from pathlib import Path

import numpy as np

from coddyac_batch.common.validate import one_line
from coddyac_batch.errors import InputError
from coddyac_batch.io.source import open_input

#: Frames per second of a clip whose key times are not on a uniform grid, and of an output whose
#: input's rate is unknown.
DEFAULT_FPS = 30.0

#: The file suffixes of glTF inputs (``.glb`` is also the output suffix).
GLTF_SUFFIXES = (".glb", ".gltf")

GLB_MAGIC = b"glTF"
GLB_HEADER = struct.Struct("<4sII")
CHUNK_HEADER = struct.Struct("<II")
CHUNK_JSON = 0x4E4F534A
CHUNK_BIN = 0x004E4942

FLOAT, _BYTE, _UBYTE, _SHORT, USHORT, UINT = 5126, 5120, 5121, 5122, 5123, 5125
_COMPONENT_DTYPES = {
    _BYTE: np.dtype("<i1"), _UBYTE: np.dtype("<u1"), _SHORT: np.dtype("<i2"),
    USHORT: np.dtype("<u2"), UINT: np.dtype("<u4"), FLOAT: np.dtype("<f4"),
}
_COMPONENT_NAMES = {
    _BYTE: "BYTE", _UBYTE: "UNSIGNED_BYTE", _SHORT: "SHORT", USHORT: "UNSIGNED_SHORT",
    UINT: "UNSIGNED_INT", FLOAT: "FLOAT",
}
_TYPE_SIZES = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}

# What each use of an accessor allows, as (componentType, normalized) pairs.
FLOATS = frozenset({(FLOAT, False)})
NORMALIZED = frozenset({(c, True) for c in (_BYTE, _UBYTE, _SHORT, USHORT)})
NORMALIZED_UNSIGNED = frozenset({(_UBYTE, True), (USHORT, True)})
INDICES = frozenset({(_UBYTE, False), (USHORT, False), (UINT, False)})
JOINTS = frozenset({(_UBYTE, False), (USHORT, False)})
QUANTIZED = frozenset({(c, n) for c in (_BYTE, _UBYTE, _SHORT, USHORT) for n in (False, True)})

TRIANGLES = 4
MODE_NAMES = {0: "POINTS", 1: "LINES", 2: "LINE_LOOP", 3: "LINE_STRIP", 4: "TRIANGLES",
               5: "TRIANGLE_STRIP", 6: "TRIANGLE_FAN"}
INTERPOLATIONS = ("LINEAR", "STEP", "CUBICSPLINE")
PATH_COMPONENTS = {"translation": 3, "rotation": 4, "scale": 3}

# Required extensions that change what the geometry is; any other (materials, textures, lights)
# leaves the positions as read here.
_GEOMETRY_EXTENSIONS = frozenset({
    "KHR_draco_mesh_compression", "EXT_meshopt_compression", "KHR_meshopt_compression",
    "EXT_mesh_gpu_instancing", "KHR_animation_pointer",
})
_QUANTIZATION = "KHR_mesh_quantization"

# A key time within this fraction of a frame of a grid point lies on it (float32 key times).
GRID_TOLERANCE = 0.01
# A key-grid rate within this relative distance of a multiple of 1 / FPS_SNAP_UNITS is that
# multiple (24, not 24.0000005).
FPS_SNAP = 5e-7
FPS_SNAP_UNITS = 1000
# Key times on a grid finer than this rate are not frames (two keys a hair apart, say).
MAX_KEY_FPS = 1000.0

# Elements an accessor without a buffer view (zeros but for its sparse values) may have: a count
# beyond is corrupt, not a mesh (which would need the memory of its positions too).
_MAX_ZEROS = 2 ** 28

# Frames a clip may give: beyond, a key time is surely corrupt (1e30 s) or the rate absurd.
MAX_FRAMES = 1_000_000

# glTF's own limits: a GLB's lengths are uint32.
GLB_LIMIT = 2 ** 32 - 1


def _fail(source: str, message: str) -> InputError:
    return InputError(f"{source}: {one_line(message)}")


def is_int(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def item_label(collection: str, index: int, name) -> str:
    """How messages name entry ``index`` of a top-level collection (with its name, if any)."""
    return f"{collection}[{index}] {name!r}" if name else f"{collection}[{index}]"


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


class Document:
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
        if not is_int(index) or not 0 <= index < len(items):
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
        if not is_int(value) or value < minimum:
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
        if (not isinstance(kind, str) or kind not in _TYPE_SIZES or not is_int(component)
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
        if component == FLOAT:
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
        if not is_int(component) or (component, False) not in INDICES:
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


def _data_uri(uri: str, doc: Document, name: str) -> bytes:
    header, comma, payload = uri.partition(",")
    if not comma or not header.endswith(";base64"):
        raise doc.error(f"{name}.uri is a data URI that is not base64-encoded")
    try:
        return base64.b64decode(payload, validate=True)
    except (binascii.Error, ValueError) as exc:
        raise doc.error(f"{name}.uri: bad base64 data: {exc}") from None


def load_document(path) -> Document:
    source = os.fspath(path)
    with open_input(source, "a glTF file") as fh:
        data = fh.read()
    if data[:4] == GLB_MAGIC:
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
    return Document(source, gltf, binary_chunk)


def _glb_chunks(data: bytes, source: str) -> tuple[bytes, bytes | None]:
    """The JSON chunk and the binary chunk (or None) of a GLB file."""
    if len(data) < GLB_HEADER.size:
        raise _fail(source, f"truncated GLB: {len(data)} bytes, shorter than its 12-byte header")
    _, version, length = GLB_HEADER.unpack_from(data)
    if version != 2:
        raise _fail(source, f"GLB container version {version}; only version 2 is read")
    if length > len(data):
        raise _fail(source, f"truncated GLB: the header says {length} bytes, the file has "
                            f"{len(data)}")
    chunks = []
    offset = GLB_HEADER.size
    while offset < length:
        if offset + CHUNK_HEADER.size > length:
            raise _fail(source, f"truncated GLB: a chunk header at byte {offset} runs past the end")
        size, kind = CHUNK_HEADER.unpack_from(data, offset)
        start = offset + CHUNK_HEADER.size
        if start + size > length:
            raise _fail(source, f"truncated GLB: chunk {len(chunks)} ({size} bytes at byte "
                                f"{start}) runs past the end ({length} bytes)")
        chunks.append((kind, data[start:start + size]))
        offset = start + size + (-size % 4)
    if not chunks or chunks[0][0] != CHUNK_JSON:
        raise _fail(source, "the GLB's first chunk is not its JSON chunk")
    binary = chunks[1][1] if len(chunks) > 1 and chunks[1][0] == CHUNK_BIN else None
    return chunks[0][1], binary
