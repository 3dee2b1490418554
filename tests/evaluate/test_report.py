"""report.html of `coddyac evaluate`: the display sample (decimation, frame stride, read out of
core), its embedding decoded here as the page decodes it, a page that needs no network, and the
player looked at in headless Chromium as a person would: it draws both meshes, its slider, its
point choice, its play button and a drag change the picture, and its console stays quiet."""

from __future__ import annotations

import base64
import re
import subprocess
import sys
import zlib
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

from coddyac_batch.evaluate import evaluate, report
from coddyac_batch.io import Animation, AnimationSource
from coddyac_batch.testing.sample import sample_animation
from tests.evaluate import devtools

COMMAND = Path(sys.executable).parent / "coddyac"


# --- Decimation and frame stride ----------------------------------------------------------------


def _areas(positions, faces):
    corners = positions[faces]
    return 0.5 * np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]), axis=1)


def test_the_decimation_keeps_the_shape_on_input_vertices():
    vertices, faces = sample_animation(2)
    first = vertices[0].astype(np.float64)
    representatives, shown = report.decimate(first, faces, max_vertices=600)
    assert 400 < len(representatives) <= 600  # as fine as the limit allows, within it
    assert np.all(np.diff(representatives) > 0) and set(representatives) <= set(np.unique(faces))
    assert shown.min() == 0 and shown.max() == len(representatives) - 1
    assert len(np.unique(shown)) == len(representatives)  # every display vertex is a corner
    assert np.all((shown[:, 0] != shown[:, 1]) & (shown[:, 1] != shown[:, 2]) & (shown[:, 0] != shown[:, 2]))
    assert len(np.unique(np.sort(shown, axis=1), axis=0)) == len(shown)
    # The shape: every input vertex near a display vertex, and the surface's area about kept.
    diagonal = np.linalg.norm(first.max(axis=0) - first.min(axis=0))
    distance, _ = cKDTree(first[representatives]).query(first[np.unique(faces)])
    assert distance.max() < 0.03 * diagonal
    area = _areas(first, faces).sum()
    assert abs(_areas(first[representatives], shown).sum() - area) < 0.15 * area


def test_a_mesh_within_the_limit_keeps_its_faces_without_repeats():
    positions = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [5, 5, 5]], float)  # vertex 4 unused
    faces = np.array([[0, 1, 2], [1, 3, 2], [2, 1, 0], [1, 3, 2]])
    representatives, shown = report.decimate(positions, faces, max_vertices=10)
    assert representatives.tolist() == [0, 1, 2, 3] and shown.tolist() == [[0, 1, 2], [1, 3, 2]]


def test_bad_decimation_arguments_are_one_line_value_errors():
    positions, faces = np.zeros((3, 3)), np.array([[0, 1, 2]])
    for kwargs, fragment in (({"max_vertices": 2}, "max_vertices"), ({"max_vertices": 70_000}, "uint16"),
                             ({"faces": np.zeros((0, 3), int)}, "faces"), ({"faces": np.array([[0, 1, 3]])}, "0 to 2")):
        with pytest.raises(ValueError, match=fragment):
            report.decimate(kwargs.get("positions", positions), kwargs.get("faces", faces),
                            kwargs.get("max_vertices", 10))


def test_without_chromium_the_reason_names_it(monkeypatch):
    monkeypatch.setattr(devtools.shutil, "which", lambda name: None)
    assert "no Chromium on PATH" in devtools.missing() and "chromium" in devtools.missing()


def test_the_frames_shown_are_an_even_stride_within_the_limit():
    assert report.display_frames(16, 200).tolist() == list(range(16))
    for frames in (1000, 1001, 18_000):
        shown = report.display_frames(frames, 200)
        assert shown[0] == 0 and len(shown) <= 200 and len(np.unique(np.diff(shown))) == 1
        assert shown[-1] + np.diff(shown)[0] >= frames  # the stride reaches the end
    assert list(report.frame_runs(np.array([0, 1, 2, 3, 4, 9, 10]), 2)) == [(0, 2), (2, 4), (4, 5), (9, 11)]
    with pytest.raises(ValueError, match="at least one frame"):
        report.display_frames(0)


class RecordingSource(AnimationSource):
    """An in-memory source that records every read_frames call (vertex range, frame range)."""

    def __init__(self, vertices, faces):
        super().__init__(Animation(vertices=vertices, faces=faces, source="recorded"))
        self.reads = []

    def read_frames(self, start, stop, first, last):
        self.reads.append((start, stop, first, last))
        return super().read_frames(start, stop, first, last)


