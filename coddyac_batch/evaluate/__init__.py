"""Evaluation stage: rate against distortion on a user's own animation, for this codec at a sweep
of KG targets and for the peers (Draco on every frame, float32 + zstd, ``--profile paper``),
every point measured the same way against the input (:mod:`.measure`), and written as
``results.json`` and ``results.csv``, with PNG pictures of them (:mod:`.pictures`) and
``report.html``, one self-contained page of them with an animation player (:mod:`.report`).

Public API
----------
evaluate(input, faces=None, kg=DEFAULT_KG, peers=DEFAULT_PEERS, out=None, ...) -> dict
"""

from __future__ import annotations

import csv
import json
import platform
import tempfile
import time
from dataclasses import replace
from functools import partial
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

import numpy as np

from coddyac_batch.archive import ArchiveBuilder, read_archive, stored_bits
from coddyac_batch.codec import decoder
from coddyac_batch.codec.encoder import encode_source
from coddyac_batch.codec.settings import EVALUATE_KG, EVALUATE_PEERS, Settings
from coddyac_batch.codec.tasks import serial_map
from coddyac_batch.evaluate import peers as peer_points
from coddyac_batch.evaluate.measure import measured_error
from coddyac_batch.evaluate.pictures import draw_all
from coddyac_batch.evaluate.report import DisplaySample, write_report
from coddyac_batch.io import open_source

#: The KG targets swept by default, and the peers measured beside them.
DEFAULT_KG, DEFAULT_PEERS = EVALUATE_KG, EVALUATE_PEERS
#: The columns of results.csv, in order (results.json holds the same rows, and more).
COLUMNS = ("method", "setting", "target_kg", "bpvf", "bytes", "kg", "mse", "max_error", "sted", "sted_s",
           "sted_t", "compress_s", "decompress_s")
#: Packages whose versions the results record.
PACKAGES = ("coddyac-batch", "numpy", "scipy", "numba", "zarr", "dask", "DracoPy", "zstandard")


def processor() -> str:
    """The processor and its core count ("AMD EPYC, 2 cores"), as results and benchmarks
    record the machine they ran on."""
    import os
    name = platform.processor() or "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                name = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{name}, {os.cpu_count()} cores"


def _versions() -> dict:
    found = {}
    for name in PACKAGES:
        try:
            found[name] = version(name)
        except PackageNotFoundError:
            found[name] = None
    return found


def codec_point(source, settings: Settings, method: str, on_decoded=None) -> tuple[dict, list, list, dict, tuple]:
    """Compress ``source`` with ``settings`` into a temporary archive, decode every frame and
    measure it: the point, per-frame RMS and largest errors, the archive's parts in bits, and
    the frame of the largest error (its number, its input and decoded vertices).
    ``on_decoded``, if given, is called with the decoder ``frames(a, b)`` (frames a .. b - 1 of
    every vertex) while the archive exists, after the timed measure (the report's player
    gathers its sample so)."""
    with tempfile.TemporaryDirectory(prefix="coddyac-evaluate-") as scratch:
        root = Path(scratch) / "archive.zarr"
        builder = ArchiveBuilder(root)
        start = time.perf_counter()
        builder.finish(encode_source(source, settings, serial_map, builder).contents)
        compress_seconds = time.perf_counter() - start
        contents = read_archive(root)
        parts = stored_bits(root, contents=contents)
        decoded = decoder.SegmentCoefficients(contents)
        start = time.perf_counter()
        decoded.decode_faces(0)
        open_seconds = time.perf_counter() - start

        def frames(a, b):
            return decoded.rebuild(a, b, np.empty((b - a, source.n_vertices, 3), np.float32))

        error, decode_seconds, rms, largest = measured_error(source, frames)
        worst = int(np.argmax(largest))
        worst_frame = (worst, source.read_frames(0, source.n_vertices, worst, worst + 1)[0],
                       frames(worst, worst + 1)[0])
        if on_decoded is not None:
            on_decoded(frames)
    target = settings.target_kg if settings.target_bpvf is None else None
    point = {"method": method, "setting": f"KG {target:g}", "target_kg": target, "bytes": parts["total"] // 8,
             "compress_s": compress_seconds, "decompress_s": open_seconds + decode_seconds, **error}
    parts = {k: parts[k] for k in ("basis", "mean", "residuals", "connectivity", "order", "other")}
    return point, rms.tolist(), largest.tolist(), parts, worst_frame


