"""What a basis per spatial cluster would save (issue 11): the mesh cut into K cells by the
patches' bisection, each cell compressed on its own at the MSE the whole archive has at KG 0.3
(faces across cells dropped), and the bits of the coefficients' parts (residuals, basis, mean)
summed, against the whole archive's. Not part of ``make bench`` (minutes a set).

    python -m benchmarks.cluster_bases NAME [K,K,...]
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from coddyac_batch.patches import bisection_cells

from .common import DATA

COEFFICIENT_PARTS = ("residuals", "basis", "mean")


def _compress(path: Path, kg: float) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        proc = subprocess.run([sys.executable, "-m", "pipelines.cli", "compress", str(path), f"{tmp}/a.zarr",
                               "--target-kg", repr(float(kg)), "--quiet", "--json"], capture_output=True, text=True)
        if proc.returncode:
            raise SystemExit(proc.stderr)
        return json.loads(proc.stdout)


def _coefficient_bits(info: dict) -> int:
    return sum(info["bits"][part] for part in COEFFICIENT_PARTS)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    name, counts = argv[0], [int(k) for k in (argv[1] if len(argv) > 1 else "4,8").split(",")]
    source = DATA / name / f"{name}.npz"
    with np.load(source) as d:
        vertices, faces = d["vertices"].astype(np.float32), d["faces"].astype(np.int64)
    n_vertices = vertices.shape[1]
    whole = _compress(source, 0.3)
    fixed = whole["total_bits"] - _coefficient_bits(whole)
    print(f"{name} at KG 0.3: {whole['total_bits']} bits, of which residuals + basis + mean "
          f"{_coefficient_bits(whole)}")
    for k in counts:
        cells = np.asarray(bisection_cells(n_vertices, faces, -(-n_vertices // k)))
        coefficients = 0
        with tempfile.TemporaryDirectory() as tmp:
            for cell in np.unique(cells):
                ids = np.flatnonzero(cells == cell)
                local = np.full(n_vertices, -1, dtype=np.int64)
                local[ids] = np.arange(len(ids))
                inside = np.all(local[faces] >= 0, axis=1)
                part = vertices[:, ids]
                energy = float(((part - part.mean(axis=1, keepdims=True)).astype(np.float64) ** 2).sum())
                # The same MSE as the whole archive: this cell's KG for that squared error.
                kg = 100 * np.sqrt(whole["mse"] * part.size / max(energy, 1e-300))
                np.savez(f"{tmp}/cell.npz", vertices=part, faces=local[faces[inside]])
                coefficients += _coefficient_bits(_compress(Path(f"{tmp}/cell.npz"), min(kg, 99.0)))
        change = 100 * (coefficients / _coefficient_bits(whole) - 1)
        estimate = fixed + coefficients
        print(f"  {len(np.unique(cells))} cells: residuals + basis + mean {coefficients} ({change:+.1f}%); with the "
              f"mesh, order and metadata coded once: {estimate} bits "
              f"({100 * (estimate / whole['total_bits'] - 1):+.1f}%)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
