"""Batch job: compress many animations in parallel with dask.

Each input is one task running the library's file-level compression; the scheduler is dask's
default (threads) unless a dask.distributed client is active or ``scheduler`` names one.

    python -m pipelines.batch OUTDIR INPUT [INPUT ...] [--target-kg E] [--profile P]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import dask

from coddyac_batch.api import compress_file
from coddyac_batch.errors import CoddyacError
from coddyac_batch.settings import Settings


def archive_name(source: str) -> str:
    return Path(source.rstrip("/")).stem + ".zarr"


def compress_many(sources, outdir, settings: Settings, overwrite: bool = False, scheduler=None):
    """Compress every source into ``outdir``; returns the inspect summaries in input order."""
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    tasks = [dask.delayed(compress_file)(src, outdir / archive_name(src), settings, overwrite)
             for src in sources]
    return list(dask.compute(*tasks, scheduler=scheduler))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m pipelines.batch")
    parser.add_argument("outdir")
    parser.add_argument("inputs", nargs="+")
    parser.add_argument("--target-kg", type=float, default=0.5)
    parser.add_argument("--profile", choices=("default", "paper"), default="default")
    parser.add_argument("--overwrite", action="store_true")
    parser.add_argument("--scheduler", default=None, help="dask scheduler name (threads, processes, sync)")
    args = parser.parse_args(argv)
    try:
        results = compress_many(args.inputs, args.outdir, Settings(profile=args.profile, target_kg=args.target_kg),
                                args.overwrite, args.scheduler)
    except CoddyacError as exc:
        print(f"pipelines.batch: error: {exc}", file=sys.stderr)
        return 2
    for info in results:
        print(f"{info['path']}: {info['bpvf']:.4f} bpvf, KG {info['kg']:.4f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
