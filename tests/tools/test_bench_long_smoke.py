"""benchmarks.long stays runnable: the whole measurement on a tiny generated input (a reduced plan,
nothing written to BENCHMARKS.md), its seam figures, its targets and the section rewriting.
Figures are not checked (no timing tests)."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from benchmarks import long as bench
from coddyac_batch.codec.segments import plan_segments

#: Segment length of the tiny run: 40 frames in two segments.
SEGMENT = 24


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """The reduced benchmark run on the built-in sample (2770 vertices, 24 frames ping-ponged to
    20 and 40 frames; segments of at most 24 frames: two at 40): the results and the plan."""
    from coddyac_batch.testing.sample import sample_animation

    root = tmp_path_factory.mktemp("bench-long")
    npz = root / "sample.npz"
    vertices, faces = sample_animation(24)
    np.savez(npz, vertices=vertices, faces=faces)
    plan = replace(bench.make_plan(quick=True, dense=bench.Input(npz)), pc2_frames=(20, 40), store_frames=(40,),
                   global_frames=(40,), segment_frames=SEGMENT, seek_repeats=1, chunk_frames=8,
                   frames_scale=50)
    return bench.run(plan, root / "scratch"), plan


def test_reduced_benchmark_runs_end_to_end(tiny):
    results, plan = tiny
    runs = {(r.kind, r.frames, r.global_basis): r for r in results["runs"]}
    assert set(runs) == {("pc2", 20, False), ("pc2", 40, False), ("store", 40, False), ("pc2", 40, True)}
    assert runs[("pc2", 40, False)].segments == len(plan_segments(40, SEGMENT)) > 1
    assert runs[("pc2", 40, True)].segments == 1
    for r in runs.values():
        assert r.seconds and r.peak_rss_mb[0] > 0 and r.bpvf > 0
    # The store holds the PC2's vertices: the same archive.
    assert runs[("store", 40, False)].summary["same_as_pc2"] is True
    (s,) = results["seeks"]
    assert s["frame"] == 20 and s["open_s"] > 0 and s["first_frame_s"] > 0
    seams = results["seams"]
    assert seams["frames"] == 40 and seams["borders"] == runs[("pc2", 40, False)].segments - 1
    # Within the KG target's error: small against the sample's size (about 2 units).
    assert 0 < seams["mean_all"] < 0.1
    text = bench.render(results)
    assert "Against the targets:" in text and "## " not in text
    assert "Rate at 40 frames" in text and "not measured (--quick)" in text
    assert "Time from PC2, 20 -> 40 frames (2x)" in text and "from a store: not measured" in text
    json.dumps(bench._jsonable(results), default=float)


def test_main_with_no_write_leaves_benchmarks_md_alone(tiny, monkeypatch, tmp_path, capsys):
    results, _ = tiny
    target = tmp_path / "BENCHMARKS.md"
    target.write_text("# Benchmarks\n\n## Fuzzing\n\nhand\n")
    monkeypatch.setattr(bench, "REPO", tmp_path)
    monkeypatch.setattr(bench, "run", lambda plan, scratch: results)
    out = tmp_path / "r.json"
    assert bench.main(["--quick", "--no-write", "--scratch", str(tmp_path / "s"), "--json", str(out)]) == 0
    assert target.read_text() == "# Benchmarks\n\n## Fuzzing\n\nhand\n"
    assert bench.SECTION in capsys.readouterr().out
    assert json.loads(out.read_text())["runs"]
    # Without --no-write the section goes before the hand-written Fuzzing record.
    assert bench.main(["--quick", "--scratch", str(tmp_path / "s")]) == 0
    body = target.read_text()
    assert body.index(bench.SECTION) < body.index("## Fuzzing") and bench.BEGIN in body and bench.END in body
    # A smoke run (--frames-scale) never writes.
    target.write_text("# Benchmarks\n")
    assert bench.main(["--quick", "--frames-scale", "10", "--scratch", str(tmp_path / "s")]) == 0
    assert target.read_text() == "# Benchmarks\n"
    # A missing input: exit status 2, one line.
    monkeypatch.undo()
    assert bench.main(["--quick", "--no-write", "--dense", str(tmp_path / "none.npz"),
                       "--scratch", str(tmp_path / "s")]) == 2
    assert "none.npz: no such input" in capsys.readouterr().err


def test_plans():
    full = bench.make_plan()
    assert full.pc2_frames == (1000, 2000, 8000) and full.store_frames == (1000, 8000)
    assert full.global_frames == (1000, 2000) and full.long_frames == 18000 and full.repeats == 3
    assert full.long is not None and full.long.levels == 1 and full.segment_frames is None
    quick = bench.make_plan(quick=True, frames_scale=10)
    assert quick.long is None and quick.repeats == 1
    assert quick.pc2_frames == (100, 200, 800) and quick.segment_frames == 102 and quick.long_frames == 1800
    assert bench.Input.parse("a/b.npz:2") == bench.Input(bench.Path("a/b.npz"), 2)
    assert bench.Input.parse("a/b.npz") == bench.Input(bench.Path("a/b.npz"), 0)


def test_seam_figures():
    segments = plan_segments(100, 40)  # borders around frames 30..38 and 61..69
    rms = np.full(100, 1.0)
    rms[60] = 1.5  # a jump just before the second shared run: near a border
    rms[10] = 1.2  # inside the first segment
    fig = bench.seam_figures(rms, segments, margin=8)
    assert fig["borders"] == len(segments) - 1 == 2
    assert fig["max_near"] == 1.5 and fig["max_inside"] == 1.2
    assert fig["step_near"] == pytest.approx(0.5) and fig["step_inside"] == pytest.approx(0.2)
    near = sum(min(100, a.stop + 8) - max(0, b.first - 8) for a, b in zip(segments, segments[1:]))
    assert fig["near_frames"] == near
    one = bench.seam_figures(np.ones(10), plan_segments(10, 40))
    assert one["borders"] == 0 and one["mean_near"] is None and one["step_inside"] == 0.0


def test_write_section_keeps_hand_notes_and_other_sections(tmp_path):
    path = tmp_path / "BENCHMARKS.md"
    path.write_text(f"# Benchmarks\n\n## Scale (out of core)\n\nscale\n\n{bench.SECTION}\n\nold hand table\n\n"
                    "## Fuzzing\n\nfuzz\n")
    assert bench.write_section("FIRST", path) == f"{bench.SECTION}\n\nold hand table\n\n"
    body = path.read_text()
    assert "old hand table" not in body and "FIRST" in body and body.endswith("## Fuzzing\n\nfuzz\n")
    assert "scale\n" in body
    path.write_text(body.replace(bench.END + "\n", bench.END + "\n\nhand note\n"))
    assert bench.write_section("SECOND", path) is None
    body = path.read_text()
    assert "FIRST" not in body and "SECOND" in body and "hand note" in body
    assert body.index("SECOND") < body.index("hand note") < body.index("## Fuzzing")
    # The Scale benchmark's rewrite keeps this section and the ones after it.
    from benchmarks import scale

    scale.write_section("## Scale (out of core)\n\nnew scale\n", path)
    body = path.read_text()
    assert "new scale" in body and "SECOND" in body and "hand note" in body and body.endswith("fuzz\n")
    assert body.index("new scale") < body.index(bench.SECTION) < body.index("## Fuzzing")