def test_the_sample_is_read_out_of_core_from_the_shown_vertices_and_frames(monkeypatch):
    vertices, faces = sample_animation(40)
    source = RecordingSource(vertices, faces)
    monkeypatch.setattr(report, "READ_VALUES", 3 * 1500)  # reads of at most 1500 vertex-frames
    sample = report.DisplaySample.from_source(source, max_vertices=800, max_frames=12)
    assert sample.frames.tolist() == list(range(0, 40, 4)) and sample.clustered
    assert source.reads[0] == (0, source.n_vertices, 0, 1)  # frame 0, to decimate
    sampled = source.reads[1:]
    assert len(sampled) > 10 and all((stop - start) * (last - first) <= 1500 for start, stop, first, last in sampled)
    assert all(first in sample.frames and last - first == 1 for _, _, first, last in sampled)  # stride 4: single frames
    assert np.array_equal(sample.original, vertices[sample.frames][:, sample.representatives])
    # The decoded sample, from a decoder of every vertex, a frame run at a time.
    asked = []
    decoded = vertices + 0.01

    def frames(a, b):
        asked.append((a, b))
        return decoded[a:b]

    sample.add_decoded(1.0, frames)
    assert asked == [(f, f + 1) for f in sample.frames.tolist()]
    assert np.array_equal(sample.decoded[0][1], decoded[sample.frames][:, sample.representatives])


# --- The embedding, decoded as the page decodes it ----------------------------------------------


def _inflate(text: str) -> np.ndarray:
    return np.frombuffer(zlib.decompress(base64.b64decode(text)), np.uint8)


def _words(text: str, frames: int, vertices: int) -> np.ndarray:
    """The page's positionWords: byte planes joined, prefix sums over vertices then frames mod 2**16."""
    planes = _inflate(text).astype(np.uint32)
    half = len(planes) // 2
    residuals = (planes[:half] | (planes[half:] << 8)).reshape(frames, vertices, 3)
    return np.cumsum(np.cumsum(residuals, axis=1), axis=0) % (1 << 16)


def _synthetic_sample(rng) -> report.DisplaySample:
    """A smooth animation seen twice: an input with noise and a decoded one without (its own
    positions code smaller than its offsets), and a decoded one of tiny noise (offsets smaller)."""
    vertices, faces = sample_animation(40)
    source = AnimationSource(Animation(vertices=vertices + rng.normal(scale=0.05, size=vertices.shape).astype(
        np.float32), faces=faces, source="noisy"))
    sample = report.DisplaySample.from_source(source, max_vertices=1000)
    smooth = vertices.astype(np.float32)
    sample.add_decoded(2.0, lambda a, b: smooth[a:b])
    slightly = source.animation.vertices + rng.normal(scale=1e-4, size=vertices.shape).astype(np.float32)
    sample.add_decoded(0.1, lambda a, b: slightly[a:b])
    return sample


def test_the_embedded_data_decodes_to_the_sample_within_the_quantization():
    sample = _synthetic_sample(np.random.default_rng(3))
    points = [{"kg": 2.0, "bpvf": 1.0, "max_error": 0.1}, {"kg": 0.1, "bpvf": 3.0, "max_error": 0.001}]
    data = report.player_data(sample, points)
    frames, vertices = len(sample.frames), len(sample.representatives)
    assert (data["frames"], data["vertices"]) == (sample.frames.tolist(), vertices)
    origin, step = np.array(data["origin"]), np.array(data["step"])
    original = _words(data["original"], frames, vertices)
    rounding = np.abs(origin + original * step - sample.original).max(axis=(0, 1))
    assert np.all(rounding <= step / 2 * (1 + 1e-6)) and np.all(rounding > 0.9 * step / 2)  # that step, no finer
    faces = _inflate(data["faces"]).view("<u2").reshape(-1, 3)
    assert np.array_equal(faces, sample.faces)
    errors = report.vertex_errors(sample)
    assert data["scale_top"] == pytest.approx(report.SCALE_RMS_MULTIPLE * np.sqrt((errors[0] ** 2).mean()))
    assert data["scale_point"] == 0 and data["largest_shown"] == pytest.approx(max(e.max() for e in errors))
    assert [p["coding"] for p in data["points"]] == ["positions", "offsets"]  # both decoders exercised
    for point, (_, decoded), error in zip(data["points"], sample.decoded, errors):
        words = _words(point["positions"], frames, vertices)
        if point["coding"] == "offsets":
            words = (words + original) % (1 << 16)
        assert np.all(np.abs(origin + words * step - decoded) <= step / 2 * (1 + 1e-6) + 1e-7)
        colours = _inflate(point["colours"]).reshape(frames, vertices)
        expected = np.minimum(report.PALETTE_SIZE - 1, np.floor(error / data["scale_top"] * report.PALETTE_SIZE))
        assert np.array_equal(colours, expected) and colours.max() < len(data["palette"])
    assert data["points"][0]["shown_max"] == pytest.approx(errors[0].max(axis=1), rel=1e-3)


