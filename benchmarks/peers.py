"""What users pick instead, measured here on the same data: Draco on every frame (DracoPy) and
float32 with zstd. Draco renumbers vertices; its error is measured after matching each decoded
vertex to the nearest original vertex of the same frame."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from coddyac_batch import metrics

from .common import load


def zstd_bpvf(vertices: np.ndarray, level: int = 19) -> float:
    import zstandard
    data = zstandard.ZstdCompressor(level=level).compress(np.ascontiguousarray(vertices, np.float32).tobytes())
    return 8 * len(data) / (vertices.shape[0] * vertices.shape[1])


def draco_point(vertices: np.ndarray, faces: np.ndarray, bits: int, level: int = 7) -> dict:
    import DracoPy
    total = 0
    decoded = np.empty_like(vertices)
    for f in range(vertices.shape[0]):
        blob = DracoPy.encode(vertices[f], faces.astype(np.uint32), quantization_bits=bits,
                              compression_level=level)
        total += len(blob)
        mesh = DracoPy.decode(blob)
        points = np.asarray(mesh.points, dtype=np.float32).reshape(-1, 3)
        _, nearest = cKDTree(points).query(vertices[f])
        decoded[f] = points[nearest]
    err = metrics.error_report(vertices, decoded)
    return {"quantization_bits": bits, "bpvf": 8 * total / (vertices.shape[0] * vertices.shape[1]), **err}


def run(name: str = "dance", bits=(8, 10, 12, 14)) -> dict:
    data = load(name)
    if data is None:
        return {}
    vertices, faces = data
    return {"name": name, "frames": vertices.shape[0], "vertices": vertices.shape[1],
            "zstd19_float32_bpvf": zstd_bpvf(vertices),
            "draco": [draco_point(vertices, faces, b) for b in bits]}


if __name__ == "__main__":
    import json
    print(json.dumps(run(), indent=2))
