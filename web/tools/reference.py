"""Reference data for the JavaScript decoder's tests: what the Python decoder gives for an archive.

    python web/tools/reference.py ARCHIVE OUT_PREFIX [--expected NPZ]

writes ``OUT_PREFIX.json`` (the counts, the Python decoder's error if it refuses the archive) and,
for an archive it decodes, ``OUT_PREFIX.frames.f32`` (every frame, (F, V, 3) float32
little-endian, frame-major), ``OUT_PREFIX.faces.u32`` ((T, 3) uint32), and for an archive of
polygons ``OUT_PREFIX.polygon_sizes.u32`` and ``OUT_PREFIX.polygon_corners.u32``. With
``--expected``, the golden fixture's ``vertices`` go to ``OUT_PREFIX.expected.f32`` as well.

Several archives in one run (faster: one interpreter start): ``--batch LIST.json``, a JSON list
of [archive, out_prefix] pairs.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np


def dump(archive: str, prefix: str, expected: str | None = None) -> dict:
    from coddyac_batch.archive import read_archive
    from coddyac_batch.codec import decoder
    from coddyac_batch.errors import FormatError

    info: dict = {"archive": archive}
    # decoder.decode, what `coddyac decompress` runs: it checks the header's counts against the
    # bytes before sizing its output (open_archive(...).frames sizes it first).
    try:
        contents = read_archive(archive)
        frames, faces = decoder.decode(contents)
        polygons = decoder.polygons(contents)
    except (FormatError, MemoryError) as exc:
        info["error"] = f"{type(exc).__name__}: {exc}"
        Path(f"{prefix}.json").write_text(json.dumps(info))
        return info
    header = contents.header
    faces = np.asarray(faces)
    info.update(frames=int(header["frames"]), vertices=int(header["vertices"]), triangles=int(len(faces)),
                format_version=int(header["format_version"]), polygons=polygons is not None)
    np.ascontiguousarray(frames, dtype="<f4").tofile(f"{prefix}.frames.f32")
    np.ascontiguousarray(faces, dtype="<u4").tofile(f"{prefix}.faces.u32")
    if polygons is not None:
        sizes, corners = polygons
        np.ascontiguousarray(sizes, dtype="<u4").tofile(f"{prefix}.polygon_sizes.u32")
        np.ascontiguousarray(corners, dtype="<u4").tofile(f"{prefix}.polygon_corners.u32")
    if expected:
        golden = np.load(expected)
        np.ascontiguousarray(golden["vertices"], dtype="<f4").tofile(f"{prefix}.expected.f32")
        info["expected"] = True
    Path(f"{prefix}.json").write_text(json.dumps(info))
    return info


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("archive", nargs="?")
    parser.add_argument("prefix", nargs="?")
    parser.add_argument("--expected")
    parser.add_argument("--batch")
    args = parser.parse_args(argv)
    if args.batch:
        for item in json.loads(Path(args.batch).read_text()):
            dump(*item)
        return 0
    if not (args.archive and args.prefix):
        parser.error("give ARCHIVE OUT_PREFIX, or --batch LIST.json")
    dump(args.archive, args.prefix, args.expected)
    return 0


if __name__ == "__main__":
    sys.exit(main())
