"""Corrupted copies of an archive for the JavaScript decoder's tests, their chunks' checksums
made right again, so that the decoders themselves meet the damage (a flipped byte under an
unchanged checksum only tests the checksum).

    python web/tools/mutate.py --batch LIST.json

LIST.json is a list of [source archive, output archive, mutation]; a mutation is one of

    {"kind": "stream", "offset": i, "xor": x}      byte i of the 'streams' chunk
    {"kind": "patch", "row": p, "offset": i, "xor": x}   byte i of patch p's first chunk (re-zstd)
    {"kind": "header", "field": name, "value": v}  a header field set, the checksum recomputed
    {"kind": "truncate_stream", "length": n}       the 'streams' array cut to n bytes (metadata too)

(offsets are taken modulo the payload's length).
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

import crc32c
import numpy as np


def _crc(payload: bytes) -> bytes:
    return payload + crc32c.crc32c(payload).to_bytes(4, "little")


def mutate(source: str, target: str, m: dict) -> None:
    from numcodecs import Zstd

    from coddyac_batch.archive.header import header_checksum

    src, out = Path(source), Path(target)
    if out.exists():
        shutil.rmtree(out)
    shutil.copytree(src, out)
    kind = m["kind"]
    if kind == "stream":
        chunk = out / "streams" / "c" / "0"
        payload = bytearray(chunk.read_bytes()[:-4])
        payload[m["offset"] % len(payload)] ^= m["xor"]
        chunk.write_bytes(_crc(bytes(payload)))
    elif kind == "patch":
        chunk = out / "patches" / "c" / str(m["row"]) / "0"
        zstd = Zstd(level=1)
        payload = bytearray(zstd.decode(chunk.read_bytes()[:-4]))
        payload[m["offset"] % len(payload)] ^= m["xor"]
        chunk.write_bytes(_crc(bytes(zstd.encode(np.frombuffer(bytes(payload), np.uint8)))))
    elif kind == "header":
        meta_path = out / "zarr.json"
        meta = json.loads(meta_path.read_text())
        header = meta["attributes"]["coddyac"]
        header.pop("checksum", None)
        header[m["field"]] = m["value"]
        header["checksum"] = header_checksum(header)
        meta_path.write_text(json.dumps(meta))
    elif kind == "truncate_stream":
        chunk = out / "streams" / "c" / "0"
        payload = chunk.read_bytes()[:-4][:m["length"]]
        chunk.write_bytes(_crc(payload))
        meta_path = out / "streams" / "zarr.json"
        meta = json.loads(meta_path.read_text())
        meta["shape"] = [len(payload)]
        meta["chunk_grid"]["configuration"]["chunk_shape"] = [max(1, len(payload))]
        meta_path.write_text(json.dumps(meta))
    else:
        raise ValueError(f"unknown mutation {kind!r}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--batch", required=True)
    args = parser.parse_args(argv)
    for source, target, m in json.loads(Path(args.batch).read_text()):
        mutate(source, target, m)
    return 0


if __name__ == "__main__":
    sys.exit(main())
