"""Two compress jobs on one output: the one holding the work directory's lock goes on, the other
stops at once (exit 2, one line naming the holder), and the surviving archive is a clean run's.

The jobs are real ``coddyac compress`` processes. The first is paused (SIGSTOP) once it holds
the lock, so the second runs from start to end while the first is mid-job: they truly overlap.
"""

import contextlib
import json
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from coddyac_batch.errors import OutputBusyError
from coddyac_batch.testing.compare import archive_bytes
from pipelines.compress import compress
from pipelines.resume import LOCK_NAME, job_lock, work_directory

#: The settings of the clean run (conftest.sample_run) on the command line.
ARGS = ("--target-kg", "1", "--read-vertices", "300", "--patch-vertices", "700", "--quiet")
COMMAND = str(Path(sys.executable).parent / "coddyac")
TIMEOUT = 120


def start(*args) -> subprocess.Popen:
    return subprocess.Popen([COMMAND, *map(str, args)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def run(*args) -> subprocess.CompletedProcess:
    return subprocess.run([COMMAND, *map(str, args)], capture_output=True, text=True, timeout=TIMEOUT)


def wait_until(condition, job: subprocess.Popen, what: str) -> None:
    deadline = time.monotonic() + TIMEOUT
    while not condition():
        if job.poll() is not None:
            pytest.fail(f"the job ended before {what}: {job.stderr.read()}")
        if time.monotonic() > deadline:
            pytest.fail(f"timed out waiting until {what}")
        time.sleep(0.005)


def holds_lock(output: Path, job: subprocess.Popen) -> bool:
    try:
        return json.loads((work_directory(output) / LOCK_NAME).read_text())["pid"] == job.pid
    except (OSError, ValueError, KeyError):
        return False


@contextlib.contextmanager
def paused(job: subprocess.Popen):
    job.send_signal(signal.SIGSTOP)
    try:
        yield
    finally:
        job.send_signal(signal.SIGCONT)


@contextlib.contextmanager
def reaped(job: subprocess.Popen):
    """Kill ``job`` if the block fails before it ended (no stray process after a failed test)."""
    try:
        yield job
    finally:
        if job.poll() is None:
            job.kill()
        job.wait(TIMEOUT)


def assert_refused_by(refused: subprocess.CompletedProcess, holder: subprocess.Popen) -> None:
    assert refused.returncode == 2, refused.stderr
    lines = refused.stderr.strip().splitlines()
    assert len(lines) == 1, refused.stderr
    assert "another compress is writing this output" in lines[0]
    assert f"pid {holder.pid} on {socket.gethostname()}" in lines[0] and "rerun" in lines[0]


def test_a_second_compress_of_the_same_output_stops_with_exit_2(sample_run, tmp_path):
    npz, clean = sample_run.npz, sample_run.archive
    out = tmp_path / "out.zarr"
    with reaped(start("compress", npz, out, *ARGS)) as first:
        wait_until(lambda: holds_lock(out, first), first, "it took the lock")
        with paused(first):
            second = run("compress", npz, out, *ARGS, "--overwrite")
        assert_refused_by(second, first)
        assert first.wait(TIMEOUT) == 0, first.stderr.read()
    assert archive_bytes(out) == archive_bytes(clean)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.zarr"]


def test_a_killed_run_resumes_and_a_concurrent_run_leaves_it_alone(sample_run, tmp_path):
    npz, clean = sample_run.npz, sample_run.archive
    out = tmp_path / "out.zarr"
    workdir = work_directory(out)
    with reaped(start("compress", npz, out, *ARGS)) as killed:
        wait_until(lambda: holds_lock(out, killed), killed, "it took the lock")
        killed.send_signal(signal.SIGKILL)
    assert workdir.is_dir() and not out.exists()
    with reaped(start("compress", npz, out, *ARGS)) as resumed:
        # Paused once its archive is being built, which a job of other settings would delete.
        wait_until(lambda: holds_lock(out, resumed) and any(workdir.glob("archive-*.zarr")), resumed,
                   "it took the lock and began its archive")
        with paused(resumed):
            building = sorted(workdir.glob("archive-*.zarr"))
            other = run("compress", npz, out, *ARGS, "--target-kg", "2")
            assert sorted(workdir.glob("archive-*.zarr")) == building
        assert_refused_by(other, resumed)
        assert resumed.wait(TIMEOUT) == 0, resumed.stderr.read()
    assert archive_bytes(out) == archive_bytes(clean)
    assert not workdir.exists()


def test_the_lock_is_held_for_the_job_and_released_after(sample_run, tmp_path):
    npz, clean = sample_run.npz, sample_run.archive
    out = tmp_path / "out.zarr"
    with job_lock(work_directory(out), out), \
            pytest.raises(OutputBusyError, match=r"another compress is writing this output \(pid \d+"):
        compress(npz, out, sample_run.settings)
    assert not work_directory(out).exists(), "a job that kept nothing leaves nothing"
    compress(npz, out, sample_run.settings)
    assert archive_bytes(out) == archive_bytes(clean)
