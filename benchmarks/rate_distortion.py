"""Rate/distortion of the default profile on the five sets issue 11 measures: the whole archive's
bpvf at KG 2, 1, 0.5, 0.3 and 0.15 against the baseline the issue started from, where the bits
go at KG 0.3 (by part, and the residuals by coefficient band against their order-0 entropy).

    python -m benchmarks.rate_distortion      (make bench runs it too)
"""

from __future__ import annotations

import statistics
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np

from coddyac_batch.archive import read_archive
from coddyac_batch.archive.format import header_cells
from coddyac_batch.codec import decoder
from coddyac_batch.codec.readers import v5
from coddyac_batch.codec.settings import Settings
from coddyac_batch.entropy import encode_residual_matrix
from coddyac_batch.patches import patch_coding
from coddyac_batch.predict import residuals_from_coefficients
from pipelines.compress import compress

from .common import DATA

SETS = ("dance", "chicken_crossing", "horse_gallop", "elephant_gallop", "cow")
LEVELS = (2.0, 1.0, 0.5, 0.3, 0.15)
#: bpvf of the whole archive before issue 11's work (commit e10aeaa, measured 2026-12-16 with
#: this module's settings): the numbers every change is held against.
BASELINE = {
    "dance": (0.1490, 0.2229, 0.3178, 0.3974, 0.5221),
    "chicken_crossing": (0.2509, 0.3849, 0.5547, 0.7014, 0.9291),
    "horse_gallop": (0.4896, 0.7118, 1.0879, 1.4701, 2.0933),
    "elephant_gallop": (0.3356, 0.4516, 0.6292, 0.8239, 1.1763),
    "cow": (0.3118, 0.5944, 1.0931, 1.6735, 2.7338),
}
PARTS = ("residuals", "basis", "mean", "connectivity", "order", "other")
BANDS = ((0, 4), (4, 8), (8, 16), (16, 32), (32, 64), (64, 128), (128, 256))


def _order0_bits(values: np.ndarray) -> float:
    _, counts = np.unique(values, return_counts=True)
    p = counts / counts.sum()
    return float(-(counts * np.log2(p)).sum())


def _bands(path: Path) -> list[dict]:
    """The residuals of an archive by coefficient band: the coder's bits per value (each patch's
    stream coded again one band's columns at a time would change its contexts, so the band's
    share is its order-0 entropy's share of the patch's real stream) and the order-0 entropy.
    A patch codes its cell's N columns: a band counts the patches that have its columns."""
    contents = read_archive(path)
    h = contents.header
    quantized, _, _ = decoder.coefficients(contents)
    _, pieces = v5.mesh(contents, str(path))
    sizes = [cell.basis_size for cell in header_cells(h) for _ in range(cell.patches)]
    width = h["basis_size"]
    columns, coded = [[] for _ in range(width)], 0
    # Squared coefficients, and squared residuals with the archive's predictor and with the plain
    # average of the parallelograms, per coefficient: the prediction gain.
    energy = np.zeros((3, width))
    for (faces, owned), n in zip(pieces, sizes):
        coding = patch_coding(faces, owned, h["predictor"])
        q = quantized[coding.owned, :n].astype(np.int64)
        r = residuals_from_coefficients(q, coding.plan)
        plain = residuals_from_coefficients(q, replace(coding.plan, adaptive=False))
        coded += 8 * len(encode_residual_matrix(r))  # what coding.residual_stream writes
        for k in range(n):
            columns[k].append(r[:, k])
        energy[:, :n] += [(q.astype(float) ** 2).sum(0), (r.astype(float) ** 2).sum(0),
                          (plain.astype(float) ** 2).sum(0)]
    columns = [np.concatenate(c) for c in columns]
    entropy = np.array([_order0_bits(c) for c in columns])
    rows = []
    for a, b in BANDS:
        if a >= len(columns):
            break
        b = min(b, len(columns))
        share = entropy[a:b].sum() / max(entropy.sum(), 1e-300)
        values = sum(len(c) for c in columns[a:b])
        coefficient, residual, averaged = energy[:, a:b].sum(axis=1)
        rows.append({"band": f"{a}-{b - 1}", "order0": float(entropy[a:b].sum() / values),
                     "coded": float(coded * share / values), "share": float(share),
                     "gain": float(residual / max(coefficient, 1e-300)),
                     "gain_plain": float(averaged / max(coefficient, 1e-300))})
    return rows


def _sizes(cells: list[dict]) -> str:
    """N, or the cells' range of N and their count."""
    sizes = [c["basis_size"] for c in cells]
    return str(sizes[0]) if len(sizes) == 1 else f"{min(sizes)}-{max(sizes)} ({len(sizes)} cells)"


def run() -> dict:
    out = {}
    for name in SETS:
        path = DATA / name / f"{name}.npz"
        if not path.is_file():
            continue
        rows = []
        for kg in LEVELS:
            with tempfile.TemporaryDirectory() as tmp:
                archive = Path(tmp) / "a.zarr"
                info = compress(path, archive, Settings(target_kg=kg))
                row = {"kg": info["kg"], "bpvf": info["bpvf"], "N": _sizes(info["cells"]),
                       "predictor": info["predictor"],
                       "parts": {k: info["bits"][k] / info["total_bits"] for k in PARTS}}
                if kg == 0.3:
                    row["bands"] = _bands(archive)
                rows.append(row)
        out[name] = rows
    return out


