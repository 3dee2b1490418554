"""Whole-codec throughput and rate on real data: compress and decompress vertex-frames per second."""

from __future__ import annotations

from coddyac_batch.archive.format import header_cells
from coddyac_batch.codec import decoder, encoder
from coddyac_batch.codec.settings import Settings

from .common import load, median_seconds

DATASETS = ("dance", "chicken_crossing")


def run(repeats: int = 3) -> dict:
    out = {}
    for name in DATASETS:
        data = load(name)
        if data is None:
            continue
        vertices, faces = data
        settings = Settings()
        result = encoder.encode(vertices, faces, settings)
        # Fixed N and step (the largest cell's N, cell 0's step, for every cell) for the timing of
        # the passes without the search for them.
        first = header_cells(result.contents.header)[0]
        fixed = Settings(basis_size=result.contents.header["basis_size"], step=first.step)
        t_enc_auto = median_seconds(lambda: encoder.encode(vertices, faces, settings), repeats, warmup=0)
        t_enc = median_seconds(lambda: encoder.encode(vertices, faces, fixed), repeats)
        t_dec = median_seconds(lambda: decoder.decode(result.contents), repeats)
        vf = vertices.shape[0] * vertices.shape[1]
        bits = 8 * sum(len(s) for s in result.contents.streams.values())
        out[name] = {
            "frames": vertices.shape[0], "vertices": vertices.shape[1],
            "basis_size": result.contents.header["basis_size"],
            "kg": result.error["kg"],
            "compress_auto_s": t_enc_auto,
            "compress_fixed_s": t_enc,
            "decompress_s": t_dec,
            "compress_vf_per_s": vf / t_enc_auto,
            "compress_fixed_vf_per_s": vf / t_enc,
            "decompress_vf_per_s": vf / t_dec,
            "stream_bits": bits,
        }
    return out


if __name__ == "__main__":
    import json
    print(json.dumps(run(), indent=2))
