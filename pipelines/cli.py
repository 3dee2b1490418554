"""The ``coddyac`` command line.

Every error ends as one line on stderr: exit status 2 for what the user can fix (the input, the
options, an archive, an existing or busy output), 3 when the storage failed (retried first).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

# Only light modules here: `--help` and a mistyped option must not wait for zarr and numba (the
# commands import what they run).
from coddyac_batch.codec.segments import SEGMENT_OVERLAP
from coddyac_batch.codec.settings import EVALUATE_KG, EVALUATE_PEERS, Settings
from coddyac_batch.common.blocks import DEFAULT_CHUNK_VERTICES
from coddyac_batch.errors import CoddyacError, OutputExistsError, StorageError
from coddyac_batch.storage.remote import storage_failure

EXIT_USAGE = 2
#: The storage (file system, object store) failed after its retries: rerun later.
EXIT_STORAGE = 3

EXIT_STATUSES = """exit status:
  0    done
  2    an error in the input, the options or an archive, an existing output, another
       compress writing the same output, an error target that cannot be met, or cluster
       workers too small for the job (one line on stderr)
  3    the storage failed: an I/O error, a timeout, a lost connection, a server error or a
       refused access, after a few retries; rerun later (compress resumes what it finished)
  130  interrupted"""


class _Version(argparse.Action):
    """``--version``: the installed version, looked up only when asked for (startup time)."""

    def __call__(self, parser, namespace, values, option_string=None):
        import coddyac_batch

        print(f"coddyac {coddyac_batch.__version__}")
        parser.exit()


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a positive finite number: {text!r}")
    return value


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1: {text!r}")
    return value


def _frame_range(text: str) -> tuple[int, int]:
    start, sep, stop = text.partition(":")
    try:
        if not sep:
            raise ValueError
        return int(start), int(stop)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected A:B (two frame numbers), got {text!r}") from None


def _number_list(text: str) -> tuple[float, ...]:
    """'2,1,0.5' -> (2.0, 1.0, 0.5): positive numbers."""
    try:
        values = tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected numbers separated by commas, got {text!r}") from None
    if not values or not all(0 < v < float("inf") for v in values):
        raise argparse.ArgumentTypeError(f"expected positive numbers separated by commas, got {text!r}")
    return values


def _name_list(text: str) -> tuple[str, ...]:
    return tuple(v.strip() for v in text.split(",") if v.strip())


def _cluster_options(parser) -> None:
    parser.add_argument("--scheduler", default=None, metavar="ADDRESS",
                        help="run on this dask.distributed scheduler (default: $DASK_SCHEDULER_ADDRESS, "
                             "else a local thread pool)")
    parser.add_argument("--workers", type=_positive_int, default=None, metavar="N",
                        help="local threads (default: every core)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar and no log lines")
    _storage_option(parser)


def _input_options(parser) -> None:
    """What to read from a USD or glTF input (open_source's keywords)."""
    parser.add_argument("--prim", default=None, metavar="PATH",
                        help="USD: the mesh prim to read (default: the only animated mesh)")
    parser.add_argument("--animation", default=None, metavar="NAME|INDEX",
                        help="glTF: the clip to evaluate (required when the file has several)")
    parser.add_argument("--mesh", default=None, metavar="NAME|INDEX",
                        help="glTF: the mesh node(s) to read (default: every mesh, merged)")
    parser.add_argument("--fps", type=_positive_float, default=None, metavar="F",
                        help="glTF: the rate to sample the clip at (default: its keys' rate when uniform, "
                             "else 30); USD: resample the stage's time range at F (default: its time samples)")


def _read_input_options(args) -> dict | None:
    options = {k: getattr(args, k) for k in ("prim", "animation", "mesh", "fps") if getattr(args, k) is not None}
    return options or None


def _storage_option(parser) -> None:
    parser.add_argument("--storage-option", action="append", default=[], metavar="KEY=VALUE",
                        type=_key_value, help="fsspec option for URL inputs and outputs (repeatable), "
                                              "e.g. endpoint_url=http://127.0.0.1:9000")


def _key_value(text: str) -> tuple[str, object]:
    key, sep, value = text.partition("=")
    if not sep or not key:
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {text!r}")
    try:
        return key, json.loads(value)
    except ValueError:
        return key, value


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="coddyac", description=(
        "Compress animated triangle meshes (one connectivity, many frames) with CoDDyaC."),
        epilog=EXIT_STATUSES, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action=_Version, nargs=0, help="show the version and exit")
    sub = parser.add_subparsers(dest="command", required=True)

    defaults = Settings()
    c = sub.add_parser("compress", help="compress an animation (npz, OBJ/PLY frames, PC2, MDD, USD, glTF, store)")
    c.add_argument("input", help=".npz, a directory of OBJ/PLY frames, .pc2/.mdd (with --faces), USD, glTF or a "
                                 "trajectory store made by 'coddyac ingest'")
    c.add_argument("output", help="archive directory to create (a zarr v3 group)")
    target = c.add_mutually_exclusive_group()
    target.add_argument("--target-kg", type=_positive_float, default=defaults.target_kg,
                        help=f"largest KG error allowed when N and the step are chosen (default {defaults.target_kg})")
    target.add_argument("--target-bpvf", type=_positive_float, default=None, metavar="R",
                        help="instead of a KG target: the smallest error whose whole archive fits R bits per "
                             "vertex per frame")
    c.add_argument("--max-error", type=_positive_float, default=None, metavar="E",
                   help="besides the KG target: no decoded vertex of any frame farther than E (input units) "
                        "from its original")
    c.add_argument("--basis", type=_positive_int, default=None, metavar="N",
                   help="number of basis vectors (default: chosen for the target)")
    c.add_argument("--step", type=_positive_float, default=None, metavar="Q",
                   help="quantization step of the coefficient residuals, in coordinate units")
    c.add_argument("--profile", choices=("default", "paper"), default="default")
    c.add_argument("--patch-vertices", dest="patch_vertices", type=_positive_int,
                   default=defaults.patch_vertices, metavar="P",
                   help=f"most vertices per independently coded patch (default {defaults.patch_vertices})")
    # This option's first spelling: "chunk" now means a zarr chunk only (docs/ARCHITECTURE.md,
    # glossary), so the old name is refused with the new one (the header keeps chunk_vertices).
    c.add_argument("--chunk-vertices", dest="old_patch_vertices", help=argparse.SUPPRESS)
    c.add_argument("--max-cells", type=_positive_int, default=defaults.max_cells, metavar="K",
                   help=f"most regions of the mesh given a basis of their own, where they code smaller "
                        f"(default {defaults.max_cells}; 1: one basis)")
    c.add_argument("--segment-frames", type=_positive_int, default=defaults.segment_frames, metavar="S",
                   help=f"most frames of a temporal segment: a longer sequence is cut into segments with bases "
                        f"of their own, sharing {SEGMENT_OVERLAP} frames where they cross-fade "
                        f"(default {defaults.segment_frames})")
    c.add_argument("--read-vertices", type=_positive_int, default=defaults.read_vertices, metavar="R",
                   help=f"vertices each task reads at a time (default {defaults.read_vertices}; memory "
                        "grows with it)")
    c.add_argument("--patch-meshes-from", type=_positive_int, default=defaults.patch_meshes_from, metavar="V",
                   help=f"from this many vertices, code each patch's own mesh (format version 11) so that no "
                        f"process holds the whole mesh (default {defaults.patch_meshes_from}; below it the whole "
                        "mesh's connectivity codes in fewer bits)")
    c.add_argument("--any-order", action="store_true",
                   help="number the vertices in the order the decoder restores them instead of the input's "
                        "(the faces renumbered alike): saves the bits of the input's order, up to 40%% of an "
                        "archive; inspect says so")
    c.add_argument("--faces", default=None, metavar="MESH",
                   help="OBJ or PLY holding the connectivity of a .pc2/.mdd point cache")
    _input_options(c)
    c.add_argument("--overwrite", action="store_true", help="replace an existing output")
    c.add_argument("--json", action="store_true", help="print the archive summary as JSON")
    _cluster_options(c)

    d = sub.add_parser("decompress", help="decompress an archive to .npz, a point cache, a store, USD, "
                                          "glTF or a frame directory")
    d.add_argument("archive")
    d.add_argument("output", help="the output, its kind from its suffix: .npz; a .pc2 or .mdd point "
                                  "cache; a trajectory store NAME.zarr; .usd, .usda, .usdc or .usdz; "
                                  ".glb, or .gltf (with its buffer in NAME.bin beside it); or a "
                                  "directory of OBJ or PLY frames (a path without a suffix, or an "
                                  "existing directory). Any other suffix is refused (.abc: Alembic "
                                  "is not written, use .usdc)")
    d.add_argument("--format", choices=("obj", "ply"), default=None,
                   help="frame format when OUTPUT is a directory (default obj)")
    d.add_argument("--frames", type=_frame_range, default=None, metavar="A:B",
                   help="decode only frames A to B-1 (0-based)")
    d.add_argument("--overwrite", action="store_true", help="replace an existing output")
    _cluster_options(d)

    g = sub.add_parser("ingest", help="write an animation as a chunked zarr trajectory store")
    g.add_argument("input")
    g.add_argument("store", help="the store directory to create (NAME.zarr)")
    g.add_argument("--faces", default=None, metavar="MESH",
                   help="OBJ or PLY holding the connectivity of a .pc2/.mdd point cache")
    g.add_argument("--chunk-vertices", type=_positive_int, default=DEFAULT_CHUNK_VERTICES, metavar="N",
                   help=f"vertices per chunk (default {DEFAULT_CHUNK_VERTICES})")
    g.add_argument("--chunk-frames", type=_positive_int, default=None, metavar="N",
                   help="frames per chunk, so that reading a run of frames decodes only its chunks "
                        "(default: 256 when the input has more than 1024 frames, else every frame "
                        "in one chunk, a store version 1)")
    _input_options(g)
    g.add_argument("--overwrite", action="store_true", help="replace an existing store")
    _storage_option(g)

    i = sub.add_parser("inspect", help="describe an archive or a trajectory store")
    i.add_argument("archive", help="an archive, or a store made by 'coddyac ingest'")
    i.add_argument("--json", action="store_true", help="print one JSON object")
    i.add_argument("--plot", default=None, metavar="FILE.png",
                   help="also draw the archive's parts (basis, mean, residuals, connectivity, order, other)")
    _storage_option(i)

    e = sub.add_parser("evaluate", help="rate against distortion on your animation, beside the peers")
    e.add_argument("input", help="any input 'coddyac compress' takes")
    e.add_argument("--faces", default=None, metavar="MESH",
                   help="OBJ or PLY holding the connectivity of a .pc2/.mdd point cache")
    e.add_argument("--kg", type=_number_list, default=",".join(f"{k:g}" for k in EVALUATE_KG), metavar="K,K,..",
                   help="the KG targets to compress at (default %(default)s)")
    e.add_argument("--peers", type=_name_list, default=",".join(EVALUATE_PEERS), metavar="NAME,..",
                   help="peers measured the same way: draco (on every frame), zstd (float32, lossless), gltfpack "
                        "(glTF morph targets, -cc), paper (--profile paper); '' for none (default %(default)s)")
    e.add_argument("--out", default="evaluation", metavar="DIR",
                   help="where results.json, results.csv and the pictures go (default %(default)s)")
    _input_options(e)
    e.add_argument("--quiet", action="store_true", help="no progress")
    e.add_argument("--patch-vertices", type=_positive_int, default=defaults.patch_vertices, metavar="P")
    e.add_argument("--max-cells", type=_positive_int, default=defaults.max_cells, metavar="K")
    e.add_argument("--segment-frames", type=_positive_int, default=defaults.segment_frames, metavar="S")
    _storage_option(e)

    v = sub.add_parser("view", help="play an archive in a web browser (decoded there, by the JavaScript decoder)")
    v.add_argument("archive", help="a local archive")
    v.add_argument("--port", type=_port, default=0, metavar="P", help="the port on 127.0.0.1 (default: a free one)")
    v.add_argument("--no-browser", action="store_true", help="print the URL only; open no browser")
    v.add_argument("--export", default=None, metavar="DIR",
                   help="write the page, the decoder and the archive into DIR (a static site) instead of serving")
    v.add_argument("--overwrite", action="store_true", help="replace an existing --export folder")

    s = sub.add_parser("sample", help="write the built-in sample animation (.npz)")
    s.add_argument("output")
    s.add_argument("--frames", type=_positive_int, default=120)
    s.add_argument("--overwrite", action="store_true")
    return parser