# --- The page ------------------------------------------------------------------------------------


def test_evaluate_writes_a_self_contained_report(evaluated):
    results, out = evaluated
    page = (out / "report.html").read_text()
    assert results["report"] == str(out / "report.html")
    assert not re.search(r"https?://", page, re.IGNORECASE)  # nothing fetched from a network
    assert all(link.startswith("data:") for link in re.findall(r'(?:src|href)\s*=\s*"([^"]*)"', page))
    assert page.count('src="data:image/png;base64,') == len(results["pictures"]) > 0
    for point in results["points"]:
        assert f"<td>{point['setting']}</td>" in page and f"{point['bytes']:,}" in page
    assert ("<th>STED</th>" in page) == any("sted" in p for p in results["points"])
    data = re.search(r'<script type="application/json" id="player-data">(.*?)</script>', page, re.S).group(1)
    assert '"label":"KG 1"' in data and '"label":"KG 0.3"' in data


def test_a_report_without_a_coddyac_point_says_there_is_no_player(tmp_path):
    results = {"input": {"path": "x.npz", "frames": 2, "vertices": 3, "triangles": 1},
               "points": [{"method": "zstd", "setting": None, "bpvf": 40.0, "bytes": 30, "kg": 0.0}]}
    page = report.write_report(results, tmp_path, None).read_text()
    assert '<script type="application/json" id="player-data">null</script>' in page and "<td>zstd</td>" in page


def test_a_mesh_with_nothing_to_draw_is_evaluated_and_says_why_it_has_no_player(sample, tmp_path,
                                                                              monkeypatch):
    def nothing(source):
        raise ValueError("no face left to show: every face has two corners in one display vertex")

    monkeypatch.setattr(report.DisplaySample, "from_source", staticmethod(nothing))
    results = evaluate(sample[0], kg=(1.0,), peers=(), out=tmp_path)
    assert results["skipped"] == {"player": "the report has no player: no face left to show: every face has two "
                                            "corners in one display vertex"}
    assert 'id="player-data">null</script>' in (tmp_path / "report.html").read_text()


