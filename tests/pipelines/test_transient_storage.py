"""A storage that fails is not a corrupt archive: transient failures are retried, lasting ones end
in StorageError (exit status 3), and bad bytes stay CorruptArchiveError.

Local failures are injected into zarr's LocalStore; S3 ones by a proxy on loopback in front of
the moto server, which answers 503 or resets the connection for the object a test names.
"""

import errno
import functools
import http.client
import json
import socket
import struct
import subprocess
import sys
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import fsspec
import numpy as np
import pytest
import s3fs
from moto.server import ThreadedMotoServer
from zarr.storage import LocalStore

from coddyac_batch.errors import CorruptArchiveError, FormatError, StorageError
from coddyac_batch.io import open_source, write_store
from coddyac_batch.storage import remote
from coddyac_batch.testing.compare import archive_bytes
from pipelines import cli
from pipelines.compress import compress
from pipelines.decompress import decompress

#: The second patch's first chunk (every archive here has four patches), and the streams.
PATCH_CHUNK, STREAMS_CHUNK = "patches/c/1/0", "streams/c/0"
EIO = functools.partial(OSError, errno.EIO, "Input/output error")
#: The clients retry requests themselves; without that, what a test injects reaches our retries.
NO_CLIENT_RETRIES = {"config_kwargs": {"retries": {"total_max_attempts": 1}}}


@pytest.fixture(autouse=True)
def quick_retries(monkeypatch):
    monkeypatch.setattr(remote, "STORAGE_RETRY_DELAYS", (0.01, 0.01, 0.01))


@pytest.fixture(scope="module")
def expected(sample_run, tmp_path_factory):
    """The vertices the sample's archive decodes to."""
    back = tmp_path_factory.mktemp("decoded") / "back.npz"
    decompress(sample_run.archive, back)
    return decoded(back)


def fail_local(monkeypatch, method: str, key: str, error, times: int | None = None) -> list:
    """Make ``LocalStore.<method>`` (get or set) raise ``error()`` for ``key`` of any store, the
    first ``times`` calls (every call when None); returns the list of injected failures."""
    real = getattr(LocalStore, method)
    failures = []

    async def failing(self, name, *args, **kwargs):
        path = (self.root / name).as_posix()  # a store may be rooted at an array
        if path.endswith(key) and (times is None or len(failures) < times):
            failures.append(path)
            raise error()
        return await real(self, name, *args, **kwargs)

    monkeypatch.setattr(LocalStore, method, failing)
    return failures


def fail_chunk_file(monkeypatch, key: str, error, times: int | None = None) -> list:
    """Make the reads of a local archive's chunk file ``key`` raise ``error()`` (the first
    ``times``, or every one): a local archive's chunks are read as files, not through the
    LocalStore (coddyac_batch.archive.local)."""
    from coddyac_batch.archive import local
    real, failures = local.chunk_file_bytes, []

    def failing(path):
        if path.as_posix().endswith(key) and (times is None or len(failures) < times):
            failures.append(path)
            raise error()
        return real(path)

    monkeypatch.setattr(local, "chunk_file_bytes", failing)
    return failures


def decoded(npz: Path) -> np.ndarray:
    with np.load(npz) as d:
        return d["vertices"]


def only_line(stderr: str) -> str:
    lines = stderr.strip().splitlines()
    assert len(lines) == 1, stderr
    return lines[0]


def test_a_local_read_error_that_passes_is_retried(sample_run, expected, tmp_path, monkeypatch):
    failures = fail_chunk_file(monkeypatch, PATCH_CHUNK, EIO, times=2)
    decompress(sample_run.archive, tmp_path / "back.npz")
    assert len(failures) == 2
    assert np.array_equal(decoded(tmp_path / "back.npz"), expected)


def test_a_lasting_local_read_error_ends_in_exit_3(sample_run, tmp_path, monkeypatch, capsys):
    archive = sample_run.archive
    failures = fail_chunk_file(monkeypatch, STREAMS_CHUNK, EIO)
    with pytest.raises(StorageError) as caught:
        decompress(archive, tmp_path / "back.npz")
    assert not isinstance(caught.value, FormatError)
    assert len(failures) == len(remote.STORAGE_RETRY_DELAYS) + 1
    assert cli.main(["inspect", str(archive)]) == cli.EXIT_STORAGE
    line = only_line(capsys.readouterr().err)
    assert f"{archive}: array 'streams': the storage failed 4 times" in line
    assert "Input/output error" in line and "corrupt" not in line