def _table(info: dict) -> str:
    rows = [
        ("archive", info["path"]),
        ("format version", info["format_version"]),
        ("profile", info["profile"]),
        ("frames x vertices", f"{info['frames']} x {info['vertices']}"),
        ("vertex order", "the input's" if info["vertex_order"] == "input" else
         f"{info['vertex_order']} (--any-order: not the input's)"),
        ("patches", f"{info['patches']} of at most {info['chunk_vertices']} vertices, "
                    f"{info['ghost_vertices']} ghost vertices"),
        ("triangles", info["triangles"]),
        *_polygon_rows(info),
        *_source_rows(info.get("source")),
        *(_basis_rows(info["cells"]) if len(info["segments"]) == 1 else _segment_rows(info["segments"])),
        ("basis / predictor", f"{info['basis_codec']} / {info['predictor']}"),
        ("target", _target_text(info["target"])),
    ]
    total = max(info["total_bits"], 1)
    for part in ("basis", "mean", "residuals", "connectivity", "order", "other"):
        bits = info["bits"][part]
        rows.append((f"  {part}", f"{bits / 8:>10.0f} bytes {100 * bits / total:5.1f} %"))
    rows += [
        ("total", f"{info['total_bits'] / 8:.0f} bytes"),
        ("bpvf", f"{info['bpvf']:.4f}"),
        ("connectivity", f"{info['connectivity_bits_per_triangle']:.3f} bits/triangle"),
        ("KG error", f"{info['kg']:.4f}"),
        ("MSE", f"{info['mse']:.4g}"),
        ("max error", f"{info['max_error']:.4g}"),
    ]
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{width}}  {v}" for k, v in rows)


