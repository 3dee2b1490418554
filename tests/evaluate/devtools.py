"""Headless Chromium driven over the Chrome DevTools Protocol (with websocket-client), to look at a
page as a person would: open it, act in it through its own elements, screenshot a region, and
keep everything its console said.

:func:`missing` says what is missing for it (the browser, the package), so that a test can skip
with that reason; :class:`Browser` is a context manager that always ends the browser it started.
"""

from __future__ import annotations

import base64
import io
import json
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

#: Names the browser goes by on PATH, Debian's first.
EXECUTABLES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")
#: --no-sandbox: Chromium refuses to run as root with its sandbox (containers, CI);
#: --use-angle=swiftshader and --enable-unsafe-swiftshader: WebGL on the CPU (SwiftShader), there
#: being no GPU in headless runs. Chromium 150 draws WebGL without them too, but then logs
#: "Automatic fallback to software WebGL has been deprecated" (without the first) and "GPU stall
#: due to ReadPixels" (without the second) as warnings, which would hide the page's own.
FLAGS = ("--headless=new", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
         "--no-first-run", "--no-default-browser-check", "--disable-extensions", "--disable-sync",
         "--disable-background-networking", "--mute-audio", "--hide-scrollbars", "--remote-debugging-port=0")
#: The page's viewport (CSS pixels, one device pixel each).
VIEWPORT = (1280, 1000)
STARTUP_SECONDS = 60.0


def executable() -> str | None:
    """The browser's path, or None."""
    return next((path for path in map(shutil.which, EXECUTABLES) if path), None)


def missing() -> str | None:
    """Why a page cannot be looked at here (a one-line reason naming what is missing), or None."""
    try:
        import websocket  # noqa: F401
    except ImportError:
        return "the websocket-client package is missing (pip install -e '.[test]')"
    if executable() is None:
        return (f"no Chromium on PATH (looked for {', '.join(EXECUTABLES)}; `make test` installs Debian's "
                "chromium with apt-get when run as root)")
    return None


