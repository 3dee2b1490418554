"""``coddyac view``: the archive and a viewer page served on 127.0.0.1, or written out as a static
folder, and the page itself in headless Chromium: it draws, plays, and holds the frames the
Python decoder gives."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request
from functools import partial
from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import numpy as np
import pytest

from coddyac_batch import open_archive
from coddyac_batch.errors import InputError
from coddyac_batch.view import site
from tests.evaluate import devtools

COMMAND = Path(sys.executable).parent / "coddyac"
FIXTURES = Path(__file__).resolve().parents[1] / "fixtures"
ARCHIVE = FIXTURES / "v8" / "segments.zarr"

pytestmark = pytest.mark.skipif(not (site.WEB / site.FZSTD).is_file(),
                                reason="web/node_modules is missing: `make install` runs npm ci in web/")


def _get(url: str) -> tuple[int, str, bytes]:
    try:
        with urllib.request.urlopen(url, timeout=30) as reply:
            return reply.status, reply.headers["Content-Type"], reply.read()
    except urllib.error.HTTPError as error:
        return error.code, "", b""


@pytest.fixture
def served():
    """``coddyac view ARCHIVE --no-browser`` running: its URL."""
    proc = subprocess.Popen([str(COMMAND), "view", str(ARCHIVE), "--no-browser"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        assert line.startswith("coddyac view: http://127.0.0.1:"), (line, proc.stderr.read() if proc.poll() else "")
        yield line.split()[2]
    finally:
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=30) == 0


def test_the_command_serves_the_page_the_decoder_and_the_archive(served):
    status, kind, page = _get(served)
    assert status == 200 and kind.startswith("text/html") and b"viewer.js" in page
    assert _get(served + "viewer.js")[1] == "text/javascript"
    assert _get(served + "coddyac-web/src/index.js")[0] == 200
    assert _get(served + site.DECODER_PREFIX + "/" + site.FZSTD)[0] == 200
    assert _get(served + "archive/zarr.json")[2] == (ARCHIVE / "zarr.json").read_bytes()
    info = json.loads(_get(served + "info.json")[2])
    assert info["vertices"] == 73 and info["frames"] == 40 and info["bytes"] > 0 and 0 < info["kg"] <= 1
    for outside in ("archive/../../v7/cells.zarr/zarr.json", "archive/%2e%2e/zarr.json", "nothing.js"):
        assert _get(served + outside)[0] == 404


def test_export_writes_a_static_site_and_refuses_to_overwrite(tmp_path):
    out = tmp_path / "site"
    done = subprocess.run([str(COMMAND), "view", str(ARCHIVE), "--export", str(out)], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert (out / "index.html").is_file() and (out / "info.json").is_file()
    assert (out / "archive" / "zarr.json").read_bytes() == (ARCHIVE / "zarr.json").read_bytes()
    assert (out / site.DECODER_PREFIX / "src" / "index.js").is_file()
    again = subprocess.run([str(COMMAND), "view", str(ARCHIVE), "--export", str(out)], capture_output=True, text=True)
    assert again.returncode == 2 and len(again.stderr.strip().splitlines()) == 1 and "exists" in again.stderr


def test_a_path_that_is_no_archive_is_one_line_and_writes_nothing(tmp_path):
    out = tmp_path / "site"
    done = subprocess.run([str(COMMAND), "view", str(tmp_path), "--export", str(out)], capture_output=True, text=True)
    assert done.returncode == 2 and done.stderr.strip().count("\n") == 0 and "no such archive" in done.stderr
    assert not out.exists() and not list(tmp_path.glob(".site*"))


def test_without_the_javascript_decoder_the_error_says_how_to_get_it(tmp_path):
    with pytest.raises(InputError, match="make install"):
        site.site_files(tmp_path)


@pytest.fixture(scope="module")
def page(tmp_path_factory):
    """The exported site of a segmented archive, served by a plain static server, open in
    headless Chromium once its first frame is drawn."""
    if devtools.missing():
        pytest.skip(devtools.missing())
    out = site.export_site(ARCHIVE, tmp_path_factory.mktemp("view") / "site")
    httpd = ThreadingHTTPServer(("127.0.0.1", 0), partial(_QuietHandler, directory=str(out)))
    threading.Thread(target=httpd.serve_forever, daemon=True).start()
    try:
        with devtools.Browser() as browser:
            browser.open(f"http://127.0.0.1:{httpd.server_address[1]}/",
                         "window.coddyacViewer && (window.coddyacViewer.ready || window.coddyacViewer.error)")
            yield browser
    finally:
        httpd.shutdown()


class _QuietHandler(SimpleHTTPRequestHandler):
    def log_message(self, *args):
        pass


def test_the_page_draws_and_plays_without_console_problems(page):
    assert page.evaluate("window.coddyacViewer.error") is None
    picture = page.screenshot({"x": 0, "y": 60, "width": 1280, "height": 700})
    assert (picture.min(axis=2) < 200).mean() > 0.01, "the canvas is blank"
    first = page.evaluate("window.coddyacViewer.shown")
    time.sleep(0.5)
    page.next_frames(3)
    assert page.evaluate("window.coddyacViewer.shown") != first, "the frame counter does not advance"
    assert "frame" in page.evaluate("document.getElementById('counter').textContent")
    assert "bpvf" in page.evaluate("document.getElementById('facts').textContent")
    assert page.console_problems() == []


@pytest.mark.parametrize("frame", [0, 17, 39])
def test_the_page_holds_the_frames_python_decodes(page, frame):
    positions = np.asarray(page.evaluate(f"window.coddyacViewer.positions({frame})", await_promise=True),
                           dtype=np.float32)
    expected = open_archive(ARCHIVE).frame(frame)
    assert np.array_equal(positions.reshape(expected.shape), expected)
