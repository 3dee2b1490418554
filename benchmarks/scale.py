"""``make bench-scale``: compress and decompress Loop-subdivided sequences out of core, measuring
peak resident memory and time with /usr/bin/time -v, beside the bare two-pass PCA of the same
data (Gram + projection in numpy over the same chunks), and the speedup from 1 to 2 workers.
Each sequence is compressed from a trajectory store and from a PC2 point cache with a PLY faces
mesh (the same vertices), each beside the bare PCA of the same input. Results are appended to
BENCHMARKS.md (section "Scale").

    python -m benchmarks.scale [--cases NAME:LEVELS:FRAMES[:COPIES] ...] [--scratch DIR] [--no-profile]

A case with COPIES > 1 places that many copies of the subdivided sequence side by side
(``tools.point_cache_mesh``: a PC2 and an OBJ faces mesh; the store is ingested from them), so
that the defaults land near issue 26's 250k and 1M vertices. Each case is also decompressed to
.npz and .glb, and the 250k case's compress and decompress are profiled with py-spy (every
thread; where the time goes, by function) when py-spy is installed.
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from .common import DATA, machine, today, write_generated_section

DEFAULT_CASES = ("horse_gallop:2:200:2", "elephant_gallop:1:200:6")
#: Runs of the timed compress (2 workers) and of the bare PCA; their medians are reported.
REPEATS = 3
SECTION = "## Scale (out of core)"
#: Patch size of the measured runs (the size the targets are stated for; the CLI default is larger).
PATCH_VERTICES = 32768
#: Largest input also compressed as a single patch, to measure what cutting into patches costs.
ONE_PATCH_LIMIT = 700_000


def _median(runs: list[dict]) -> dict:
    """Median seconds and median peak memory of repeated runs."""
    return {"seconds": statistics.median(r["seconds"] for r in runs),
            "peak_rss_mb": statistics.median(r["peak_rss_mb"] for r in runs), "stdout": runs[0]["stdout"]}


def _timed(cmd: list[str]) -> dict:
    """Run ``cmd`` under /usr/bin/time -v: wall seconds and peak resident set (MB)."""
    proc = subprocess.run(["/usr/bin/time", "-v", *cmd], capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{proc.stderr[-2000:]}")
    rss = int(re.search(r"Maximum resident set size \(kbytes\): (\d+)", proc.stderr).group(1))
    wall = re.search(r"Elapsed \(wall clock\) time \(h:mm:ss or m:ss\): ([\d:.]+)", proc.stderr).group(1)
    seconds = sum(float(x) * 60 ** i for i, x in enumerate(reversed(wall.split(":"))))
    return {"seconds": seconds, "peak_rss_mb": rss / 1024, "stdout": proc.stdout}


BARE_PCA = r'''
import sys, numpy as np
from coddyac_batch.io import open_source
from coddyac_batch.pca import trajectories
path, n = sys.argv[1], int(sys.argv[2])
with open_source(path, faces=sys.argv[3] if len(sys.argv) > 3 else None) as s:
    spans = [(a, min(s.n_vertices, a + 65536)) for a in range(0, s.n_vertices, 65536)]
    gram = 0
    for a, b in spans:
        x = trajectories(s.read(a, b)); gram = gram + x @ x.T
    w, v = np.linalg.eigh(gram); basis = v[:, ::-1][:, :n]
    total = 0.0
    for a, b in spans:
        total += float(np.abs(basis.T @ trajectories(s.read(a, b))).sum())
print(total)
'''


def point_cache_of(store: Path, pc2: Path, faces: Path) -> None:
    """The store's vertices as a PC2 file and its faces as a binary PLY, chunk by chunk."""
    import trimesh

    from coddyac_batch.io import StoreSource, open_sink

    with StoreSource(store) as source, open_sink(pc2, source.n_frames, source.n_vertices, None, overwrite=True,
                                                  axis="vertices") as sink:
        step = source.chunk_vertices
        for a in range(0, source.n_vertices, step):
            b = min(source.n_vertices, a + step)
            sink.write(a, b, source.read(a, b))
        trimesh.Trimesh(np.zeros((source.n_vertices, 3)), source.faces, process=False).export(faces)