def _source_rows(source: dict | None) -> list[tuple[str, str]]:
    """What a USD or glTF input said of itself: the file, what was read from it, its timing."""
    if not source:
        return []
    read = [f"{key} {source[key]}" for key in ("prim", "animation", "mesh", "space") if source.get(key) is not None]
    rows = [("source", ", ".join([str(source.get("file") or source.get("source_file") or "?"), *read]))]
    times = source.get("time_codes", source.get("times"))
    unit = "time codes" if "time_codes" in source else "seconds"
    if isinstance(times, dict):
        last = times["start"] + (times["count"] - 1) * times["step"]
        timing = f"{times['start']:g} to {last:g} {unit}, every {times['step']:g}"
    elif isinstance(times, list) and times:
        timing = f"{len(times)} times, {times[0]:g} to {times[-1]:g} {unit}"
    else:
        timing = "no times"
    rate = f"{source['fps']:g} fps, " if isinstance(source.get("fps"), (int, float)) else ""
    return rows + [("timing", rate + timing)]


def _polygon_rows(info: dict) -> list[tuple[str, str]]:
    """The input's polygons and what restoring them costs (archives of polygons only)."""
    if not info.get("polygons"):
        return []
    bits = info["polygon_bits"]
    return [("polygons", f"{info['polygons']}, {bits / 8:.0f} bytes to restore them "
                         f"({bits / info['polygons']:.3f} bits/polygon, in connectivity)")]