def render(results: dict) -> list[str]:
    if not results:
        return []
    lines = ["## Rate/distortion (default profile, whole archive on disk)", "",
             "bpvf at each KG target, and its change from the baseline issue 11 started from "
             "(commit e10aeaa, the same day and settings).", "",
             "| data | " + " | ".join(f"KG {kg:g}" for kg in LEVELS) + " | N at 0.3 | predictor at 0.3 |",
             "|---|" + "---|" * (len(LEVELS) + 2)]
    changes = {kg: [] for kg in LEVELS}
    for name, rows in results.items():
        cells = []
        for kg, row, base in zip(LEVELS, rows, BASELINE[name]):
            change = 100 * (row["bpvf"] / base - 1)
            changes[kg].append((row["bpvf"], base))
            cells.append(f"{row['bpvf']:.3f} ({change:+.1f}%)")
        at = rows[LEVELS.index(0.3)]
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {at['N']} | {at['predictor']} |")
    medians, median_changes = [], []
    for kg in LEVELS:
        now, base = (statistics.median(v) for v in zip(*changes[kg]))
        medians.append(f"{now:.3f} ({100 * (now / base - 1):+.1f}%)")
        median_changes.append(f"{100 * statistics.median(a / b - 1 for a, b in changes[kg]):+.1f}%")
    lines += ["| median | " + " | ".join(medians) + " | | |",
              "| median of the changes | " + " | ".join(median_changes) + " | | |", "",
              "Where the bits go at KG 0.3, by part (percent of the archive):", "",
              "| data | " + " | ".join(PARTS) + " |", "|---|" + "---|" * len(PARTS)]
    for name, rows in results.items():
        parts = rows[LEVELS.index(0.3)]["parts"]
        lines.append(f"| {name} | " + " | ".join(f"{100 * parts[p]:.1f}" for p in PARTS) + " |")
    lines += ["", "The residuals at KG 0.3 by coefficient band: bits per coded value (the patch streams' "
              "bits shared out by each band's order-0 entropy), the order-0 entropy of the same "
              "residuals per coefficient, the band's share of the residual bits, and the prediction "
              "gain, residual energy / coefficient energy (quantized units), with the archive's "
              "predictor and with the plain average of the parallelograms it improves on:", "",
              "| data | band | coded bits/value | order-0 entropy bits/value | share | residual / coefficient "
              "energy | with the plain average |", "|---|---|---|---|---|---|---|"]
    for name, rows in results.items():
        for band in rows[LEVELS.index(0.3)]["bands"]:
            lines.append(f"| {name} | {band['band']} | {band['coded']:.3f} | {band['order0']:.3f} | "
                         f"{100 * band['share']:.1f}% | {band['gain']:.4f} | {band['gain_plain']:.4f} |")
    return lines + [""] + TECHNIQUES