#: open_archive from a fresh process: the time to the first frame (opening, the coefficients
#: decoded, one product), then frames one at a time.
RANDOM_ACCESS = r'''
import json, sys, time
start = time.perf_counter()
import coddyac_batch
anim = coddyac_batch.open_archive(sys.argv[1])
anim.frame(0)
first = time.perf_counter() - start
start = time.perf_counter()
for i in range(1, len(anim)):
    anim.frame(i)
print(json.dumps({"first_frame_s": first, "frames_per_s": (len(anim) - 1) / (time.perf_counter() - start)}))
'''


def _inputs(name: str, levels: int, frames: int, copies: int, scratch: Path, coddyac: str) -> tuple[Path, Path, Path]:
    """(store, PC2, faces mesh) of a case, made once: one subdivided copy from tools.loop_subdivide
    (its PC2 and PLY from the store), several side by side from tools.point_cache_mesh (the store
    ingested from its PC2 and OBJ)."""
    stem = scratch / f"{name}-L{levels}-F{frames}-x{copies}"
    store, pc2 = stem.with_suffix(".zarr"), stem.with_suffix(".pc2")
    npz = DATA / name / f"{name}.npz"
    if copies == 1:
        faces = stem.with_suffix(".faces.ply")
        if not store.exists():
            subprocess.run([sys.executable, "-m", "tools.loop_subdivide", str(npz), str(store), "--levels", str(levels),
                            "--frames", str(frames), "--chunk-vertices", "8192"], check=True, capture_output=True)
        if not pc2.exists():
            point_cache_of(store, pc2, faces)
        return store, pc2, faces
    faces = stem.with_suffix(".faces.obj")
    if not pc2.exists():
        from tools.point_cache_mesh import write_point_cache_mesh
        write_point_cache_mesh(npz, levels, frames, pc2, faces, copies)
    if not store.exists():
        subprocess.run([coddyac, "ingest", str(pc2), str(store), "--faces", str(faces), "--chunk-vertices", "8192"],
                       check=True, capture_output=True)
    return store, pc2, faces


#: Functions a profile lists: the busiest, by samples in them or in what they call.
PROFILE_LINES = 12


def top_functions(cmd: list[str], lines: int = PROFILE_LINES) -> list[str] | str:
    """Where ``cmd``'s time goes, every thread sampled by py-spy (100 Hz): each busy sample (idle
    threads waiting left out) counted once, for the deepest function of the package on its stack
    (a numba kernel's time for the wrapper that called it), as a share of the busy samples; a
    reason string when py-spy is not installed."""
    spy = shutil.which("py-spy", path=str(Path(sys.executable).parent)) or shutil.which("py-spy")
    if spy is None:
        return "py-spy is not installed (pip install py-spy): no profile"
    out = Path(tempfile.mkdtemp()) / "profile.txt"
    # py-spy 0.4 may exit non-zero after its child has ("No child process"): the profile is
    # written all the same, and its absence is the failure.
    done = subprocess.run([spy, "record", "-r", "100", "-f", "raw", "-t", "-o", str(out), "--", *cmd],
                          capture_output=True, text=True)
    if not out.is_file():
        raise RuntimeError(f"py-spy wrote no profile of {' '.join(cmd)}: {done.stderr[-500:]}")
    busy, deepest = 0, {}
    idle = ("wait (threading.py", "_worker (concurrent", "get (queue.py", "select (selectors.py")
    passing = ("common/kernels.py",)  # the compiled-or-numba dispatch: the time is its caller's
    for line in out.read_text().splitlines():
        stack, count = line.rsplit(" ", 1)
        frames = stack.split(";")
        if any(frames[-1].startswith(i) for i in idle):
            continue
        busy += int(count)
        ours = [f for f in frames if ("coddyac_batch/" in f or "pipelines/" in f) and not any(x in f for x in passing)]
        name = "(outside the package: interpreter start, imports, libraries)"
        if ours:
            function, where = ours[-1].split(" (", 1)
            name = f"{function} ({where.split(':')[0].split('coddyac_batch/')[-1].split('main/')[-1]})"
        deepest[name] = deepest.get(name, 0) + int(count)
    shutil.rmtree(out.parent, ignore_errors=True)
    ranked = sorted(deepest.items(), key=lambda kv: -kv[1])[:lines]
    return [f"{100 * n / max(busy, 1):5.1f}% {name}" for name, n in ranked]