def _basis_rows(cells: list[dict]) -> list[tuple[str, str]]:
    """N and q: the archive's, or every cell's (its patches, N, q) where the cells have bases
    of their own."""
    if len(cells) == 1:
        return [("basis size N", str(cells[0]["basis_size"])), ("step q", f"{cells[0]['step']:.6g}")]
    rows = [("bases", f"{len(cells)} cells, N {min(c['basis_size'] for c in cells)} to "
                      f"{max(c['basis_size'] for c in cells)}")]
    first = 0
    for k, c in enumerate(cells):
        patches = f"patch {first}" if c["patches"] == 1 else f"patches {first}-{first + c['patches'] - 1}"
        rows.append((f"  cell {k}", f"{patches}: N {c['basis_size']}, q {c['step']:.6g}"))
        first += c["patches"]
    return rows


def _segment_rows(segments: list[dict]) -> list[tuple[str, str]]:
    """Each temporal segment's frames, N and q (format version 8)."""
    rows = [("segments", f"{len(segments)}, each with its own bases")]
    for k, seg in enumerate(segments):
        sizes = [c["basis_size"] for c in seg["cells"]]
        steps = [c["step"] for c in seg["cells"]]
        coding = f"N {sizes[0]}, q {steps[0]:.6g}" if len(sizes) == 1 else \
            f"{len(sizes)} cells, N {min(sizes)} to {max(sizes)}"
        rows.append((f"  segment {k}", f"frames {seg['first']}-{seg['first'] + seg['frames'] - 1}: {coding}"))
    return rows


