"""What users pick instead, measured the way the codec is: Draco on every frame (DracoPy, a sweep
of position quantization bits at compression level 7) and the float32 coordinates through zstd
(lossless). Both are optional (``pip install coddyac-batch[peers]``): a missing one is reported
by :func:`available` and skipped, never fatal.

Draco renumbers the vertices of each frame it codes and drops those no face uses; its decoded
frame is matched back to the input's vertex order by the nearest decoded point to each input
vertex that a face uses (scipy's cKDTree), so its error is never overstated by the renumbering
(and, where decoded points coincide, can be understated). The vertices it drops count at no
error (a viewer never draws them); the point says how many there were."""

from __future__ import annotations

import importlib.util
import time

import numpy as np

from coddyac_batch.evaluate.measure import frame_blocks, measured_error

#: Every peer, by the name ``--peers`` takes, and the module it needs.
PEER_MODULES = {"draco": "DracoPy", "zstd": "zstandard"}
#: Draco's compression level (its default; 10 is slowest) and the quantization bits swept.
DRACO_LEVEL = 7
DRACO_BITS = (8, 10, 12, 14)
#: zstd's level for the float32 stream.
ZSTD_LEVEL = 19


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
    from scipy.spatial import cKDTree

    faces = np.asarray(source.faces, dtype=np.uint32)
    used = np.zeros(source.n_vertices, dtype=bool)
    used[faces.ravel()] = True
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
            original = source.read_frames(0, source.n_vertices, f, f + 1)[0]
            out[f - a] = original
            out[f - a, used] = points[cKDTree(points).query(original[used])[1]]
        return out

    error, _, rms, largest = measured_error(source, decoded)
    point = {"method": "draco", "setting": f"{bits} bits", "bytes": sum(map(len, blobs)),
             "compress_s": encode_seconds, "decompress_s": decode_seconds[0], **error,
             "dropped_vertices": int((~used).sum())}
    return point, rms, largest
