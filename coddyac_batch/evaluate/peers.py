"""What users pick instead, measured the way the codec is: Draco on every frame (DracoPy, a sweep
of position quantization bits at compression level 7), the float32 coordinates through zstd
(lossless), and glTF morph targets (our .glb of the input) through gltfpack -cc (npm, in web/;
a sweep of position bits), decoded by meshoptimizer's own decoder. Each is optional (``pip
install coddyac-batch[peers]``; node and ``make install``'s ``npm ci`` in web/ for gltfpack): a
missing one is reported by :func:`available` and skipped, never fatal.

Draco renumbers the vertices of each frame it codes and drops those no face uses; its decoded
frame is matched back to the input's vertex order by the nearest decoded point to each input
vertex that a face uses (scipy's cKDTree), so its error is never overstated by the renumbering
(and, where decoded points coincide, can be understated). The vertices it drops count at no
error (a viewer never draws them); the point says how many there were."""

from __future__ import annotations

import importlib.util
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from coddyac_batch.evaluate.measure import frame_blocks, measured_error

#: Every peer, by the name ``--peers`` takes, and the module it needs.
PEER_MODULES = {"draco": "DracoPy", "zstd": "zstandard"}
#: Draco's compression level (its default; 10 is slowest) and the quantization bits swept.
DRACO_LEVEL = 7
DRACO_BITS = (8, 10, 12, 14)
#: zstd's level for the float32 stream.
ZSTD_LEVEL = 19
#: gltfpack's position bits swept (its default is 14), with -cc (meshopt at its higher ratio).
GLTFPACK_BITS = (10, 12, 14)
#: The npm packages of web/ (``npm ci``): gltfpack's command line, and the script that decodes a
#: glb's frames with meshoptimizer's decoder.
WEB = Path(__file__).resolve().parents[2] / "web"
GLTFPACK = WEB / "node_modules" / "gltfpack" / "cli.js"
GLTF_FRAMES = WEB / "tools" / "gltf_frames.mjs"


def gltfpack_missing() -> str | None:
    """Why the gltfpack peer cannot run here (one line), or None."""
    if shutil.which("node") is None:
        return "node is not on PATH (the gltfpack peer runs gltfpack's npm package)"
    if not GLTFPACK.is_file() or not (WEB / "node_modules" / "meshoptimizer").is_dir():
        return f"gltfpack and meshoptimizer are not installed in {WEB}/node_modules (make install runs npm ci there)"
    return None


def available(name: str) -> bool:
    """Whether the peer ``name``'s package is installed."""
    return importlib.util.find_spec(PEER_MODULES[name]) is not None


def zstd_point(source) -> dict:
    """float32 + zstd: the input's frames streamed frame block by frame block into one zstd
    frame (lossless: no error)."""
    import zstandard

    start = time.perf_counter()
    compressor = zstandard.ZstdCompressor(level=ZSTD_LEVEL).compressobj()
    size = 0
    for a, b in frame_blocks(source.n_frames, source.n_vertices):
        size += len(compressor.compress(source.read_frames(0, source.n_vertices, a, b).astype("<f4").tobytes()))
    size += len(compressor.flush())
    seconds = time.perf_counter() - start
    return {"method": "zstd", "setting": f"level {ZSTD_LEVEL}", "bytes": size, "compress_s": seconds,
            "decompress_s": None, "kg": 0.0, "mse": 0.0, "max_error": 0.0,
            "sted": 0.0, "sted_s": 0.0, "sted_t": 0.0}


