"""Reproduction of the paper's table on dance (first 100 frames): --profile paper for N = 18..30,
rate counted as the paper does (coded residuals + 64-bit basis) and as the whole archive, beside
the default profile at the same MSE.

The paper gives no step; 0.01 (dance is about 2 units tall) puts the residual entropy in the
paper's range (about 2.2 bits per value at N = 18 down to 1.75 at N = 30)."""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

from coddyac_batch.archive import stored_bits, write_archive
from coddyac_batch.codec import encoder
from coddyac_batch.codec.settings import Settings
from coddyac_batch.metrics import error_report  # noqa: F401  (same metric the archive stores)
from coddyac_batch.pca import gram_chunk
from coddyac_batch.pca.gram import centered_energy

from .common import load

BASIS_SIZES = (18, 20, 22, 24, 26, 28, 30)


def _archive_bits(result) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        path = write_archive(Path(tmp) / "a.zarr", result.contents)
        return stored_bits(path)


def run(step: float = 0.01, frames: int = 100) -> dict:
    data = load("dance", frames)
    if data is None:
        return {}
    vertices, faces = data
    f, v, _ = vertices.shape
    denominator = centered_energy(gram_chunk(vertices))
    rows = []
    for n in BASIS_SIZES:
        paper = encoder.encode(vertices, faces, Settings(profile="paper", basis_size=n, step=step))
        bits = _archive_bits(paper)
        coded_values = paper.contents.header["basis_size"] * v
        residual_bits = bits["residuals"]
        basis_values = 3 * f * n
        paper_total = residual_bits + 64 * basis_values
        mse = paper.error["mse"]
        # KG target giving the same MSE: ||A - A'||^2 = 3 V F mse.
        target_kg = 100 * math.sqrt(3 * v * f * mse / denominator)
        default = encoder.encode(vertices, faces, Settings(target_kg=target_kg))
        dbits = _archive_bits(default)
        rows.append({
            "N": n,
            "encoded_values": coded_values,
            "entropy_bits_per_value": residual_bits / coded_values,
            "basis_values": basis_values,
            "paper_total_kbit": paper_total / 1000,
            "paper_bpvf": paper_total / (v * f),
            "archive_bpvf": bits["total"] / (v * f),
            "mse": mse,
            "kg": paper.error["kg"],
            "default_N": default.contents.header["basis_size"],
            "default_mse": default.error["mse"],
            "default_bpvf": dbits["total"] / (v * f),
        })
    return {"frames": f, "vertices": v, "step": step, "rows": rows}


if __name__ == "__main__":
    import json
    print(json.dumps(run(), indent=2))