#: What was tried for issue 11, each measured on the KG 0.3 archives of the five sets (residual
#: bits: the archive's quantized coefficients coded again with the change; bpvf: whole archives
#: written again), 2026-12-16. Kept only what pays on every set.
TECHNIQUES = [
    "Techniques tried for issue 11 (measured 2026-12-16 at KG 0.3; \"residual bits\": the archives' own "
    "quantized coefficients coded again with the change):", "",
    "| technique | measured effect | kept |", "|---|---|---|",
    "| adaptive parallelogram weights: each of a vertex's parallelograms weighed, coefficient by coefficient, "
    "by its squared error on the vertex's earlier coefficients (w = 1 / (E + 4); predictor "
    "`weighted-parallelogram`, format version 6) | residual bits -7.7% dance, -7.0% horse, -5.3% cow, -3.4% chicken, "
    "-1.2% elephant; whole archives in the table above | yes; the encoder falls back to the plain average where "
    "the sampled patches code smaller with it (elephant at KG 2) |",
    "| a basis per spatial cluster: the mesh cut into 4-16 cells by the patches' bisection, each cell compressed on "
    "its own at the whole archive's MSE (faces across cells dropped) | residuals + basis + mean at 8 cells: dance "
    "-28%, chicken -31%, horse -26%, cow -23% (-24% at 4), elephant -41% (-48% at 16). With the mesh, vertex order "
    "and metadata coded once as today, the archive would be 22-38% smaller than now (median about -26%; "
    "`python -m benchmarks.cluster_bases NAME K`) | built as the next row |",
    "| cells (format version 7): the mesh cut into 2, 4, 8 or 16 patches by the same bisection, each patch a cell "
    "with its own basis, mean and step, the error budget shared at one MSE, the level of the fewest measured bits "
    "kept (one basis included), on meshes whose every patch is in the rate sample (up to 75 000 vertices) | whole "
    "archives in the table above: at KG 0.3 -26% (cow) to -38% (elephant) against the baseline, -23% to -37% "
    "against version 6 (the table before this change: 0.376, 0.685, 1.390, 0.816, 1.616); at KG 1 -13% to -26% "
    "(2026-12-20). Cells of at least 1024 vertices instead of 256 (cow and chicken then get 2 cells, dance 4): "
    "KG 0.3 median -24.9% instead of -30.9%, KG 1 -17.7% instead of -23.5%. Compressing and decoding take longer "
    "(the paragraph below) | yes |",
    "| the weights with forgetting (E x 7/8, 3/4, 1/2 a coefficient), errors scaled by the coefficient's magnitude, "
    "floor 2 or 8 instead of 4 | residual bits -1.4% to +2.8% (dance, cow, horse), no setting better on all three | no |",
    "| the same weights from the first 4 coefficients only, for the rest (two-pass) | bands >= 4: -8.5% dance, "
    "-4.4% cow | no: the one-pass weights above do better |",
    "| least-squares scale of the prediction per coefficient | order-0 entropy +0.1% dance (scales 0.8-1.0) | no |",
    "| residual contexts from the neighbours' residual magnitudes (32 bands x 5 levels, x 2 for a zero previous "
    "coefficient) | with the plain average: residual bits -4.1% dance, -1.7% cow, -1.5% elephant; with the adaptive "
    "weights: -2.1% dance, -1.8% chicken, -1.7% elephant, -0.8% cow, +0.6% horse | no: 1-2% for a new decoder kernel |",
    "| dead-zone rounding (offset 0.05-0.15 toward zero) | dance: more bits at equal KG (0.2685 vs 0.2659 residual "
    "bpvf at KG 0.299) | no |",
    "| vertex order from the gate vertices' ids (instead of the previous vertex's, RECENT ranges) | elephant: 9.1-12.8 "
    "bits a vertex (class entropy) against the stream's 7.05 | no |",
    "| other model adaptation (increment 16-32, limit 2^15-2^16) | residual bits +0.1 to +1.3% | no |",
    "| rate-distortion optimised rounding (per value, D + lambda R, in coding order) | residual bits -5% on dance at "
    "equal KG (lambda 0.1, step x 0.9) | not yet: quantization must move after prediction, and max error needs a "
    "pass over the input after it |",
    "| basis / coefficient error split x 0.5, x 2, x 4 (today: 3F : V) | cow and chicken +0.3% to +4.5% at every "
    "factor; dance -0.5% at x 2 and x 4, +1.6% at x 0.5 | no |",
    "",
    "The coder is within 4% of the residuals' order-0 entropy in every band (table above): an ideal "
    "coder of these residuals would save little. With cells, the bases are now 24-46% of the archives of "
    "dance, chicken_crossing, horse_gallop and cow (11% of elephant_gallop's), the residuals 42-52%, and the "
    "vertex order 29% of elephant_gallop's and 14% of horse_gallop's (the input's vertex order is restored "
    "exactly). The next step by these numbers: code the cells' bases better (predicted from each other and along "
    "time, with precision by energy), then better prediction of the low bands and the vertex order.",
    "",
    "Decoding with the adaptive weights (decoder.decode at KG 0.3, medians of 7, the code before and after run "
    "alternately twice, 2026-12-16): dance 0.061-0.062 s -> 0.066-0.069 s, horse_gallop 0.047-0.055 s -> "
    "0.052 s, chicken_crossing 0.047-0.056 s -> 0.047-0.050 s: within the 20% issue 11 allows.",
    "",
    "Time with cells (format version 7 against version 6, commit 74d6085, the same machine minutes apart, "
    "2026-12-20; KG 0.3; two sessions of runs, the second after the plan and boundary-loop fixes). Decoding "
    "(decoder.decode, medians of 7, old and new alternating twice a session): dance 0.049-0.069 s -> "
    "0.052-0.081 s (8 cells), chicken_crossing 0.036-0.052 -> 0.043-0.060 (4), horse_gallop 0.041-0.049 -> "
    "0.064-0.089 (16), elephant_gallop 0.170-0.227 -> 0.219-0.279 (16), cow 0.033-0.048 -> 0.042-0.053 (4): "
    "5-75% slower in the second session, NOT within the 20% issue 11 allows where the cells are small. Each cell "
    "is a patch decoded on its own, about 1.3 ms of fixed work a patch (its traversal rebuilt, its blob read "
    "through zarr: 0.35 ms a read) and the partition of the mesh into 16 cells (6 ms on horse_gallop). "
    "Compressing (encoder.encode, fastest of 3): dance 0.52-0.61 -> 2.56-3.07 s, chicken_crossing 0.78-0.83 -> "
    "2.56-2.99, horse_gallop 0.31-0.34 -> 1.08-1.30, elephant_gallop 1.51-1.59 -> 3.76-4.40, cow 0.49-0.55 -> "
    "1.93: every level's rate is measured (elephant: 31 cells' searches code 227 patches, 2.6 s of the 4.4) and "
    "every cell's Gram matrix decomposed (chicken_crossing: 7 of 1200 x 1200, 1.8 s).",
    "",
]


if __name__ == "__main__":
    print("\n".join(render(run())))