def _basis_text(cells: list[dict]) -> str:
    """N and q in a line: the archive's, or the cells' count and range of N."""
    if len(cells) == 1:
        return f"N={cells[0]['basis_size']}, step={cells[0]['step']:.4g}"
    sizes = [c["basis_size"] for c in cells]
    return f"{len(cells)} cells of N={min(sizes)}-{max(sizes)}"


def _target_text(target: dict | None) -> str:
    """What the archive's compress was asked for, as a line (older archives did not record it)."""
    if target is None:
        return "not recorded"
    names = {"kg": "KG <= {:g}", "bpvf": "bpvf <= {:g}", "max_error": "max error <= {:g}",
             "basis_size": "N = {:d}", "step": "step = {:g}"}
    return ", ".join(names[k].format(v) for k, v in target.items() if k in names)


def _run(args) -> int:
    if args.command == "compress":
        if args.old_patch_vertices is not None:
            return _fail("--chunk-vertices is now spelled --patch-vertices (the most vertices per coded patch)",
                         EXIT_USAGE)
        try:
            settings = Settings(profile=args.profile, target_kg=args.target_kg, target_bpvf=args.target_bpvf,
                                max_error=args.max_error, basis_size=args.basis, step=args.step,
                                patch_vertices=args.patch_vertices, read_vertices=args.read_vertices,
                                max_cells=args.max_cells, segment_frames=args.segment_frames,
                                patch_meshes_from=args.patch_meshes_from, any_order=args.any_order)
        except ValueError as exc:  # options that contradict each other
            return _fail(exc, EXIT_USAGE)
        from .compress import compress
        info = compress(args.input, args.output, settings, faces=args.faces, overwrite=args.overwrite,
                        address=args.scheduler, workers=args.workers, quiet=args.quiet,
                        storage_options=dict(args.storage_option) or None,
                        input_options=_read_input_options(args))
        if args.json:
            print(json.dumps(info))
        else:
            coding = _basis_text(info["cells"]) if len(info["segments"]) == 1 else f"{len(info['segments'])} segments"
            print(f"wrote {info['path']}: {info['total_bits'] / 8:.0f} bytes, {info['bpvf']:.4f} bpvf, {coding}"
                  f", KG {info['kg']:.4f}, "
                  f"MSE {info['mse']:.4g}, max error {info['max_error']:.4g}")
    elif args.command == "decompress":
        from .decompress import decompress
        out = decompress(args.archive, args.output, fmt=args.format, overwrite=args.overwrite,
                         frames=args.frames, address=args.scheduler, workers=args.workers,
                         quiet=args.quiet, storage_options=dict(args.storage_option) or None)
        faces = f"{out['triangles']} triangles" if out["polygons"] is None else \
            f"{out['polygons']} polygons ({out['triangles']} triangles)"
        print(f"wrote {out['path']}: {out['frames']} frames x {out['vertices']} vertices, {faces}")
    elif args.command == "ingest":
        from .ingest import ingest
        out = ingest(args.input, args.store, faces=args.faces, chunk_vertices=args.chunk_vertices,
                     overwrite=args.overwrite, storage_options=dict(args.storage_option) or None,
                     chunk_frames=args.chunk_frames, input_options=_read_input_options(args))
        dropped = "" if out["dropped_polygons"] is None else \
            f" (a store holds triangles: the input's {out['dropped_polygons']} polygons are not kept)"
        print(f"wrote {out['path']}: {out['frames']} frames x {out['vertices']} vertices in chunks of "
              f"{out['chunk_vertices']} vertices x {out['chunk_frames']} frames, {out['triangles']} triangles"
              f"{dropped}")
    elif args.command == "inspect":
        from coddyac_batch import api
        info = api.inspect_path(args.archive, dict(args.storage_option) or None)
        if args.plot is not None:
            if info.get("kind") == "trajectory store":
                return _fail(f"{args.archive}: --plot draws an archive's parts; this is a trajectory store",
                             EXIT_USAGE)
            from coddyac_batch.evaluate.pictures import archive_parts
            archive_parts(info, Path(args.plot))
        if args.json:
            print(json.dumps(info))
        elif info.get("kind") == "trajectory store":
            print("\n".join(f"{k:<22} {v}" for k, v in info.items()))
        else:
            print(_table(info))
    elif args.command == "evaluate":
        return _evaluate(args)
    elif args.command == "view":
        from coddyac_batch import view
        if args.export is not None:
            print(f"wrote {view.export_site(args.archive, args.export, args.overwrite)}: index.html, the decoder "
                  "and the archive (serve the folder with any web server)")
        else:
            view.serve(args.archive, args.port, open_browser=not args.no_browser)
    elif args.command == "sample":
        from coddyac_batch.io import Animation, write_animation
        from coddyac_batch.testing.sample import sample_animation
        out = Path(args.output)
        if out.exists() and not args.overwrite:
            raise OutputExistsError(f"{out}: output exists (use --overwrite to replace it)")
        vertices, faces = sample_animation(args.frames)
        write_animation(out, Animation(vertices=vertices, faces=faces, source="sample"), overwrite=args.overwrite)
        print(f"wrote {out}: sample animation, {vertices.shape[0]} frames x {vertices.shape[1]} vertices")
    return 0