class Browser:
    """One headless Chromium and one page in it, driven over the DevTools protocol.

    ``events`` holds every event the page sent (Runtime.consoleAPICalled, Runtime.exceptionThrown,
    Log.entryAdded, ...) in arrival order; :meth:`console_problems` picks the errors and warnings
    from them.
    """

    def __init__(self):
        import websocket
        self._profile = tempfile.TemporaryDirectory(prefix="coddyac-chromium-")
        self._process = subprocess.Popen(
            [executable(), *FLAGS, f"--user-data-dir={self._profile.name}", "about:blank"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        self._ids, self.events, self._session = 0, [], None
        try:
            port, path = self._devtools_address()
            self._socket = websocket.create_connection(f"ws://127.0.0.1:{port}{path}", timeout=60,
                                                       suppress_origin=True)
            target = self.send("Target.createTarget", url="about:blank")["targetId"]
            self._session = self.send("Target.attachToTarget", targetId=target, flatten=True)["sessionId"]
            for domain in ("Page", "Runtime", "Log"):
                self.send(f"{domain}.enable")
            self.send("Emulation.setDeviceMetricsOverride", width=VIEWPORT[0], height=VIEWPORT[1],
                      deviceScaleFactor=1, mobile=False)
        except BaseException:
            self.close()
            raise

    def _devtools_address(self) -> tuple[str, str]:
        """The port and browser path Chromium writes into its profile's DevToolsActivePort."""
        announced = Path(self._profile.name) / "DevToolsActivePort"
        deadline = time.monotonic() + STARTUP_SECONDS
        while time.monotonic() < deadline:
            if self._process.poll() is not None:
                raise RuntimeError(f"chromium exited at start with status {self._process.returncode}")
            lines = announced.read_text().split() if announced.exists() else []
            if len(lines) == 2:
                return lines[0], lines[1]
            time.sleep(0.05)
        raise RuntimeError(f"chromium wrote no DevToolsActivePort within {STARTUP_SECONDS:g} s")

    def __enter__(self) -> Browser:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """End the browser (terminate, then kill) and remove its profile."""
        socket = getattr(self, "_socket", None)
        if socket is not None:
            socket.close()
            self._socket = None
        if self._process.poll() is None:
            self._process.terminate()
            try:
                self._process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self._process.kill()
                self._process.wait(timeout=10)
        self._profile.cleanup()

    def send(self, method: str, **params) -> dict:
        """Call ``method`` (on the page once attached) and return its result; the events that
        arrive meanwhile go to ``events``."""
        self._ids += 1
        message = {"id": self._ids, "method": method, "params": params}
        if self._session is not None:
            message["sessionId"] = self._session
        self._socket.send(json.dumps(message))
        while True:
            reply = json.loads(self._socket.recv())
            if reply.get("id") == self._ids:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply["result"]
            if "method" in reply:
                self.events.append(reply)

    def before_scripts(self, source: str) -> str:
        """Run ``source`` in every page opened from now on, before its own scripts; returns the
        identifier :meth:`send` ("Page.removeScriptToEvaluateOnNewDocument") takes."""
        return self.send("Page.addScriptToEvaluateOnNewDocument", source=source)["identifier"]

    def evaluate(self, expression: str, await_promise: bool = False):
        """The value of ``expression`` in the page (JSON-serializable); a thrown exception is a
        RuntimeError."""
        result = self.send("Runtime.evaluate", expression=expression, returnByValue=True, awaitPromise=await_promise)
        if "exceptionDetails" in result:
            raise RuntimeError(f"{expression!r} threw: {result['exceptionDetails']}")
        return result["result"].get("value")

    def open(self, url: str, ready: str, timeout: float = 60.0) -> None:
        """Navigate to ``url`` and wait until the expression ``ready`` is true in it."""
        self.send("Page.navigate", url=url)
        self.wait_for(ready, timeout)

    def wait_for(self, condition: str, timeout: float = 60.0) -> None:
        """Poll the expression ``condition`` until it is true (TimeoutError after ``timeout``)."""
        deadline = time.monotonic() + timeout
        while not self.evaluate(f"Boolean({condition})"):
            if time.monotonic() > deadline:
                raise TimeoutError(f"{condition} not true within {timeout:g} s")
            time.sleep(0.05)

    def next_frames(self, count: int = 2) -> None:
        """Wait until the page has painted ``count`` more frames."""
        self.evaluate(f"new Promise(done => {{ let left = {count:d}; const step = () => --left > 0 ? "
                      "requestAnimationFrame(step) : done(true); requestAnimationFrame(step); })",
                      await_promise=True)

    def screenshot(self, region: dict) -> np.ndarray:
        """The pixels (H, W, 3) uint8 of ``region`` (x, y, width, height in CSS pixels of the
        page's top left)."""
        from PIL import Image
        clip = {key: float(region[key]) for key in ("x", "y", "width", "height")}
        shot = self.send("Page.captureScreenshot", format="png", clip={**clip, "scale": 1})
        return np.asarray(Image.open(io.BytesIO(base64.b64decode(shot["data"]))).convert("RGB"))

    def console_problems(self) -> list[str]:
        """The errors and warnings the page raised: console.error / warn / assert calls,
        uncaught exceptions, and the browser's own log entries of those levels (WebGL,
        security, network, deprecation), each as one line."""
        self.evaluate("0")  # the events sent before its reply are now in
        problems = []
        for event in self.events:
            params = event.get("params", {})
            if event["method"] == "Runtime.consoleAPICalled" and params["type"] in ("error", "warning", "assert"):
                text = " ".join(str(a.get("value", a.get("description", ""))) for a in params["args"])
                problems.append(f"console.{params['type']}: {text}")
            elif event["method"] == "Runtime.exceptionThrown":
                details = params["exceptionDetails"]
                problems.append(f"exception: {details.get('exception', {}).get('description', details['text'])}")
            elif event["method"] == "Log.entryAdded" and params["entry"]["level"] in ("error", "warning"):
                entry = params["entry"]
                problems.append(f"log {entry['level']} ({entry['source']}): {entry['text']}")
        return problems