def evaluate(input, faces=None, kg=DEFAULT_KG, peers=DEFAULT_PEERS, out=None, settings: Settings = Settings(),
             progress=None, storage_options: dict | None = None, input_options: dict | None = None) -> dict:
    """Rate and distortion of this codec at every KG target of ``kg`` and of each of ``peers``
    on the animation ``input`` (any input ``coddyac compress`` takes; ``faces`` for a point
    cache), every point measured against the input over every frame and vertex.

    Parameters
    ----------
    settings : the compress options besides the target (their ``target_kg`` is replaced)
    out : a directory to write ``results.json``, ``results.csv``, the pictures and
        ``report.html`` into (None: nothing written)
    progress : callable (done, total, label) told of each point as it begins, or None
    input_options : what to read from a USD or glTF input (``prim``, ``animation``, ``mesh``,
        ``fps``: :func:`~coddyac_batch.io.open_source`'s keywords)

    Returns
    -------
    dict with ``input`` (path, frames, vertices, triangles), ``points`` (one dict a method and
    setting: method, setting, target_kg, bpvf, bytes, kg, mse, max_error, sted, sted_s, sted_t, compress_s,
    decompress_s), ``frames_error`` (this codec's per-frame RMS and largest error at each
    target), ``parts`` (its archive's parts in bits at each target), ``skipped`` (peers whose
    package is missing, with why; ``player`` when the report has nothing to draw), ``versions``
    and ``machine``.
    """
    unknown = sorted(set(peers) - set(DEFAULT_PEERS))
    if unknown:
        raise ValueError(f"unknown peer {', '.join(unknown)} (choose from {', '.join(DEFAULT_PEERS)})")
    with open_source(input, faces=faces, storage_options=storage_options, **(input_options or {})) as source:
        jobs = [("coddyac", k) for k in kg] + [("paper", k) for k in kg if "paper" in peers]
        skipped = {p: f"{peer_points.PEER_MODULES[p]} is not installed (pip install coddyac-batch[peers])"
                   for p in peers if p in peer_points.PEER_MODULES and not peer_points.available(p)}
        if "draco" in peers and "draco" not in skipped:
            jobs += [("draco", bits) for bits in peer_points.DRACO_BITS]
        if "gltfpack" in peers:
            why = peer_points.gltfpack_missing()
            if why is None:
                jobs += [("gltfpack", bits) for bits in peer_points.GLTFPACK_BITS]
            else:
                skipped["gltfpack"] = why
        if "zstd" in peers and "zstd" not in skipped:
            jobs.append(("zstd", None))
        points, frames_error, parts, worst_frames = [], [], [], []
        display = None
        if out is not None:
            try:
                display = DisplaySample.from_source(source)
            except ValueError as exc:  # nothing to draw (every face collapsed in frame 0)
                skipped["player"] = f"the report has no player: {exc}"
        for done, (method, value) in enumerate(jobs):
            if progress is not None:
                progress(done, len(jobs), f"{method} {value if value is not None else ''}".strip())
            if method in ("coddyac", "paper"):
                profile = "default" if method == "coddyac" else "paper"
                run = replace(settings, profile=profile, target_kg=value, target_bpvf=None)
                gather = None if display is None or method != "coddyac" else partial(display.add_decoded, value)
                point, rms, largest, archive_parts, worst = codec_point(source, run, method, on_decoded=gather)
                if method == "coddyac":
                    frames_error.append({"target_kg": value, "rms": rms, "max": largest})
                    parts.append({"target_kg": value, **archive_parts})
                    worst_frames.append((value, *worst, source.faces))
            elif method == "draco":
                point = peer_points.draco_point(source, value)[0]
            elif method == "gltfpack":
                point = peer_points.gltfpack_point(source, value)[0]
            else:
                point = peer_points.zstd_point(source)
            point["bpvf"] = 8 * point["bytes"] / (source.n_frames * source.n_vertices)
            point.setdefault("target_kg", None)
            points.append(point)
        if progress is not None:
            progress(len(jobs), len(jobs), "done")
        results = {"input": {"path": str(input), "frames": source.n_frames, "vertices": source.n_vertices,
                             "triangles": source.n_faces},
                   "points": points, "frames_error": frames_error, "parts": parts, "skipped": skipped,
                   "versions": _versions(), "machine": processor(), "python": platform.python_version()}
        if out is not None:
            write_results(results, Path(out))
            results["pictures"] = [str(p) for p in draw_all(results, Path(out), worst_frames)]
            results["report"] = str(write_report(results, Path(out), display))
    return results


def write_results(results: dict, out: Path) -> None:
    """``results.json`` (everything) and ``results.csv`` (the points, :data:`COLUMNS`) in ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps(results, indent=1) + "\n")
    with open(out / "results.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=COLUMNS, extrasaction="ignore")
        writer.writeheader()
        for point in results["points"]:
            writer.writerow({k: ("" if point.get(k) is None else point.get(k)) for k in COLUMNS})