def _evaluate(args) -> int:
    unknown = sorted(set(args.peers) - set(EVALUATE_PEERS))
    if unknown:
        return _fail(f"--peers: unknown {', '.join(unknown)} (choose from {', '.join(EVALUATE_PEERS)})", EXIT_USAGE)
    from coddyac_batch.evaluate import evaluate
    try:
        settings = Settings(patch_vertices=args.patch_vertices, max_cells=args.max_cells,
                            segment_frames=args.segment_frames)
    except ValueError as exc:
        return _fail(exc, EXIT_USAGE)
    progress = None if args.quiet else _progress_line
    results = evaluate(args.input, faces=args.faces, kg=args.kg, peers=args.peers, out=args.out, settings=settings,
                       progress=progress, storage_options=dict(args.storage_option) or None,
                       input_options=_read_input_options(args))
    for peer, why in results["skipped"].items():
        print(f"coddyac: evaluate: {peer} skipped: {why}", file=sys.stderr)
    if not args.quiet:
        print(f"wrote {args.out}: results.json, results.csv, {len(results['pictures'])} pictures, report.html "
              f"({len(results['points'])} points)")
    return 0


def _port(text: str) -> int:
    """A TCP port, 0 (any free one) to 65535."""
    try:
        port = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a port number: {text!r}") from None
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"a port is 0 to 65535, not {port}")
    return port


def _progress_line(done: int, total: int, label: str) -> None:
    """One line for the whole sweep, rewritten in place on a terminal (a line a point else)."""
    width = 30
    filled = width * done // max(total, 1)
    text = f"coddyac: evaluate [{'#' * filled}{'.' * (width - filled)}] {done}/{total} {label}"
    if sys.stderr.isatty():
        end = "\n" if done == total else ""
        print(f"\r{text:<80}", end=end, file=sys.stderr, flush=True)
    else:
        print(text, file=sys.stderr, flush=True)


def _fail(message, status: int) -> int:
    print(f"coddyac: error: {message}", file=sys.stderr)
    return status


def _unclassified(exc: Exception) -> int:
    """An OSError or a storage client's error that no reader named: a missing or existing file
    is the user's (2), any other failure the storage's (3)."""
    where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
    detail = " ".join(str(getattr(exc, "strerror", None) or exc).split())
    return _fail(f"{where}{detail}", EXIT_STORAGE if storage_failure(exc) else EXIT_USAGE)


def main(argv=None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    try:
        return _run(args)
    except StorageError as exc:
        return _fail(exc, EXIT_STORAGE)
    except CoddyacError as exc:
        return _fail(exc, EXIT_USAGE)
    except Exception as exc:
        if not (isinstance(exc, OSError) or storage_failure(exc)):
            raise  # a bug: its traceback
        return _unclassified(exc)
    except KeyboardInterrupt:
        print("coddyac: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
