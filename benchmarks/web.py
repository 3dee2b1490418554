"""``make bench-web``: the JavaScript decoder's speed (issue 28), in node and in headless Chromium;
rewrites the section "JavaScript decoder" of BENCHMARKS.md.

    python -m benchmarks.web [--repeats R] [--no-write]

Inputs, compressed with the default settings at --target-kg 0.3 in a temporary folder:
* horse_gallop Loop-subdivided twice, 2 copies side by side, 200 frames (269 564 vertices: the
  250k case of ``make bench-scale``, made by ``tools.point_cache_mesh``);
* elephant_gallop as it is (a shared set, 42 321 vertices, 48 frames).

Node: ``web/bench/decode.js`` (time to the first frame from a fresh open, every frame from a
fresh open, the reconstruction alone; medians of R). Chromium: ``coddyac view --export`` of each
served by a loopback HTTP server; the time from the navigation's start to the first frame drawn
(``window.coddyacViewer.ready``, by the page's own clock), then every frame decoded in the page's
worker and brought to the page (``decodeAll``), medians of R page loads.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import threading
from functools import partial
from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

from .common import DATA, REPO, machine, today, write_generated_section

HEADING = "## JavaScript decoder"
BEGIN = "<!-- benchmarks.web: begin -->"
END = "<!-- benchmarks.web: end -->"
#: Issue 28's targets: node decoding of the 250k case, first frame of a shared set in a page.
NODE_TARGET_MVF_S = 5.0
FIRST_FRAME_TARGET_S = 0.5
REPEATS = 5


def _coddyac() -> str:
    return str(Path(sys.executable).parent / "coddyac")


def inputs(scratch: Path) -> dict[str, Path]:
    """The two archives (name -> path)."""
    from tools.point_cache_mesh import write_point_cache_mesh

    pc2, obj = scratch / "h250.pc2", scratch / "h250.obj"
    write_point_cache_mesh(DATA / "horse_gallop" / "horse_gallop.npz", 2, 200, pc2, obj, copies=2)
    archives = {"horse_gallop Loop 2, 2 copies (250k case)": (pc2, ["--faces", str(obj)]),
                "elephant_gallop (shared set)": (DATA / "elephant_gallop" / "elephant_gallop.npz", [])}
    out = {}
    for k, (name, (source, extra)) in enumerate(archives.items()):
        archive = scratch / f"a{k}.zarr"
        subprocess.run([_coddyac(), "compress", str(source), str(archive), "--target-kg", "0.3", "--quiet", *extra],
                       check=True, capture_output=True)
        out[name] = archive
    pc2.unlink()
    return out


def node_figures(archive: Path, repeats: int) -> dict:
    done = subprocess.run(["node", "bench/decode.js", str(archive), "--repeats", str(repeats), "--json"],
                          cwd=REPO / "web", check=True, capture_output=True, text=True)
    return json.loads(done.stdout)


class _Quiet(SimpleHTTPRequestHandler):
    def log_message(self, *args):
        pass


def page_figures(archive: Path, scratch: Path, repeats: int) -> tuple[list[float], list[float]]:
    """Seconds from each page load's start to its first frame drawn (the page's clock), and to
    decode every frame in the page's worker once it is (``coddyacViewer.decodeAll``)."""
    from coddyac_batch.view import export_site
    from tests.evaluate import devtools

    if devtools.missing():
        raise RuntimeError(devtools.missing())
    site = export_site(archive, scratch / "site", overwrite=True)
    httpd = ThreadingHTTPServer(("127.0.0.1", 0), partial(_Quiet, directory=str(site)))
    threading.Thread(target=httpd.serve_forever, daemon=True).start()
    url = f"http://127.0.0.1:{httpd.server_address[1]}/"
    firsts, wholes = [], []
    try:
        with devtools.Browser() as browser:
            browser.send("Network.enable")
            browser.send("Network.setCacheDisabled", cacheDisabled=True)
            for k in range(repeats + 1):
                browser.open(url, "window.coddyacViewer && window.coddyacViewer.ready", timeout=120)
                first = browser.evaluate("window.coddyacViewer.readyAt / 1000")
                whole = browser.evaluate("window.coddyacViewer.decodeAll()", await_promise=True)
                if k:
                    firsts.append(first)
                    wholes.append(whole)
    finally:
        httpd.shutdown()
    return firsts, wholes


def render(results: dict) -> str:
    lines = [f"Measured on {results['date']} on {results['machine']}, node {results['node']}, with `make bench-web` "
             f"(`python -m benchmarks.web`): default settings, --target-kg 0.3; node figures from "
             f"`web/bench/decode.js`, medians of {results['repeats']}; in the page: `coddyac view --export` "
             "served from a loopback HTTP server to headless Chromium (SwiftShader WebGL), the browser's cache "
             "off, from the navigation's start to the first frame drawn, then every frame decoded in the page's "
             f"worker and brought to the page in runs of 64; medians of {results['repeats']} loads after one not "
             "counted.", "",
             "| archive | vertices x frames | segments | node: first frame s | every frame from a fresh open, "
             "M vertex-frames/s | reconstruction alone, M vertex-frames/s | Chromium: first frame s | "
             "Chromium: every frame (worker to page), M vertex-frames/s |",
             "|---|---|---|---|---|---|---|---|"]
    for name, r in results["archives"].items():
        lines.append(f"| {name} | {r['vertices']} x {r['frames']} | {r['segments']} | {r['first_frame_s']:.2f} | "
                     f"{r['all_frames_mvf_s']:.1f} | {r['reconstruction_mvf_s']:.1f} | "
                     f"{r['page_first_frame_s']:.2f} | {r['page_mvf_s']:.1f} |")
    big = results["archives"][next(iter(results["archives"]))]
    shared = results["archives"][list(results["archives"])[1]]
    verdict = lambda ok: "met" if ok else "missed"  # noqa: E731
    lines += ["", "Against issue 28's targets:",
              f"- node decoding of the 250k case, every frame from a fresh open: {big['all_frames_mvf_s']:.1f} M "
              f"vertex-frames/s ({verdict(big['all_frames_mvf_s'] >= NODE_TARGET_MVF_S)}; at least "
              f"{NODE_TARGET_MVF_S:g}).",
              f"- first frame of a shared set after the page load: {shared['page_first_frame_s']:.2f} s "
              f"({verdict(shared['page_first_frame_s'] <= FIRST_FRAME_TARGET_S)}; at most {FIRST_FRAME_TARGET_S:g} s)."]
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.web")
    parser.add_argument("--repeats", type=int, default=REPEATS)
    parser.add_argument("--no-write", action="store_true", help="print the section, leave BENCHMARKS.md alone")
    args = parser.parse_args(argv)
    node = subprocess.run(["node", "--version"], check=True, capture_output=True, text=True).stdout.strip()
    results = {"date": today(), "machine": machine(), "node": node, "repeats": args.repeats, "archives": {}}
    with tempfile.TemporaryDirectory(prefix="coddyac-bench-web-") as scratch:
        scratch = Path(scratch)
        for name, archive in inputs(scratch).items():
            r = node_figures(archive, args.repeats)
            firsts, wholes = page_figures(archive, scratch, args.repeats)
            r["page_first_frame_s"] = statistics.median(firsts)
            r["page_mvf_s"] = r["vertices"] * r["frames"] / statistics.median(wholes) / 1e6
            results["archives"][name] = r
            print(name, json.dumps(r), flush=True)
    text = render(results)
    print(text)
    if not args.no_write:
        write_generated_section(text, HEADING, BEGIN, END)
    return 0


if __name__ == "__main__":
    sys.exit(main())
