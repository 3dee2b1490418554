"""``make bench``: run every benchmark and rewrite BENCHMARKS.md with what was measured.

    python -m benchmarks.run [--quick]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from . import bench_codec, bench_connectivity, bench_entropy, paper, peers, rate_distortion
from .common import REPO, machine, today


def _fmt(x, digits=3):
    return f"{x:.{digits}f}" if isinstance(x, float) else str(x)


def render(results: dict) -> str:
    lines = [
        "# Benchmarks",
        "",
        f"Measured on {results['date']} on {results['machine']}, single-threaded numba kernels,",
        "medians of several runs (first-call compilation excluded). Regenerate with `make bench`.",
        "Data sets are read from `../shared/data` (evaluation only, not in the repository).",
        "",
    ]
    ent = results["entropy"]
    lines += ["## Entropy coder (residual-like data)", "",
              "| stream | encode M symbols/s | decode M symbols/s | bits/value | empirical entropy |",
              "|---|---|---|---|---|"]
    for row in ent["cases"].values():
        lines.append(f"| {row['name']} | {row['encode_msym_s']:.1f} | {row['decode_msym_s']:.1f} | "
                     f"{row['bits_per_value']:.3f} | {row['entropy_bits_per_value']:.3f} |")
    lines += ["", "## Connectivity (EdgeBreaker)", "",
              "Traversal = the EdgeBreaker kernels alone (on the closed manifold after preparation); "
              "whole stage = `encode_connectivity` / `decode_connectivity` including the manifold "
              "preparation, hole filling and entropy coding. Synthetic meshes are so regular that "
              "their rate sits at the stream's padding floor (docs/format/connectivity.md 1.2).", "",
              "| mesh | triangles | traversal encode M tri/s | traversal decode M tri/s | whole stage encode M tri/s | whole stage decode M tri/s | bits/triangle |",
              "|---|---|---|---|---|---|---|"]
    for key, row in results["connectivity"].items():
        if isinstance(row, dict) and "triangles" in row:
            lines.append(f"| {key} | {row['triangles']} | {row['kernel_encode_mtri_s']:.2f} | "
                         f"{row['kernel_decode_mtri_s']:.2f} | {row['encode_mtri_s']:.2f} | "
                         f"{row['decode_mtri_s']:.2f} | {row['bits_per_triangle']:.3f} |")
    lines += ["", "## Whole codec (default profile, --target-kg 0.5)", "",
              "| data | frames x vertices | N | KG | compress (auto N, q) vf/s | compress (fixed N, q) vf/s | decompress vf/s |",
              "|---|---|---|---|---|---|---|"]
    for key, row in results["codec"].items():
        lines.append(f"| {key} | {row['frames']} x {row['vertices']} | {row['basis_size']} | {row['kg']:.3f} | "
                     f"{row['compress_vf_per_s'] / 1e6:.2f} M | {row['compress_fixed_vf_per_s'] / 1e6:.2f} M | "
                     f"{row['decompress_vf_per_s'] / 1e6:.2f} M |")
    pap = results["paper"]
    if pap:
        lines += ["", f"## Paper reproduction: dance, first {pap['frames']} frames, {pap['vertices']} vertices", "",
                  f"`--profile paper --basis N --step {pap['step']}`. \"paper bpvf\" counts as the paper does "
                  "(coded residuals + 64 bits per basis value, connectivity not counted); \"archive bpvf\" is the "
                  "whole archive on disk. The default profile is run with the KG target that gives the paper "
                  "row's MSE (so its MSE is at most the paper row's).", "",
                  "| N | encoded values | entropy bits/value | basis values | total kbit | paper bpvf | archive bpvf | MSE | default N | default MSE | default archive bpvf |",
                  "|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in pap["rows"]:
            lines.append(f"| {r['N']} | {r['encoded_values']} | {r['entropy_bits_per_value']:.4f} | {r['basis_values']} | "
                         f"{r['paper_total_kbit']:.1f} | {r['paper_bpvf']:.3f} | {r['archive_bpvf']:.3f} | {r['mse']:.3g} | "
                         f"{r['default_N']} | {r['default_mse']:.3g} | {r['default_bpvf']:.3f} |")
        lines += ["",
                  "Reading this beside the paper's table (human jump, GUIDE.md section 1): the paper's "
                  "accounting charges 64 N x 3F bits of basis over V x F vertex-frames, i.e. 192 N / V bpvf, "
                  "whatever the frame count. Dance has 7061 vertices against the jump's 15830, so its basis "
                  "alone costs 0.49 bpvf at N = 18 (the jump's: 0.22), and its coded values are spread over "
                  "100 frames instead of 200. The part that measures the coder, the entropy per coded "
                  "value, is in the paper's range (its 2.01 at N = 18 down to 1.78 at N = 30). The jump "
                  "sequence is not among the data here, so its rows are not reproduced."]
    lines += peers.render(results["peers"])
    lines.append("")
    lines += rate_distortion.render(results.get("rate_distortion") or {})
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.run")
    parser.add_argument("--quick", action="store_true", help="fewer repeats (figures are then rougher)")
    parser.add_argument("--json", default=None, help="also write the raw figures to this file")
    args = parser.parse_args(argv)
    repeats = 3 if args.quick else 5
    results = {"date": today(), "machine": machine()}
    results["entropy"] = bench_entropy.run(repeats=repeats)
    results["connectivity"] = bench_connectivity.run(repeats=repeats)
    results["codec"] = bench_codec.run(repeats=3)
    results["paper"] = paper.run()
    results["rate_distortion"] = rate_distortion.run()
    results["peers"] = peers.run("dance")
    path = REPO / "BENCHMARKS.md"
    text = render(results)
    # The out-of-core section comes from `make bench-scale` (far longer to run): keep it.
    from .scale import SECTION
    old = path.read_text() if path.exists() else ""
    if SECTION in old:
        text = text.rstrip() + "\n\n" + old[old.index(SECTION):]
    path.write_text(text)
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2, default=float))
    print(render(results))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