def run_case(name: str, levels: int, frames: int, scratch: Path, copies: int = 1, profile: bool = False) -> dict:
    bin_dir = Path(sys.executable).parent
    coddyac = str(bin_dir / "coddyac")
    store, pc2, ply = _inputs(name, levels, frames, copies, scratch, coddyac)
    archive = scratch / f"{name}-L{levels}.coddyac.zarr"
    row = {"case": f"{name} x{4 ** levels} (Loop {levels})" + (f", {copies} copies" if copies > 1 else "")}
    info = json.loads(subprocess.run([coddyac, "inspect", str(store), "--json"], capture_output=True,
                                     text=True, check=True).stdout)
    row.update(vertices=info["vertices"], frames=info["frames"], store_gb=info["bytes"] / 1e9)
    patches = ["--patch-vertices", str(PATCH_VERTICES)]
    twos = [_timed([coddyac, "compress", str(store), str(archive), "--overwrite", "--quiet", "--json", "--workers", "2",
                    *patches]) for _ in range(REPEATS)]
    two = _median(twos)
    summary = json.loads(twos[0]["stdout"])
    one = _timed([coddyac, "compress", str(store), str(archive), "--overwrite", "--quiet", "--workers", "1", *patches])
    bare = _median([_timed([sys.executable, "-c", BARE_PCA, str(store), str(summary["basis_size"])])
                    for _ in range(REPEATS)])
    from_pc2 = _median([_timed([coddyac, "compress", str(pc2), str(archive), "--faces", str(ply), "--overwrite",
                                "--quiet", "--json", "--workers", "2", *patches]) for _ in range(REPEATS)])
    if json.loads(from_pc2["stdout"])["total_bits"] != summary["total_bits"]:
        raise RuntimeError(f"{name}: the archive from the PC2 input differs from the store's")
    bare_pc2 = _median([_timed([sys.executable, "-c", BARE_PCA, str(pc2), str(summary["basis_size"]), str(ply)])
                        for _ in range(REPEATS)])
    if row["vertices"] <= ONE_PATCH_LIMIT:
        single = scratch / f"{name}-L{levels}.one-patch.zarr"
        one_patch = _timed([coddyac, "compress", str(store), str(single), "--overwrite", "--quiet", "--json",
                            "--patch-vertices", str(10 ** 9)])
        whole = json.loads(one_patch["stdout"])
        row["one_patch_bpvf"] = whole["bpvf"]
        # What the patches cost, part by part, in % of the one-patch archive.
        row["excess_by_part"] = {k: 100 * (summary["bits"][k] - whole["bits"][k]) / whole["total_bits"]
                                 for k in summary["bits"]}
        shutil.rmtree(single, ignore_errors=True)
    out = scratch / f"{name}-L{levels}.decoded.zarr"
    dec = _timed([coddyac, "decompress", str(archive), str(out), "--overwrite", "--quiet"])
    shutil.rmtree(out, ignore_errors=True)
    decoded = {}
    for suffix in ("pc2", "npz", "glb"):
        out = scratch / f"{name}-L{levels}.decoded.{suffix}"
        decoded[suffix] = _timed([coddyac, "decompress", str(archive), str(out), "--overwrite", "--quiet"])
        out.unlink(missing_ok=True)
    dec_pc2 = decoded["pc2"]
    access = json.loads(_timed([sys.executable, "-c", RANDOM_ACCESS, str(archive)])["stdout"])
    vf = row["vertices"] * row["frames"]
    for suffix in ("npz", "glb"):
        row.update({f"decompress_{suffix}_s": decoded[suffix]["seconds"],
                    f"decompress_{suffix}_rss_mb": decoded[suffix]["peak_rss_mb"],
                    f"decompress_{suffix}_vf_per_s": vf / decoded[suffix]["seconds"]})
    if profile:
        row["profiles"] = {
            "compress from PC2": top_functions([coddyac, "compress", str(pc2), str(archive), "--faces", str(ply),
                                                "--overwrite", "--quiet", "--workers", "2", *patches]),
            "decompress to .pc2": top_functions([coddyac, "decompress", str(archive),
                                                 str(scratch / "profiled.pc2"), "--overwrite", "--quiet"])}
        (scratch / "profiled.pc2").unlink(missing_ok=True)
    row.update(
        bpvf=summary["bpvf"], kg=summary["kg"], basis_size=summary["basis_size"], patches=summary["patches"],
        ghost_vertices=summary["ghost_vertices"],
        compress_s=two["seconds"], compress_rss_mb=two["peak_rss_mb"],
        compress_1_worker_s=one["seconds"], speedup_1_to_2=one["seconds"] / two["seconds"],
        bare_pca_s=bare["seconds"], ratio_to_bare_pca=two["seconds"] / bare["seconds"],
        pc2_compress_s=from_pc2["seconds"], pc2_compress_rss_mb=from_pc2["peak_rss_mb"],
        pc2_bare_pca_s=bare_pc2["seconds"], pc2_ratio_to_bare_pca=from_pc2["seconds"] / bare_pc2["seconds"],
        decompress_s=dec["seconds"], decompress_rss_mb=dec["peak_rss_mb"],
        decompress_vf_per_s=vf / dec["seconds"],
        decompress_pc2_s=dec_pc2["seconds"], decompress_pc2_rss_mb=dec_pc2["peak_rss_mb"],
        decompress_pc2_vf_per_s=vf / dec_pc2["seconds"], **access,
    )
    return row


