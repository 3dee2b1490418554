"""`coddyac evaluate` and coddyac_batch.evaluate: every point measured against the input the same
way, the results' schema, pictures that show something, and the command through the real
console script."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from coddyac_batch import metrics
from coddyac_batch.codec import decoder
from coddyac_batch.evaluate import COLUMNS, evaluate, measure, peers
from coddyac_batch.evaluate.pictures import COLOURS, DPI, SIZE
from coddyac_batch.io import Animation, AnimationSource
from coddyac_batch.metrics.sted import sted

COMMAND = Path(sys.executable).parent / "coddyac"


def test_the_measure_of_frame_blocks_is_the_whole_arrays_error(monkeypatch):
    """Against metrics.error_report over the whole arrays (the slow reference), with blocks of
    a few frames so that several blocks and a short last one are combined."""
    rng = np.random.default_rng(1)
    original = rng.normal(size=(11, 40, 3)).astype(np.float32)
    decoded = (original + rng.normal(scale=0.01, size=original.shape)).astype(np.float32)
    monkeypatch.setattr(measure, "BLOCK_VALUES", 3 * 40 * 3)  # 3 frames a block
    faces = np.array([[0, 1, 2], [2, 3, 4], [4, 5, 0]])
    source = AnimationSource(Animation(vertices=original, faces=faces, source="x"))
    error, _, rms, largest = measure.measured_error(source, lambda a, b: decoded[a:b])
    reference = {**metrics.error_report(original, decoded), **sted(original, decoded, faces)}
    for key in ("kg", "mse", "max_error", "sted", "sted_s", "sted_t"):
        assert error[key] == pytest.approx(reference[key], rel=1e-9)
    distance = np.sqrt(((decoded.astype(np.float64) - original) ** 2).sum(-1))
    assert np.allclose(rms, np.sqrt((distance ** 2).mean(1))) and np.allclose(largest, distance.max(1))


def test_every_point_has_every_column_and_the_codec_meets_its_targets(evaluated, sample):
    results, _ = evaluated
    assert results["input"] == {"path": str(sample[0]), "frames": 16, "vertices": sample[1].shape[1],
                                "triangles": results["input"]["triangles"]}
    assert all(set(COLUMNS) <= set(p) for p in results["points"])
    ours = [p for p in results["points"] if p["method"] == "coddyac"]
    assert [p["target_kg"] for p in ours] == [1.0, 0.3]
    assert all(p["kg"] <= p["target_kg"] * (1 + 1e-9) and p["bpvf"] > 0 for p in ours)
    assert 0 < ours[1]["sted"] < ours[0]["sted"]  # the tighter target distorts the edges less
    # Paper and ours at the same targets; ours smaller at each (the default profile's point).
    paper = {p["target_kg"]: p for p in results["points"] if p["method"] == "paper"}
    assert all(p["bpvf"] < paper[p["target_kg"]]["bpvf"] for p in ours)
    assert [r["target_kg"] for r in results["frames_error"]] == [1.0, 0.3]
    assert all(len(r["rms"]) == 16 and max(r["rms"]) <= max(r["max"]) for r in results["frames_error"])
    parts = results["parts"][0]
    assert set(parts) == {"target_kg", "basis", "mean", "residuals", "connectivity", "order", "other"}


@pytest.mark.skipif(not (peers.available("draco") and peers.available("zstd")), reason="peers not installed")
def test_the_peers_are_measured_the_same_way(evaluated, sample):
    results, _ = evaluated
    draco = [p for p in results["points"] if p["method"] == "draco"]
    assert [p["setting"] for p in draco] == [f"{b} bits" for b in peers.DRACO_BITS]
    kgs = [p["kg"] for p in draco]
    assert kgs == sorted(kgs, reverse=True) and kgs[-1] < 0.05  # more bits, less error, no floor
    steds = [p["sted"] for p in draco]
    assert steds == sorted(steds, reverse=True) and steds[-1] > 0
    with np.load(sample[0]) as data:
        unused = sample[1].shape[1] - len(np.unique(data["faces"]))
    assert all(p["dropped_vertices"] == unused for p in draco)
    (zstd,) = [p for p in results["points"] if p["method"] == "zstd"]
    assert (zstd["kg"], zstd["max_error"], zstd["sted"]) == (0.0, 0.0, 0.0)
    # The input's float32 coordinates through zstd at level 19, in one frame: computed here in one
    # call (the streamed frame does not record the content size, so neither does this one).
    import zstandard
    frames, vertices = sample[1].shape[:2]
    expected = len(zstandard.ZstdCompressor(level=19, write_content_size=False).compress(
        np.ascontiguousarray(sample[1], dtype="<f4").tobytes()))
    assert zstd["setting"] == "level 19" and zstd["bytes"] == expected
    assert zstd["bpvf"] == pytest.approx(8 * expected / (vertices * frames), rel=1e-12)
    assert results["skipped"] == {}


def test_the_csv_holds_the_json_points(evaluated):
    results, out = evaluated
    on_disk = json.loads((out / "results.json").read_text())
    assert on_disk["points"] == results["points"] and on_disk["versions"]["numpy"] == np.__version__
    with open(out / "results.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert tuple(rows[0]) == COLUMNS and len(rows) == len(results["points"])
    for row, point in zip(rows, results["points"]):
        assert row["method"] == point["method"] and float(row["bpvf"]) == pytest.approx(point["bpvf"])


def test_the_pictures_are_pngs_that_show_the_curves(evaluated):
    from matplotlib.image import imread
    results, out = evaluated
    assert sorted(Path(p).name for p in results["pictures"]) == \
        ["bit_parts.png", "error_on_mesh_kg0.3.png", "error_on_mesh_kg1.png", "error_over_time.png",
         "rate_distortion.png", "rate_sted.png"]
    for path in results["pictures"]:
        assert Path(path).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        image = imread(path)[..., :3]
        assert image.shape[:2] == (int(SIZE[1] * DPI), int(SIZE[0] * DPI))
        assert image.std() > 0.05  # not blank
    # The mesh pictures: the input in grey beside the decoded frame in the colours of its error.
    from matplotlib import pyplot as plt
    mesh = imread(out / "error_on_mesh_kg1.png")[..., :3]
    grey = np.abs(mesh - mesh.mean(axis=-1, keepdims=True)).max(axis=-1) < 0.01
    coloured = ~grey & (mesh.sum(axis=-1) < 2.9)
    assert grey[:, :mesh.shape[1] // 2].sum() > 500 and coloured[:, mesh.shape[1] // 2:].sum() > 500
    inferno = plt.get_cmap("inferno")(np.linspace(0, 1, 64))[:, :3]
    assert (np.abs(mesh[coloured][:, None] - inferno[None]).max(axis=-1).min(axis=1) < 0.15).mean() > 0.5
    ours = np.array([int(COLOURS["coddyac"][i:i + 2], 16) / 255 for i in (1, 3, 5)])
    for name in ("rate_distortion.png", "rate_sted.png"):
        rd = imread(out / name)[..., :3]
        assert (np.abs(rd - ours).max(axis=-1) < 0.02).sum() > 100  # the codec's curve is drawn


def test_a_missing_peer_is_reported_and_skipped(sample, monkeypatch, tmp_path):
    monkeypatch.setattr(peers, "available", lambda name: False)
    results = evaluate(sample[0], kg=(1.0,), peers=("draco", "zstd"), out=tmp_path)
    assert set(results["skipped"]) == {"draco", "zstd"} and "pip install" in results["skipped"]["draco"]
    assert {p["method"] for p in results["points"]} == {"coddyac"}
    with pytest.raises(ValueError, match="unknown peer"):
        evaluate(sample[0], peers=("nope",))


def test_the_measured_codec_error_is_what_the_decoder_gives(sample, tmp_path):
    """The evaluation's KG for a point equals the error of decoder.decode of the same archive."""
    from coddyac_batch.codec import encoder
    from coddyac_batch.codec.settings import Settings
    path, vertices = sample
    with np.load(path) as data:
        faces = data["faces"]
    contents = encoder.encode(vertices, faces, Settings(target_kg=1.0)).contents
    decoded, _ = decoder.decode(contents)
    results = evaluate(path, kg=(1.0,), peers=())
    assert results["points"][0]["kg"] == pytest.approx(metrics.error_report(vertices, decoded)["kg"], rel=1e-9)


