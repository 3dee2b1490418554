"""The decoder's kernels compiled ahead of time (coddyac_batch/common/kernels.py, built by
tools/compile_kernels.py in `make install`): a call finds the compiled twin exactly where numba
would pick the same signature, the twins decode every golden archive to the same values as
numba, a decode imports no numba, and a stale module is never used."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numba
import numpy as np
import pytest

from coddyac_batch.common import kernels
from tools import compile_kernels

ROOT = Path(__file__).resolve().parents[1]
FIXTURES = ROOT / "tests" / "fixtures"
GOLDEN = sorted(p for p in FIXTURES.glob("v*/*.zarr") if int(p.parent.name[1:]) >= 7)


def _table() -> dict:
    if not kernels.TABLE_FILE.exists():
        pytest.fail(f"{kernels.TABLE_FILE} is missing: run `make install` (it compiles the kernels)")
    table = json.loads(kernels.TABLE_FILE.read_text())
    if table.get("unavailable"):
        pytest.skip(f"kernels not compiled ahead of time on this machine: {table['unavailable']}")
    if table["sources"] != kernels.sources_digest():
        pytest.fail("the compiled kernels are older than their sources: run `make install`")
    return table


def _values():
    base = np.arange(24, dtype=np.float64).reshape(4, 6)
    readonly = np.arange(5, dtype=np.uint8)
    readonly.setflags(write=False)
    unaligned = np.frombuffer(b"\0" + bytes(16), dtype=np.uint8)[1:].view(np.int64)
    return [
        np.zeros(3, np.uint8), np.zeros(3, np.int32), np.zeros((2, 3), np.int64),
        np.zeros((2, 3, 3), np.float32), base, base.T, base[:, ::2], base[::2], base[0],
        base[:, 0], np.zeros(0, np.int64), np.zeros((0, 3), np.int32), readonly,
        np.frombuffer(b"abc", dtype=np.uint8), unaligned, np.zeros(4, np.bool_),
        0, -5, 2**62, True, False, 1.5, np.int32(3), np.int64(-1), np.float32(0.5),
        np.uint8(7), np.bool_(True),
    ]


@pytest.mark.parametrize("value", _values(), ids=lambda v: f"{type(v).__name__}")
def test_argument_keys_are_numbas_types(value):
    """The key a call is matched by is the one the build derives from numba's own typeof."""
    assert kernels.argument_key(value) == _as_runtime_key(compile_kernels.argument_key(numba.typeof(value)))


def _as_runtime_key(key):
    return tuple(key) if isinstance(key, list) else key


def test_keys_tell_apart_what_numba_tells_apart():
    """Arrays numba compiles separately for (dtype, layout, writeability) never share a key."""
    values = _values()[:16]
    keys = {kernels.argument_key(v) for v in values}
    types = {numba.typeof(v) for v in values}
    assert len(keys) == len(types)


def test_a_stale_table_is_never_used(tmp_path, monkeypatch):
    table = _table()
    stale = tmp_path / "table.json"
    stale.write_text(json.dumps({**table, "sources": "0" * 64}))
    monkeypatch.setattr(kernels, "TABLE_FILE", stale)
    assert kernels._load_compiled() == {}


def test_the_environment_can_send_every_call_to_numba(monkeypatch):
    _table()
    monkeypatch.setenv(kernels.JIT_ONLY_VARIABLE, "1")
    assert kernels._load_compiled() == {}
    monkeypatch.setenv(kernels.JIT_ONLY_VARIABLE, "0")
    assert kernels._load_compiled()


def test_arguments_of_other_types_go_to_numba():
    """A strided array (no compiled signature takes one) is decoded by numba, to the same values."""
    _table()
    put = kernels.Kernel("coddyac_batch.pca._kernels", "put_trajectories")
    rng = np.random.default_rng(1)
    strided = rng.normal(size=(6, 4))[:, ::2]  # (3F, n): 2 frames of 2 vertices
    contiguous = np.ascontiguousarray(strided)
    mean = rng.normal(size=6)
    vertices = np.array([0, 2], dtype=np.int64)
    compiled_out, jit_out = np.zeros((2, 3, 3), np.float32), np.zeros((2, 3, 3), np.float32)
    assert put.compiled_for((contiguous, mean, vertices, compiled_out)) is not None
    assert put.compiled_for((strided, mean, vertices, jit_out)) is None
    put(contiguous, mean, vertices, compiled_out)
    put(strided, mean, vertices, jit_out)
    assert np.array_equal(compiled_out, jit_out)
    assert np.array_equal(compiled_out[:, vertices], (contiguous + mean[:, None]).reshape(2, 3, 2)
                          .transpose(0, 2, 1).astype(np.float32))


def test_every_decoder_kernel_is_compiled():
    """The kernels a triangle mesh's decode calls all have compiled twins (the polygon walk,
    which takes records, stays with numba)."""
    names = {(e["module"].rsplit(".", 1)[1], e["kernel"]) for e in _table()["kernels"]}
    for wanted in [("_kernels", "_decode_ints"), ("_kernels", "_decode_symbols"),
                   ("_edgebreaker_decode_kernels", "_eb_decode"), ("_kernels", "put_trajectories"),
                   ("_kernels", "_reconstruct"), ("_kernels", "multi_parallelogram_terms")]:
        assert wanted in names


_DECODE = """
import sys
import numpy as np
from pipelines.cli import main
try:
    main(["decompress", sys.argv[1], sys.argv[2], "--quiet", "--overwrite"] + sys.argv[3:])
except SystemExit as stop:
    assert not stop.code, stop.code
print("numba" in sys.modules)
"""


def _decode(archive: Path, out: Path, jit: bool, *args: str) -> tuple[dict, bool]:
    env = {k: v for k, v in os.environ.items() if k != kernels.JIT_ONLY_VARIABLE}
    if jit:
        env[kernels.JIT_ONLY_VARIABLE] = "1"
    done = subprocess.run([sys.executable, "-c", _DECODE, str(archive), str(out), *args], cwd=ROOT,
                          env=env, capture_output=True, text=True, check=True)
    with np.load(out) as decoded:
        return {k: decoded[k] for k in decoded.files}, done.stdout.strip().splitlines()[-1] == "True"


@pytest.mark.parametrize("archive", GOLDEN, ids=lambda p: f"{p.parent.name}-{p.stem}")
def test_compiled_kernels_decode_as_numba_does(archive, tmp_path):
    _table()
    compiled, numba_imported = _decode(archive, tmp_path / "compiled.npz", jit=False)
    jitted, _ = _decode(archive, tmp_path / "jit.npz", jit=True)
    assert compiled.keys() == jitted.keys()
    for key in compiled:
        assert np.array_equal(compiled[key], jitted[key]), key
    polygons = "face_sizes" in compiled
    assert numba_imported == polygons, "only the polygon walk may import numba"


def test_a_seek_imports_no_numba(tmp_path):
    _table()
    archive = FIXTURES / "v8" / "segments.zarr"
    frames, numba_imported = _decode(archive, tmp_path / "seek.npz", False, "--frames", "10:12")
    assert not numba_imported
    with np.load(FIXTURES / "v8" / "segments.expected.npz") as expected:
        assert np.array_equal(frames["vertices"], expected["vertices"][10:12])