def one_patch(row: dict) -> str:
    if "one_patch_bpvf" not in row:
        return "-"
    return f"{row['one_patch_bpvf']:.3f} ({100 * (row['bpvf'] / row['one_patch_bpvf'] - 1):+.1f}%)"


def excess(row: dict) -> str:
    if "excess_by_part" not in row:
        return "-"
    parts = sorted(row["excess_by_part"].items(), key=lambda kv: -abs(kv[1]))
    return ", ".join(f"{name} {value:+.1f}" for name, value in parts if abs(value) >= 0.05)


def growth(rows: list[dict], key: str) -> str:
    """Peak-memory growth between consecutive cases, with the vertex ratio."""
    pairs = [f"{b[key] / a[key]:.2f}x for {b['vertices'] / a['vertices']:.1f}x the vertices "
             f"({a['vertices'] // 1000}k -> {b['vertices'] // 1000}k)" for a, b in zip(rows, rows[1:])]
    return "; ".join(pairs) or "-"


#: Issue 12's targets, checked against every run.
TARGETS = {"compress / bare PCA": 1.5, "decompress M vertex-frames/s": 25.0, "peak memory growth (4x vertices)": 1.25}


def _target_lines(rows: list[dict]) -> list[str]:
    """Each target against the measured figures: met, or by how much it is missed."""
    def verdict(value: float, target: float, most: bool) -> str:
        if (value <= target) if most else (value >= target):
            return f"{value:.2f} (met)"
        return f"{value:.2f} (missed by {100 * abs(value / target - 1):.0f}%)"

    ratio, rate, growth_limit = TARGETS.values()
    lines = []
    for r in rows:
        lines.append(f"- {r['case']}: compress / bare PCA {verdict(r['ratio_to_bare_pca'], ratio, True)} from the "
                     f"store, {verdict(r['pc2_ratio_to_bare_pca'], ratio, True)} from PC2 (target at most {ratio}); "
                     f"decompress M vertex-frames/s {verdict(r['decompress_vf_per_s'] / 1e6, rate, False)} to a "
                     f"store, {verdict(r['decompress_pc2_vf_per_s'] / 1e6, rate, False)} to .pc2, "
                     f"{verdict(r['decompress_npz_vf_per_s'] / 1e6, rate, False)} to .npz, "
                     f"{verdict(r['decompress_glb_vf_per_s'] / 1e6, rate, False)} to .glb (target at "
                     f"least {rate:.0f}).")
    for a, b in zip(rows, rows[1:]):
        if round(b["vertices"] / a["vertices"]) == 4:
            parts = ", ".join(f"{label} {verdict(b[key] / a[key], growth_limit, True)}" for label, key in (
                ("compress from a store", "compress_rss_mb"), ("compress from PC2", "pc2_compress_rss_mb"),
                ("decompress to a store", "decompress_rss_mb"), ("to .pc2", "decompress_pc2_rss_mb")))
            lines.append(f"- peak memory growth {a['vertices'] // 1000}k -> {b['vertices'] // 1000}k vertices: "
                         f"{parts} (target at most {growth_limit}x).")
    largest = max(rows, key=lambda r: r["vertices"])
    peak = max(largest[k] for k in ("compress_rss_mb", "pc2_compress_rss_mb", "decompress_rss_mb",
                                    "decompress_pc2_rss_mb"))
    lines.append(f"- largest peak memory at {largest['vertices'] // 1000}k vertices: {peak:.0f} MB (target at most "
                 "1.5 GB at 1M vertices).")
    return lines