def test_permission_denied_is_a_storage_error_and_not_retried(sample_run, tmp_path, monkeypatch):
    denied = functools.partial(PermissionError, errno.EACCES, "Permission denied")
    failures = fail_chunk_file(monkeypatch, PATCH_CHUNK, denied)
    with pytest.raises(StorageError, match=r"patch 1: the storage refused \(PermissionError"):
        decompress(sample_run.archive, tmp_path / "back.npz")
    assert len(failures) == 1


def test_bad_bytes_stay_a_corrupt_archive(sample_run, tmp_path, capsys):
    copy = tmp_path / "copy.zarr"
    for name, data in archive_bytes(sample_run.archive).items():
        (copy / name).parent.mkdir(parents=True, exist_ok=True)
        (copy / name).write_bytes(data)
    chunk = copy / STREAMS_CHUNK
    data = bytearray(chunk.read_bytes())
    data[0] ^= 0xFF
    chunk.write_bytes(bytes(data))
    with pytest.raises(CorruptArchiveError, match="array 'streams' is corrupt"):
        decompress(copy, tmp_path / "back.npz")
    assert cli.main(["inspect", str(copy)]) == cli.EXIT_USAGE
    assert "corrupt" in only_line(capsys.readouterr().err)


@pytest.mark.parametrize("times", [2, None], ids=["passes", "lasts"])
def test_a_trajectory_store_read_error_is_not_an_invalid_store(sample_run, tmp_path, monkeypatch, times):
    with open_source(sample_run.npz) as source:
        write_store(tmp_path / "store.zarr", source, chunk_vertices=1000)
    failures = fail_local(monkeypatch, "get", "vertices/c/0/1/0", EIO, times=times)
    if times is None:
        with pytest.raises(StorageError, match=r"store.zarr: array 'vertices' at vertices \d+\.\.\d+: "
                                               r"the storage failed 4 times"):
            compress(tmp_path / "store.zarr", tmp_path / "out.zarr", sample_run.settings)
    else:
        compress(tmp_path / "store.zarr", tmp_path / "out.zarr", sample_run.settings)
        assert len(failures) == times
        monkeypatch.undo()
        compress(tmp_path / "store.zarr", tmp_path / "clean.zarr", sample_run.settings)
        assert archive_bytes(tmp_path / "out.zarr") == archive_bytes(tmp_path / "clean.zarr")


def test_a_local_write_error_that_passes_is_retried(sample_run, tmp_path, monkeypatch):
    failures = fail_local(monkeypatch, "set", PATCH_CHUNK, EIO, times=2)
    compress(sample_run.npz, tmp_path / "out.zarr", sample_run.settings)
    assert len(failures) == 2
    assert archive_bytes(tmp_path / "out.zarr") == archive_bytes(sample_run.archive)


#: What the proxy answers for a request it fails with "503" (a body as S3 writes one).
SERVICE_UNAVAILABLE = (b'<?xml version="1.0" encoding="UTF-8"?><Error><Code>ServiceUnavailable</Code>'
                       b"<Message>injected by the test proxy</Message></Error>")
#: Headers that describe one connection, not the message: never forwarded.
HOP_BY_HOP = {"connection", "keep-alive", "transfer-encoding", "content-length"}


class FaultyProxy(ThreadingHTTPServer):
    """An HTTP proxy on loopback in front of ``upstream`` (host, port) that fails the requests
    for a path containing the injected target: the first ``times`` of them (all when None),
    with a 503 answer or by resetting the connection."""

    daemon_threads = True

    def __init__(self, upstream: tuple[str, int]):
        super().__init__(("127.0.0.1", 0), ForwardingHandler)
        self.upstream = upstream
        self.guard = threading.Lock()
        self.inject(None, None)

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.server_address[1]}"

    def inject(self, target: str | None, fault: str | None, times: int | None = None) -> None:
        with self.guard:
            self.target, self.fault, self.times, self.failed = target, fault, times, 0

    def fault_for(self, path: str) -> str | None:
        """The fault to answer a request for ``path`` with, if any (counted)."""
        with self.guard:
            if self.target is None or self.target not in path:
                return None
            if self.times is not None and self.failed >= self.times:
                return None
            self.failed += 1
            return self.fault


