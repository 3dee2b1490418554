"""Batch job: compress many animations, one after the other, each as the compress job.

Each input runs :func:`pipelines.compress.compress`, so it reads any input kind (npz, frames,
PC2/MDD with ``--faces``, stores, URLs), resumes after a crash, and spreads its chunks and patches
over the local pool or the cluster at ``--scheduler``: the parallelism is inside each job.

    python -m pipelines.batch OUTDIR INPUT [INPUT ...] [--target-kg E] [--profile P]
                              [--faces MESH] [--scheduler ADDRESS] [--workers N] [--overwrite]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from coddyac_batch.codec.settings import Settings
from coddyac_batch.errors import CoddyacError

from .compress import compress


def archive_name(source: str) -> str:
    return Path(source.rstrip("/")).stem + ".zarr"


def compress_many(sources, outdir, settings: Settings, overwrite: bool = False, faces=None,
                  address: str | None = None, workers: int | None = None) -> list[dict]:
    """Compress every source into ``outdir/NAME.zarr``; returns the inspect summaries in input
    order. ``faces``: the connectivity mesh of point-cache inputs (one for all)."""
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    return [compress(src, outdir / archive_name(str(src)), settings, faces=faces, overwrite=overwrite,
                     address=address, workers=workers) for src in sources]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m pipelines.batch")
    parser.add_argument("outdir")
    parser.add_argument("inputs", nargs="+")
    target = parser.add_mutually_exclusive_group()
    target.add_argument("--target-kg", type=float, default=Settings().target_kg)
    target.add_argument("--target-bpvf", type=float, default=None, metavar="R")
    parser.add_argument("--max-error", type=float, default=None, metavar="E")
    parser.add_argument("--profile", choices=("default", "paper"), default=Settings().profile)
    parser.add_argument("--faces", default=None, metavar="MESH", help="connectivity of point-cache inputs")
    parser.add_argument("--overwrite", action="store_true")
    parser.add_argument("--scheduler", default=None, metavar="ADDRESS", help="a dask.distributed scheduler")
    parser.add_argument("--workers", type=int, default=None, help="local worker threads (default: every core)")
    args = parser.parse_args(argv)
    try:
        settings = Settings(profile=args.profile, target_kg=args.target_kg, target_bpvf=args.target_bpvf,
                            max_error=args.max_error)
    except ValueError as exc:
        print(f"pipelines.batch: error: {exc}", file=sys.stderr)
        return 2
    try:
        results = compress_many(args.inputs, args.outdir, settings, args.overwrite, faces=args.faces,
                                address=args.scheduler, workers=args.workers)
    except CoddyacError as exc:
        print(f"pipelines.batch: error: {exc}", file=sys.stderr)
        return 2
    for info in results:
        print(f"{info['path']}: {info['bpvf']:.4f} bpvf, KG {info['kg']:.4f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