def render(rows: list[dict]) -> str:
    lines = [SECTION, "",
             f"Measured on {today()} on {machine()}, with `make bench-scale` (`/usr/bin/time -v`; "
             "peak resident set of the whole process). Inputs are a shared set Loop-subdivided (frames beyond "
             "its own are a ping-pong of its real frames), one copy as a trajectory store made by "
             "`tools.loop_subdivide` and the same vertices as a PC2 point cache with a binary PLY faces mesh, or "
             "several copies side by side as a PC2 with an OBJ faces mesh (`tools.point_cache_mesh`) and a "
             "store ingested from them; "
             "default profile, --target-kg 0.5, 32768-vertex patches, 2 workers unless noted. Compress "
             f"(2 workers) and the bare PCA: medians of {REPEATS} runs (time and peak memory); the other "
             "figures: one run. \"bare PCA\" is the Gram matrix and the projection in numpy over the same "
             "input (BLAS on both cores), the least any trajectory-PCA coder must do; the PC2 input "
             "gives the same archive as the store. Targets (issue 12): compress at most 1.5x the bare PCA; "
             "decompress at least 25 M vertex-frames/s; peak memory at most 1.5 GB at 1M vertices x 200 "
             "frames, growing at most 1.25x for 4x the vertices; the rate with 32768-vertex patches "
             "within 3% of one patch.", "",
             "| input | vertices x frames | store GB | N | patches | ghosts | bpvf | bpvf as one patch | KG | "
             "from a store: compress s | peak MB | bare PCA s | compress / bare | from PC2: compress s | "
             "peak MB | bare PCA s | compress / bare | 1 worker (store) s | speedup 1->2 |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['case']} | {r['vertices']} x {r['frames']} | {r['store_gb']:.2f} | {r['basis_size']} | "
                     f"{r['patches']} | {r['ghost_vertices']} | {r['bpvf']:.3f} | {one_patch(r)} | {r['kg']:.3f} | "
                     f"{r['compress_s']:.1f} | {r['compress_rss_mb']:.0f} | {r['bare_pca_s']:.1f} | "
                     f"{r['ratio_to_bare_pca']:.2f} | {r['pc2_compress_s']:.1f} | {r['pc2_compress_rss_mb']:.0f} | "
                     f"{r['pc2_bare_pca_s']:.1f} | {r['pc2_ratio_to_bare_pca']:.2f} | "
                     f"{r['compress_1_worker_s']:.1f} | {r['speedup_1_to_2']:.2f} |")
    lines += ["", "Decompress, M vertex-frames/s (s, peak MB):", "",
              "| input | to a store | to .pc2 | to .npz | to .glb | open_archive: first frame s | frames/s after |",
              "|---|---|---|---|---|---|---|"]
    for r in rows:
        cells = [f"{r[f'decompress{k}_vf_per_s'] / 1e6:.1f} ({r[f'decompress{k}_s']:.1f} s, "
                 f"{r[f'decompress{k}_rss_mb']:.0f} MB)" for k in ("", "_pc2", "_npz", "_glb")]
        lines.append(f"| {r['case']} | {' | '.join(cells)} | {r['first_frame_s']:.2f} | {r['frames_per_s']:.0f} |")
    lines += ["", f"Peak memory growth, compress from a store: {growth(rows, 'compress_rss_mb')}; from PC2: "
              f"{growth(rows, 'pc2_compress_rss_mb')}; decompress to a store: {growth(rows, 'decompress_rss_mb')}; "
              f"to .pc2: {growth(rows, 'decompress_pc2_rss_mb')}.", ""]
    lines += [f"What the patches cost, by part (percent of the one-patch archive): {r['case']}: {excess(r)}."
              for r in rows if "excess_by_part" in r]
    lines += ["", "Against the targets:", *_target_lines(rows)]
    for r in rows:
        for what, found in r.get("profiles", {}).items():
            lines += ["", f"Where the time goes, {r['case']}, {what} (py-spy, every thread: the share of the busy "
                      "samples whose deepest function of the package is this one, a numba kernel's counted for "
                      "its caller):", ""]
            lines += ["```", *found, "```"] if isinstance(found, list) else [found]
    return "\n".join(lines) + "\n"


