"""The glTF writer: frame 0 with one morph target per frame and a ``STEP`` animation of their
weights (:class:`GltfSink`), as a ``.glb`` (one file: the JSON and the binary buffer as its two
chunks) or as a ``.gltf`` (the JSON text, its buffer in ``NAME.bin`` beside it, referenced by that
relative URI). The two containers hold the same JSON but for the buffer's ``uri``, and the same
buffer bytes.
"""

from __future__ import annotations

import json
import urllib.parse
from pathlib import Path

import numpy as np

from coddyac_batch.io.gltf.document import (
    CHUNK_BIN,
    CHUNK_HEADER,
    CHUNK_JSON,
    DEFAULT_FPS,
    FLOAT,
    GLB_HEADER,
    GLB_LIMIT,
    GLB_MAGIC,
    TRIANGLES,
    UINT,
    USHORT,
    check_fps,
)
from coddyac_batch.io.sink import Sink, check_faces
from coddyac_batch.storage.atomic import atomic_file, prepare_file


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


def _glb_json(frames: np.ndarray, faces: np.ndarray, fps: float, layout: dict,
              uri: str | None = None) -> dict:
    """The glTF JSON of the frames; ``uri`` is the buffer's file (None: a GLB's binary chunk)."""
    n_frames, n_vertices = frames.shape[:2]
    accessors = [
        {"bufferView": 0, "componentType": USHORT if layout["index_size"] == 2 else UINT,
         "count": 3 * len(faces), "type": "SCALAR"},
        {"bufferView": 1, "byteOffset": 0, "componentType": FLOAT, "count": n_vertices,
         "type": "VEC3", "min": frames[0].min(axis=0).tolist(),
         "max": frames[0].max(axis=0).tolist()},
    ]
    for k in range(n_frames):
        delta = frames[k] - frames[0]
        accessors.append({
            "bufferView": 1, "byteOffset": 12 * n_vertices * (k + 1), "componentType": FLOAT,
            "count": n_vertices, "type": "VEC3",
            "min": delta.min(axis=0).tolist(), "max": delta.max(axis=0).tolist()})
    times = np.arange(n_frames, dtype=np.float32) / np.float32(fps)
    accessors.append({"bufferView": 2, "componentType": FLOAT, "count": n_frames,
                      "type": "SCALAR", "min": [float(times[0])], "max": [float(times[-1])]})
    accessors.append({"bufferView": 3, "componentType": FLOAT, "count": n_frames * n_frames,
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
            "primitives": [{"attributes": {"POSITION": 1}, "indices": 0, "mode": TRIANGLES,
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
        "buffers": [{"byteLength": layout["length"], **({"uri": uri} if uri else {})}],
    }


def _write_glb(fh, frames: np.ndarray, faces: np.ndarray, fps: float) -> None:
    """Write the GLB of frames (F, V, 3) float32 and faces to the binary file ``fh``."""
    layout = _glb_layout(frames.shape[0], frames.shape[1], len(faces))
    text = json.dumps(_glb_json(frames, faces, fps, layout), separators=(",", ":")).encode()
    text += b" " * (-len(text) % 4)
    total = GLB_HEADER.size + 2 * CHUNK_HEADER.size + len(text) + layout["length"]
    if total > GLB_LIMIT:
        raise ValueError(f"the GLB would be {total} bytes, beyond the format's 4 GiB")
    fh.write(GLB_HEADER.pack(GLB_MAGIC, 2, total))
    fh.write(CHUNK_HEADER.pack(len(text), CHUNK_JSON))
    fh.write(text)
    fh.write(CHUNK_HEADER.pack(layout["length"], CHUNK_BIN))
    _write_buffer(fh, frames, faces, fps, layout)


def _write_gltf(fh, bin_fh, uri: str, frames: np.ndarray, faces: np.ndarray, fps: float) -> None:
    """Write the glTF JSON of the frames to ``fh`` and its buffer, the file ``uri``, to ``bin_fh``."""
    layout = _glb_layout(frames.shape[0], frames.shape[1], len(faces))
    fh.write(json.dumps(_glb_json(frames, faces, fps, layout, uri), separators=(",", ":")).encode())
    _write_buffer(bin_fh, frames, faces, fps, layout)


def _write_buffer(fh, frames: np.ndarray, faces: np.ndarray, fps: float, layout: dict) -> None:
    """Write the binary buffer the JSON's accessors point into: indices, frame 0, the targets,
    the key times and the weights, in the order of ``layout``."""
    n_frames = frames.shape[0]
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
    """A ``.glb`` or ``.gltf`` output (see the module), gathered in memory and written at
    :meth:`close`.

    Parameters
    ----------
    path : str or path-like
        A path ending in ``.gltf`` gets the JSON text there and its buffer in the ``.bin`` file of
        the same name beside it; any other path a GLB.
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
        Bad shape, faces or ``fps``, or a GLB beyond the 4 GiB it can hold.
    OutputExistsError
        ``path`` (or a ``.gltf``'s buffer file) exists and ``overwrite`` is false.
    """

    axis = "frames"

    def __init__(self, path, n_frames, n_vertices, faces, *, fps=None,
                 overwrite: bool = False) -> None:
        super().__init__(path, n_frames, n_vertices)
        self.faces = check_faces(faces, self.n_vertices)
        self.fps = DEFAULT_FPS if fps is None else check_fps(fps)
        target = Path(self.path)
        #: The buffer file of a .gltf output; None for a GLB, whose buffer is its binary chunk.
        self.buffer_path = target.with_suffix(".bin") if target.suffix.lower() == ".gltf" else None
        layout = _glb_layout(self.n_frames, self.n_vertices, len(self.faces))
        # The JSON (per-target min / max and accessors) is small beside the binary chunk; the
        # check errs on the side of refusing only outputs that certainly cannot fit.
        if self.buffer_path is None and layout["length"] > GLB_LIMIT:
            raise ValueError(f"{self.path}: {self.n_frames} frames of {self.n_vertices} vertices "
                             "as morph targets exceed the 4 GiB a GLB can hold")
        self._overwrite = bool(overwrite)
        # OutputExistsError now, not at the end.
        for output in (target, self.buffer_path):
            if output is not None:
                prepare_file(output, self._overwrite)
        self._frames = np.zeros((self.n_frames, self.n_vertices, 3), dtype=np.float32)

    def _write(self, start, stop, block) -> None:
        self._frames[start:stop] = block

    def _finish(self) -> None:
        if self.buffer_path is None:
            with atomic_file(self.path, overwrite=self._overwrite) as fh:
                _write_glb(fh, self._frames, self.faces, self.fps)
        else:
            # Both files are built under temporary names; the buffer is renamed into place
            # first (the inner block ends first), so a .gltf under its name always has its
            # buffer beside it.
            with atomic_file(self.path, overwrite=self._overwrite) as fh, \
                    atomic_file(self.buffer_path, overwrite=self._overwrite) as bin_fh:
                _write_gltf(fh, bin_fh, urllib.parse.quote(self.buffer_path.name), self._frames, self.faces, self.fps)
        self._frames = None

    def _discard(self) -> None:
        self._frames = None