def draco_point(source, bits: int) -> tuple[dict, np.ndarray, np.ndarray]:
    """Draco on every frame at ``bits`` position bits: the point, and its per-frame RMS and
    largest errors."""
    import DracoPy

    faces = np.asarray(source.faces, dtype=np.uint32)
    used = _used_vertices(source)
    blobs, encode_seconds = [], 0.0
    for f in range(source.n_frames):
        frame = source.read_frames(0, source.n_vertices, f, f + 1)[0]
        start = time.perf_counter()
        blobs.append(DracoPy.encode(frame, faces, quantization_bits=bits, compression_level=DRACO_LEVEL))
        encode_seconds += time.perf_counter() - start

    decode_seconds = [0.0]  # Draco's own decoding, not the matching back to the input's order

    def decoded(a, b):
        out = np.empty((b - a, source.n_vertices, 3), dtype=np.float32)
        for f in range(a, b):
            start = time.perf_counter()
            mesh = DracoPy.decode(blobs[f])
            decode_seconds[0] += time.perf_counter() - start
            points = np.asarray(mesh.points, dtype=np.float32).reshape(-1, 3)
            out[f - a] = _matched(points, source.read_frames(0, source.n_vertices, f, f + 1)[0], used)
        return out

    error, _, rms, largest = measured_error(source, decoded)
    point = {"method": "draco", "setting": f"{bits} bits", "bytes": sum(map(len, blobs)),
             "compress_s": encode_seconds, "decompress_s": decode_seconds[0], **error,
             "dropped_vertices": int((~used).sum())}
    return point, rms, largest


def _used_vertices(source) -> np.ndarray:
    """(V,) bool: the vertices some face uses (the peers that renumber drop the others)."""
    used = np.zeros(source.n_vertices, dtype=bool)
    used[np.asarray(source.faces).ravel()] = True
    return used


def _matched(points: np.ndarray, original: np.ndarray, used: np.ndarray) -> np.ndarray:
    """A decoded frame that renumbered (and may have merged) the vertices, in the input's order:
    each vertex a face uses takes its nearest decoded point; the others keep the input's."""
    from scipy.spatial import cKDTree

    out = original.copy()
    out[used] = points[cKDTree(points).query(original[used])[1]]
    return out


def gltfpack_point(source, bits: int) -> tuple[dict, np.ndarray, np.ndarray]:
    """The input as glTF morph targets (what ``coddyac decompress X.glb`` writes: float32, one
    target a frame) through ``gltfpack -cc -vp bits -af 0`` (no resampling of the frames),
    decoded by meshoptimizer's decoder (``web/tools/gltf_frames.mjs``): the point, and its
    per-frame RMS and largest errors. gltfpack renumbers and merges vertices: each decoded frame
    is matched back to the input's order as Draco's is."""
    from coddyac_batch.io import open_sink

    faces = np.asarray(source.faces)
    used = _used_vertices(source)
    with tempfile.TemporaryDirectory(prefix="coddyac-gltfpack-") as scratch:
        glb, packed, frames_file = (Path(scratch) / name for name in ("input.glb", "packed.glb", "frames.bin"))
        with open_sink(glb, source.n_frames, source.n_vertices, faces, overwrite=True) as sink:
            for a, b in frame_blocks(source.n_frames, source.n_vertices):
                sink.write(a, b, source.read_frames(0, source.n_vertices, a, b))
        start = time.perf_counter()
        subprocess.run(["node", str(GLTFPACK), "-i", str(glb), "-o", str(packed), "-cc", "-vp", str(bits), "-af", "0"],
                       check=True, capture_output=True)
        compress_seconds = time.perf_counter() - start
        start = time.perf_counter()
        subprocess.run(["node", str(GLTF_FRAMES), str(packed), str(frames_file)], check=True, capture_output=True,
                       cwd=WEB)
        decompress_seconds = time.perf_counter() - start
        size = packed.stat().st_size
        raw = frames_file.read_bytes()
    n_frames, n_points = (int(x) for x in np.frombuffer(raw[:8], dtype="<i4"))
    if n_frames != source.n_frames:
        raise RuntimeError(f"gltfpack gave {n_frames} frames of the {source.n_frames}")
    decoded_frames = np.frombuffer(raw[8:], dtype="<f4").reshape(n_frames, n_points, 3)

    def decoded(a, b):
        return np.stack([_matched(decoded_frames[f], source.read_frames(0, source.n_vertices, f, f + 1)[0], used)
                         for f in range(a, b)])

    error, _, rms, largest = measured_error(source, decoded)
    point = {"method": "gltfpack", "setting": f"{bits} bits", "bytes": size, "compress_s": compress_seconds,
             "decompress_s": decompress_seconds, **error, "merged_vertices": int(source.n_vertices - n_points)}
    return point, rms, largest