def test_the_command_writes_the_report(sample, tmp_path):
    out = tmp_path / "ev"
    done = subprocess.run([str(COMMAND), "evaluate", str(sample[0]), "--kg", "1", "--peers", "", "--quiet",
                           "--out", str(out)], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    page = (out / "report.html").read_text()
    assert '"label":"KG 1"' in page and page.count("data:image/png;base64,") >= 3


# --- The player in headless Chromium ----------------------------------------------------------------

CANVAS = """(() => { const canvas = document.getElementById('player-canvas');
  canvas.scrollIntoView({block: 'center'}); const r = canvas.getBoundingClientRect();
  return {x: r.left + window.scrollX, y: r.top + window.scrollY, width: r.width, height: r.height}; })()"""
SLIDER = "document.getElementById('frame-slider').value"
#: Rows at the top of each view that its label covers, and the border's width.
LABEL_ROWS, BORDER = 40, 3


@pytest.fixture(scope="module")
def browser():
    reason = devtools.missing()
    if reason is not None:
        pytest.skip(reason)
    chromium = devtools.Browser()
    try:
        yield chromium
    finally:
        chromium.close()


@pytest.fixture(scope="module")
def player(browser, evaluated):
    _, out = evaluated
    browser.open((out / "report.html").as_uri(), "document.body && document.body.dataset.player")
    state = browser.evaluate("document.body.dataset.player")
    assert state == "ready", (state, browser.evaluate("document.getElementById('player-status').textContent"),
                              browser.console_problems())
    return browser


def _views(browser) -> tuple[np.ndarray, np.ndarray]:
    """The two viewports' pixels (input, decoded), without the border and the labels."""
    browser.next_frames()
    image = browser.screenshot(browser.evaluate(CANVAS)).astype(np.int16)
    half = image.shape[1] // 2
    return (image[LABEL_ROWS:-BORDER, BORDER:half - BORDER], image[LABEL_ROWS:-BORDER, half + BORDER:-BORDER])


def _drawn(view: np.ndarray) -> np.ndarray:
    """Pixels off the white background."""
    return view.min(axis=-1) < 235


def _changed(before: np.ndarray, after: np.ndarray) -> float:
    """The fraction of a view's pixels that differ."""
    return float((before != after).any(axis=-1).mean())


def _act(browser, element: str, value: str, event: str) -> None:
    browser.evaluate(f"(() => {{ const e = document.getElementById('{element}'); e.value = '{value}'; "
                     f"e.dispatchEvent(new Event('{event}', {{bubbles: true}})); }})()")


def _text(browser, element: str) -> str:
    return browser.evaluate(f"document.getElementById('{element}').textContent")


def test_the_player_draws_the_input_grey_and_the_decoded_in_error_colours(player):
    _act(player, "point-select", "0", "change")
    _act(player, "frame-slider", "0", "input")
    original, decoded = _views(player)
    for view in (original, decoded):
        assert _drawn(view).mean() > 0.02, "a viewport shows no mesh"
    spread = lambda view: np.ptp(view[_drawn(view)], axis=-1)  # noqa: E731
    assert np.median(spread(original)) < 8 < np.median(spread(decoded))  # grey beside coloured
    assert "KG 1" in _text(player, "decoded-label") and "0 to" in _text(player, "scale-note")


def test_the_slider_point_choice_play_and_drag_change_the_picture(player):
    _act(player, "point-select", "0", "change")
    _act(player, "frame-slider", "0", "input")
    first = _views(player)
    _act(player, "frame-slider", "7", "input")  # not 15: the sample is periodic, its frame 15 is frame 0
    later = _views(player)
    assert all(_changed(a, b) > 0.01 for a, b in zip(first, later))
    assert _text(player, "frame-label").startswith("frame 7 ")
    # Another point: the same input, another decoded mesh in other colours.
    _act(player, "point-select", "1", "change")
    other = _views(player)
    assert _changed(later[0], other[0]) == 0 and _changed(later[1], other[1]) > 0.01
    assert "KG 0.3" in _text(player, "decoded-label") and "KG 0.3 target" in _text(player, "point-label")
    # Play advances the slider; pause stops it.
    player.evaluate("document.getElementById('play-button').click()")
    player.wait_for(f"{SLIDER} !== '7'", timeout=10)
    player.evaluate("document.getElementById('play-button').click()")
    paused = player.evaluate(SLIDER)
    player.next_frames(12)  # more than a 20th of a second
    assert _text(player, "play-button") == "Play" and player.evaluate(SLIDER) == paused
    # A drag with the mouse turns both views.
    before = _views(player)
    box = player.evaluate(CANVAS)
    x, y = box["x"] + box["width"] / 4, box["y"] + box["height"] / 2 - player.evaluate("window.scrollY")
    for kind, dx in (("mousePressed", 0), ("mouseMoved", 60), ("mouseMoved", 120), ("mouseReleased", 120)):
        player.send("Input.dispatchMouseEvent", type=kind, x=x + dx, y=y, button="left",
                    buttons=0 if kind == "mouseReleased" else 1, clickCount=1)
    after = _views(player)
    assert all(_changed(a, b) > 0.01 for a, b in zip(before, after))
    assert player.console_problems() == []


def test_the_page_loaded_without_console_errors_or_warnings(player):
    assert player.console_problems() == []


#: A browser with WebGL 1 only, and one with no WebGL (run before the page's scripts).
WITHOUT = """const made = HTMLCanvasElement.prototype.getContext;
  HTMLCanvasElement.prototype.getContext = function (kind, ...rest) {
    return %s ? null : made.call(this, kind, ...rest); };"""


def test_the_player_falls_back_to_webgl1_and_says_when_there_is_no_webgl(evaluated):
    reason = devtools.missing()
    if reason is not None:
        pytest.skip(reason)
    _, out = evaluated
    with devtools.Browser() as chromium:
        def load(absent: str) -> str:
            script = chromium.before_scripts(WITHOUT % absent)
            chromium.open((out / "report.html").as_uri(), "document.body && document.body.dataset.player")
            chromium.send("Page.removeScriptToEvaluateOnNewDocument", identifier=script)
            return chromium.evaluate("document.body.dataset.player")

        assert load("kind === 'webgl2'") == "ready"
        assert all(_drawn(view).mean() > 0.02 for view in _views(chromium))
        assert load("kind.startsWith('webgl')") == "no-webgl" and "no WebGL" in _text(chromium, "player-status")
        assert chromium.console_problems() == []