def test_the_command_writes_everything_and_refuses_bad_options_in_one_line(sample, tmp_path):
    out = tmp_path / "ev"
    done = subprocess.run([str(COMMAND), "evaluate", str(sample[0]), "--kg", "1", "--peers", "zstd",
                           "--out", str(out)], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    assert {p.name for p in out.iterdir()} >= {"results.json", "results.csv", "rate_distortion.png"}
    assert "evaluate [" in done.stderr and "wrote" in done.stdout
    quiet = subprocess.run([str(COMMAND), "evaluate", str(sample[0]), "--kg", "1", "--peers", "", "--quiet",
                            "--out", str(tmp_path / "q")], capture_output=True, text=True, timeout=600)
    assert quiet.returncode == 0 and quiet.stderr == "" and quiet.stdout == ""
    for args, fragment in ((["--peers", "draco,nope"], "unknown nope"), ([], "no such file")):
        source = str(sample[0]) if args else str(tmp_path / "missing.npz")
        bad = subprocess.run([str(COMMAND), "evaluate", source, *args, "--out", str(tmp_path / "b")],
                             capture_output=True, text=True, timeout=600)
        assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1, bad.stderr
        assert fragment in bad.stderr and "Traceback" not in bad.stderr


def test_inspect_plot_draws_one_archives_parts(sample, tmp_path):
    from matplotlib.image import imread
    archive = tmp_path / "a.zarr"
    assert subprocess.run([str(COMMAND), "compress", str(sample[0]), str(archive), "--quiet"],
                          capture_output=True, timeout=600).returncode == 0
    picture = tmp_path / "parts.png"
    done = subprocess.run([str(COMMAND), "inspect", str(archive), "--plot", str(picture)], capture_output=True,
                          text=True, timeout=600)
    assert done.returncode == 0 and "bpvf" in done.stdout, done.stderr
    image = imread(picture)[..., :3]
    assert image.shape[:2] == (int(SIZE[1] * DPI), int(SIZE[0] * DPI)) and image.std() > 0.05
    from coddyac_batch.evaluate.pictures import PARTS
    residuals = np.array([int(PARTS["residuals"][i:i + 2], 16) / 255 for i in (1, 3, 5)])
    assert (np.abs(image - residuals).max(axis=-1) < 0.02).sum() > 100  # the residuals' bar


@pytest.mark.skipif(peers.gltfpack_missing() is not None, reason=str(peers.gltfpack_missing()))
def test_gltfpack_is_measured_at_each_position_precision(evaluated, sample):
    """Our .glb of the input through gltfpack -cc, decoded by meshoptimizer's decoder: more bits
    cost more bytes and leave less error, within what the quantization step allows."""
    points = [p for p in evaluated[0]["points"] if p["method"] == "gltfpack"]
    assert [p["setting"] for p in points] == [f"{b} bits" for b in peers.GLTFPACK_BITS]
    sizes, kgs = [p["bytes"] for p in points], [p["kg"] for p in points]
    assert sizes == sorted(sizes) and kgs == sorted(kgs, reverse=True) and kgs[-1] > 0
    vertices = sample[1]
    extent = float((vertices.max(axis=(0, 1)) - vertices.min(axis=(0, 1))).max())
    for bits, p in zip(peers.GLTFPACK_BITS, points):
        assert p["max_error"] <= 2 * extent / (2 ** bits - 1), (bits, p["max_error"])
        assert p["bpvf"] < 96 and p["merged_vertices"] >= 0


def test_without_gltfpack_the_reason_is_reported_and_it_is_skipped(sample, monkeypatch):
    monkeypatch.setattr(peers, "gltfpack_missing", lambda: "node is not on PATH (the gltfpack peer runs ...)")
    results = evaluate(sample[0], kg=(1.0,), peers=("gltfpack",))
    assert "node is not on PATH" in results["skipped"]["gltfpack"]
    assert not any(p["method"] == "gltfpack" for p in results["points"])