#: The generated part of the section lies between these lines; the hand-written notes around
#: them (the figures' reading, the subsections) are kept.
BEGIN = "<!-- benchmarks.scale: begin -->"
END = "<!-- benchmarks.scale: end -->"


def write_section(text: str, path: Path | None = None) -> None:
    """Put the generated table and targets between the section's markers (common's
    write_generated_section: a section without them is replaced whole, its old text printed)."""
    body = text.split("\n", 1)[1] if text.startswith(SECTION) else text
    replaced = write_generated_section(body, SECTION, BEGIN, END, path)
    if replaced:
        print(f"replaced the hand-written section:\n{replaced}", file=sys.stderr)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.scale")
    parser.add_argument("--cases", nargs="*", default=list(DEFAULT_CASES), metavar="NAME:LEVELS:FRAMES[:COPIES]")
    parser.add_argument("--no-profile", action="store_true", help="no py-spy profile of the first case")
    parser.add_argument("--scratch", default="/tmp/coddyac-scale")
    parser.add_argument("--keep", action="store_true", help="keep the generated stores")
    args = parser.parse_args(argv)
    scratch = Path(args.scratch)
    scratch.mkdir(parents=True, exist_ok=True)
    rows = []
    for k, case in enumerate(args.cases):
        name, levels, frames, *copies = case.split(":")
        start = time.perf_counter()
        rows.append(run_case(name, int(levels), int(frames), scratch, int(copies[0]) if copies else 1,
                             profile=k == 0 and not args.no_profile))
        print(json.dumps(rows[-1]), f"({time.perf_counter() - start:.0f} s)", flush=True)
    if not args.keep:
        shutil.rmtree(scratch, ignore_errors=True)
    text = render(rows)
    write_section(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
