"""The viewer's site: which file each URL path serves, served (:func:`serve`) or written out
(:func:`export_site`)."""

from __future__ import annotations

import contextlib
import functools
import http.server
import json
import os
import shutil
import sys
import webbrowser
from pathlib import Path

from coddyac_batch.errors import InputError, OutputExistsError

HERE = Path(__file__).resolve().parent
#: The JavaScript decoder's package, beside the Python package in the repository (``make
#: install`` runs its ``npm ci``).
WEB = HERE.parents[1] / "web"
#: Where the page finds the decoder and fzstd (viewer.html's import map; the decoder's worker
#: finds fzstd at ../node_modules/fzstd/ from its src/).
DECODER_PREFIX = "coddyac-web"
FZSTD = "node_modules/fzstd/esm/index.mjs"
#: Where the page finds the archive.
ARCHIVE_PREFIX = "archive"

_TYPES = {".html": "text/html; charset=utf-8", ".js": "text/javascript", ".mjs": "text/javascript",
          ".json": "application/json"}


def site_files(web: Path = WEB) -> dict[str, Path]:
    """URL path -> file of everything but the archive and info.json; an InputError naming what
    is missing when the decoder or fzstd is not there."""
    source, fzstd = web / "src", web / FZSTD
    if not (source / "index.js").is_file() or not fzstd.is_file():
        raise InputError(f"coddyac view needs the JavaScript decoder {source} and its npm package fzstd "
                         f"({fzstd}): run `make install` (it runs `npm ci` in {web})")
    files = {"index.html": HERE / "viewer.html", "viewer.js": HERE / "viewer.js",
             f"{DECODER_PREFIX}/{FZSTD}": fzstd}
    for path in sorted(source.glob("*.js")):
        files[f"{DECODER_PREFIX}/src/{path.name}"] = path
    return files


def archive_info(archive: Path) -> dict:
    """What the page shows of the archive: its name, size, rate and error (``info.json``)."""
    from coddyac_batch.api import inspect_archive

    info = inspect_archive(archive)
    return {"name": archive.name, "vertices": info["vertices"], "frames": info["frames"],
            "bytes": info["total_bits"] // 8, "bpvf": info["bpvf"], "kg": info["kg"],
            "max_error": info["max_error"], "format_version": info["format_version"],
            "vertex_order": info["vertex_order"]}


def _local_archive(archive) -> Path:
    text = os.fspath(archive)
    if "://" in text:
        raise InputError(f"{text}: coddyac view serves a local archive (copy it here first)")
    path = Path(text)
    if not (path / "zarr.json").is_file():
        raise InputError(f"{path}: no such archive (no zarr.json)")
    return path.resolve()


def export_site(archive, out, overwrite: bool = False) -> Path:
    """Write the viewer, the decoder and a copy of ``archive`` into the folder ``out`` (built
    beside it, then renamed into place: never a half-written site); returns ``out``."""
    archive, out = _local_archive(archive), Path(out)
    files = site_files()
    info = archive_info(archive)
    if out.exists() and not overwrite:
        raise OutputExistsError(f"{out}: output exists (give --overwrite to replace it)")
    staging = out.with_name(f".{out.name}.partial")
    shutil.rmtree(staging, ignore_errors=True)
    try:
        for name, source in files.items():
            target = staging / name
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(source, target)
        shutil.copytree(archive, staging / ARCHIVE_PREFIX)
        (staging / "info.json").write_text(json.dumps(info))
        if out.exists():
            shutil.rmtree(out)
        staging.rename(out)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return out


class _Handler(http.server.SimpleHTTPRequestHandler):
    """GET of the site's files, the archive's files under archive/, and info.json; nothing else."""

    def __init__(self, *args, files: dict, archive: Path, info: bytes, **kwargs):
        self.files, self.archive, self.info = files, archive, info
        super().__init__(*args, directory=str(archive), **kwargs)

    def do_GET(self):  # noqa: N802 - the standard library's name
        path = self.path.split("?", 1)[0].lstrip("/") or "index.html"
        if path == "info.json":
            return self._send(self.info, ".json")
        if path in self.files:
            return self._send(self.files[path].read_bytes(), self.files[path].suffix)
        if path.startswith(f"{ARCHIVE_PREFIX}/"):
            target = (self.archive / path[len(ARCHIVE_PREFIX) + 1:]).resolve()
            if target.is_file() and target.is_relative_to(self.archive):
                return self._send(target.read_bytes(), target.suffix)
        self.send_error(404)

    def do_HEAD(self):  # noqa: N802
        self.send_error(405)

    def _send(self, body: bytes, suffix: str) -> None:
        self.send_response(200)
        self.send_header("Content-Type", _TYPES.get(suffix, "application/octet-stream"))
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.end_headers()
        self.wfile.write(body)

    def log_message(self, *args) -> None:  # one line a request would drown the URL
        pass


def server(archive, port: int = 0) -> http.server.ThreadingHTTPServer:
    """The viewer's HTTP server on 127.0.0.1:``port`` (0: any free port), not yet serving."""
    archive = _local_archive(archive)
    handler = functools.partial(_Handler, files=site_files(), archive=archive,
                                info=json.dumps(archive_info(archive)).encode())
    return http.server.ThreadingHTTPServer(("127.0.0.1", port), handler)


def serve(archive, port: int = 0, open_browser: bool = True, stream=None) -> None:
    """Serve the viewer of ``archive`` until interrupted, printing its URL (and opening it in
    the default browser unless ``open_browser`` is false)."""
    stream = stream or sys.stdout
    with server(archive, port) as httpd:
        url = f"http://127.0.0.1:{httpd.server_address[1]}/"
        print(f"coddyac view: {url} (Ctrl-C stops)", file=stream, flush=True)
        if open_browser:
            webbrowser.open(url)
        with contextlib.suppress(KeyboardInterrupt):  # Ctrl-C is how a viewer is stopped
            httpd.serve_forever()