class ForwardingHandler(BaseHTTPRequestHandler):
    protocol_version = "HTTP/1.1"  # keep-alive, as S3 clients expect

    def log_message(self, *args) -> None:
        pass

    def handle_request(self) -> None:
        body = self.rfile.read(int(self.headers.get("Content-Length") or 0))
        fault = self.server.fault_for(self.path)
        if fault == "reset":
            # Linger 0: closing the socket sends a reset, and no answer.
            self.request.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
            self.close_connection = True
        elif fault == "503":
            self.answer(503, [("Content-Type", "application/xml")], SERVICE_UNAVAILABLE)
        else:
            self.answer(*self.forward(body))

    do_GET = do_HEAD = do_PUT = do_POST = do_DELETE = handle_request

    def forward(self, body: bytes):
        upstream = http.client.HTTPConnection(*self.server.upstream, timeout=30)
        try:
            headers = {k: v for k, v in self.headers.items() if k.lower() not in HOP_BY_HOP}
            upstream.request(self.command, self.path, body=body or None, headers=headers)
            response = upstream.getresponse()
            data = response.read()
            length = response.getheader("Content-Length")  # a HEAD answer's says the object's size
            headers = [(k, v) for k, v in response.getheaders() if k.lower() not in HOP_BY_HOP]
            return response.status, headers, data, length
        finally:
            upstream.close()

    def answer(self, status: int, headers, data: bytes, length: str | None = None) -> None:
        self.send_response(status)
        for key, value in headers:
            self.send_header(key, value)
        self.send_header("Content-Length", length if self.command == "HEAD" and length else str(len(data)))
        self.end_headers()
        if self.command != "HEAD":
            self.wfile.write(data)


@pytest.fixture(scope="module")
def s3_archive(sample_run):
    """(the URL of the sample's archive on a moto server, options that reach it through a
    FaultyProxy, the proxy)."""
    server = ThreadedMotoServer(ip_address="127.0.0.1", port=0)
    server.start()
    upstream = server.get_host_and_port()
    direct = {"key": "testing", "secret": "testing", "endpoint_url": "http://{}:{:d}".format(*upstream)}
    fsspec.filesystem("s3", **direct).call_s3("create_bucket", Bucket="faulty")
    compress(sample_run.npz, "s3://faulty/a.zarr", sample_run.settings, storage_options=direct)
    proxy = FaultyProxy(upstream)
    threading.Thread(target=proxy.serve_forever, daemon=True).start()
    yield "s3://faulty/a.zarr", dict(direct, endpoint_url=proxy.url, **NO_CLIENT_RETRIES), proxy
    proxy.shutdown()
    server.stop()


@pytest.fixture
def faulty_s3(s3_archive, monkeypatch):
    """:func:`s3_archive`, its proxy failing nothing yet, s3fs retrying nothing itself."""
    monkeypatch.setattr(s3fs.S3FileSystem, "retries", 1)
    s3_archive[2].inject(None, None)
    return s3_archive


@pytest.mark.parametrize("fault", ["503", "reset"])
@pytest.mark.parametrize("command", ["inspect", "decompress"])
def test_an_s3_failure_that_passes_is_retried(faulty_s3, expected, tmp_path, fault, command):
    url, options, proxy = faulty_s3
    proxy.inject(f"a.zarr/{PATCH_CHUNK}", fault, times=2)
    if command == "inspect":
        assert cli.main(["inspect", url, "--json", *cli_options(options)]) == 0
    else:
        decompress(url, tmp_path / "back.npz", storage_options=options)
        assert np.array_equal(decoded(tmp_path / "back.npz"), expected)
    assert proxy.failed == 2


def test_lasting_s3_resets_are_a_storage_error(faulty_s3, tmp_path):
    url, options, proxy = faulty_s3
    proxy.inject(f"a.zarr/{PATCH_CHUNK}", "reset")
    with pytest.raises(StorageError, match=f"{url}: patch 1: the storage failed 4 times"):
        decompress(url, tmp_path / "back.npz", storage_options=options)
    assert proxy.failed >= 4  # aiohttp itself retries some requests on a fresh connection


def test_a_lasting_s3_failure_ends_in_one_line_and_exit_3(faulty_s3):
    """The command line as users run it (its real retry pauses: 3.5 s)."""
    url, options, proxy = faulty_s3
    proxy.inject(f"a.zarr/{STREAMS_CHUNK}", "503")
    command = Path(sys.executable).parent / "coddyac"
    done = subprocess.run([str(command), "inspect", url, *cli_options(options)],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 3, done.stderr
    line = only_line(done.stderr)
    assert line.startswith(f"coddyac: error: {url}: array 'streams': the storage failed 4 times")
    # The storage's own reason: the proxy's message (a GET) or its status (a HEAD has no body).
    assert ("injected by the test proxy" in line or "Service Unavailable" in line) and "corrupt" not in line.lower()
    assert proxy.failed >= 4  # every try, each of a HEAD and a GET when the HEAD passes


def cli_options(options: dict) -> list[str]:
    """``options`` as --storage-option arguments (values JSON, as the command line reads them)."""
    return [arg for key, value in options.items()
            for arg in ("--storage-option", f"{key}={value if isinstance(value, str) else json.dumps(value)}")]
