"""Frame ranges of sources: ``read_frames`` of every input kind equals slicing ``read``, names the
global frame and vertex of a bad coordinate, and (point caches) reads only the window's bytes;
:class:`FrameWindow` is such a range as a source of its own."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
import zarr

from coddyac_batch.errors import InputError
from coddyac_batch.io import (
    Animation,
    AnimationSource,
    FrameWindow,
    frame_major,
    iter_blocks,
    open_source,
    write_mdd,
    write_npz,
    write_pc2,
    write_store,
)
from coddyac_batch.io.frame_major import read_frame_major
from coddyac_batch.io.source import validate_block
from tests.io._io_helpers import bits_equal, write_rest_mdd

F, V, CHUNK = 9, 41, 16
KINDS = ["memory", "pc2", "mdd", "mdd-rest", "store", "npz"]
#: Kinds that can hold a NaN (npz is validated whole when it is read).
NAN_KINDS = ["memory", "pc2", "mdd", "mdd-rest", "store"]
FRAME_RANGES = [(0, F), (0, 1), (F - 1, F), (4, 5), (2, 7), (1, F)]
VERTEX_RANGES = [(0, V), (5, 17), (V - 1, V), (CHUNK, 2 * CHUNK), (7, 7)]
#: Where the NaN of the bad inputs is: frame, vertex, axis.
BAD = (5, 23, 1)


def _animation() -> Animation:
    rng = np.random.default_rng(11)
    v = (rng.standard_normal((F, V, 3)) * 100).astype(np.float32)
    v[3, 2] = [-0.0, np.float32(1e-45), np.finfo(np.float32).max]
    faces = rng.integers(0, V, size=(30, 3))
    return Animation(v, faces, "<window>")


def _open_all(root, anim: Animation) -> dict:
    """One source of each kind holding ``anim`` (NaN and all), written under ``root``."""
    faces = anim.faces
    write_pc2(root / "a.pc2", anim.vertices)
    write_mdd(root / "a.mdd", anim.vertices)
    write_rest_mdd(root / "rest.mdd", anim.vertices)
    finite = anim.vertices.copy()
    finite[~np.isfinite(finite)] = 0.0
    write_store(root / "a.zarr", AnimationSource(Animation(finite, faces)), chunk_vertices=CHUNK)
    zarr.open_array(str(root / "a.zarr"), path="vertices", mode="r+")[...] = anim.vertices
    sources = {
        "memory": AnimationSource(anim),
        "pc2": open_source(root / "a.pc2", faces=faces),
        "mdd": open_source(root / "a.mdd", faces=faces),
        "mdd-rest": open_source(root / "rest.mdd", faces=faces),
        "store": open_source(root / "a.zarr"),
    }
    if np.isfinite(anim.vertices).all():
        write_npz(root / "a.npz", anim)
        sources["npz"] = open_source(root / "a.npz")
    return sources


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    anim = _animation()
    return anim, _open_all(tmp_path_factory.mktemp("good"), anim)


@pytest.fixture(scope="module")
def bad_inputs(tmp_path_factory):
    anim = _animation()
    f, v, c = BAD
    anim.vertices[f, v, c] = np.nan
    return _open_all(tmp_path_factory.mktemp("bad"), anim)


# ---------------------------------------------------------------------------------------------
# read_frames


@pytest.mark.parametrize("kind", KINDS)
def test_read_frames_equals_slicing_read(inputs, kind):
    anim, sources = inputs
    src = sources[kind]
    for a, b in VERTEX_RANGES:
        whole = src.read(a, b)
        bits_equal(anim.vertices[:, a:b], whole)
        for first, last in FRAME_RANGES:
            block = src.read_frames(a, b, first, last)
            assert block.flags.c_contiguous
            bits_equal(whole[first:last], block)


@pytest.mark.parametrize("kind", KINDS)
def test_read_frames_returns_a_new_array(inputs, kind):
    anim, sources = inputs
    block = sources[kind].read_frames(0, V, 2, 5)
    block[...] = 7.0
    bits_equal(anim.vertices[2:5], sources[kind].read_frames(0, V, 2, 5))


@pytest.mark.parametrize("kind", NAN_KINDS)
def test_nan_names_global_frame_and_vertex(bad_inputs, kind):
    src = bad_inputs[kind]
    expected = f"{src.source}: frame 5, vertex 23: coordinate is NaN (axis y)"
    for first, last in [(3, 7), (5, 6), (0, F)]:
        with pytest.raises(InputError) as info:
            src.read_frames(CHUNK, 2 * CHUNK, first, last)
        assert str(info.value) == expected
    with pytest.raises(InputError) as info:
        FrameWindow(src, 4, 8).read(20, 30)
    assert str(info.value) == expected


@pytest.mark.parametrize("kind", NAN_KINDS)
def test_frames_outside_the_range_are_not_validated(bad_inputs, kind):
    src = bad_inputs[kind]
    with pytest.raises(InputError):
        src.read(0, V)
    assert src.read_frames(0, V, 0, 5).shape == (5, V, 3)
    assert src.read_frames(0, V, 6, F).shape == (F - 6, V, 3)
    assert FrameWindow(src, 6, F).read(0, V).shape == (F - 6, V, 3)


@pytest.mark.parametrize("kind", ["memory", "pc2", "store"])
@pytest.mark.parametrize("first, last", [(3, 3), (4, 3), (0, F + 1), (-1, 2), (F, F + 1), ("a", 2)])
def test_out_of_range_frames(inputs, kind, first, last):
    src = inputs[1][kind]
    with pytest.raises(ValueError, match="frame range"):
        src.read_frames(0, V, first, last)
    with pytest.raises(ValueError, match="frame range"):
        FrameWindow(src, first, last)


@pytest.mark.parametrize("start, stop", [(-1, 3), (3, 2), (0, V + 1)])
def test_out_of_range_vertices(inputs, start, stop):
    src = inputs[1]["pc2"]
    with pytest.raises(ValueError, match="vertex range"):
        src.read_frames(start, stop, 0, 1)
    with pytest.raises(ValueError, match="vertex range"):
        FrameWindow(src, 0, 1).read(start, stop)


def test_validate_block_names_global_frame():
    block = np.zeros((3, 5, 3), np.float32)
    block[1, 2, 0] = -np.inf
    with pytest.raises(InputError) as info:
        validate_block(block, "x.pc2", 0, first_frame=10)
    assert str(info.value) == "x.pc2: frame 11, vertex 2: coordinate is infinite (-inf) (axis x)"
    with pytest.raises(InputError) as info:
        validate_block(block, "x.pc2", 1000, first_frame=10)
    assert str(info.value).startswith("x.pc2: frame 11, vertex 1002: ")
    with pytest.raises(InputError, match=r"^x\.pc2: frame 1, vertex 2:"):
        validate_block(block, "x.pc2", 0)


def test_store_read_error_names_the_frames(tmp_path):
    anim = _animation()
    write_store(tmp_path / "s.zarr", AnimationSource(anim), chunk_vertices=CHUNK)
    (tmp_path / "s.zarr" / "vertices" / "c" / "0" / "1" / "0").write_bytes(b"garbage")
    src = open_source(tmp_path / "s.zarr")
    with pytest.raises(InputError) as info:
        src.read_frames(10, 20, 2, 4)
    assert str(info.value).startswith(
        f"{src.source}: array 'vertices' cannot be read at vertices 10..19, frames 2..3: "
    )


# ---------------------------------------------------------------------------------------------
# point caches read only the window


class _Spy:
    """A file object recording every byte range read through ``readinto``."""

    def __init__(self, fh, log: list) -> None:
        self._fh, self._log = fh, log

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self._fh.close()

    def seek(self, offset: int) -> int:
        return self._fh.seek(offset)

    def readinto(self, buffer) -> int:
        at = self._fh.tell()
        n = self._fh.readinto(buffer)
        self._log.append((at, at + n))
        return n


def _merged(spans) -> list[tuple[int, int]]:
    out: list[tuple[int, int]] = []
    for a, b in sorted(spans):
        if out and a <= out[-1][1]:
            out[-1] = (out[-1][0], max(out[-1][1], b))
        else:
            out.append((a, b))
    return out


@pytest.mark.parametrize("kind, header", [("pc2", 32), ("mdd", 8 + 4 * F), ("mdd-rest", 8 + 4 * F + 12 * V)])
def test_window_reads_only_its_bytes(inputs, monkeypatch, kind, header):
    anim, sources = inputs
    log: list = []
    real = frame_major.open_input
    monkeypatch.setattr(frame_major, "open_input", lambda *a, **k: _Spy(real(*a, **k), log))
    start, stop, first, last = 5, 17, 2, 6
    window = FrameWindow(sources[kind], first, last)
    bits_equal(anim.vertices[first:last, start:stop], window.read(start, stop))
    frame = V * 12
    expected = [(header + f * frame + start * 12, header + f * frame + stop * 12)
                for f in range(first, last)]
    assert _merged(log) == expected


def test_read_frame_major_frames_of_a_file(tmp_path):
    # Every frame outside the window is NaN: any of it read would show in the block.
    v = np.full((F, V, 3), np.nan, np.float32)
    v[3:6] = np.arange(3 * V * 3, dtype=np.float32).reshape(3, V, 3)
    write_pc2(tmp_path / "g.pc2", v)
    path = str(tmp_path / "g.pc2")
    bits_equal(v[3:6, 4:9], read_frame_major(path, 32, F, V, "<f4", 4, 9, 3, 6))
    bits_equal(v[4:5], read_frame_major(path, 32, F, V, "<f4", 0, V, 4, 5))
    bits_equal(v, read_frame_major(path, 32, F, V, "<f4", 0, V))
    assert read_frame_major(path, 32, F, V, "<f4", 0, V, 3, 3).shape == (0, V, 3)


# ---------------------------------------------------------------------------------------------
# FrameWindow


@pytest.mark.parametrize("kind", KINDS)
def test_window_is_a_source_of_the_frames(inputs, kind):
    anim, sources = inputs
    src = sources[kind]
    for first, last in FRAME_RANGES:
        window = FrameWindow(src, first, last)
        assert (window.n_frames, window.n_vertices) == (last - first, V)
        assert window.faces is src.faces
        assert window.source == src.source
        assert window.chunk_vertices == src.chunk_vertices
        for a, b in VERTEX_RANGES:
            bits_equal(src.read(a, b)[first:last], window.read(a, b))
        got = np.concatenate([block for _, _, block in iter_blocks(window, 10)], axis=1)
        bits_equal(anim.vertices[first:last], got)


@pytest.mark.parametrize("kind", KINDS)
def test_window_pickles(inputs, kind):
    anim, sources = inputs
    window = pickle.loads(pickle.dumps(FrameWindow(sources[kind], 2, 7)))
    assert (window.first, window.last, window.n_frames) == (2, 7, 5)
    bits_equal(anim.vertices[2:7, 5:30], window.read(5, 30))


def test_windows_nest(inputs):
    anim, sources = inputs
    inner = FrameWindow(FrameWindow(sources["pc2"], 2, 8), 1, 4)
    assert inner.n_frames == 3
    bits_equal(anim.vertices[3:6], inner.read(0, V))
    bits_equal(anim.vertices[4:5, 1:3], inner.read_frames(1, 3, 1, 2))
    with pytest.raises(ValueError, match="frame range"):
        FrameWindow(sources["pc2"], 2, 8).read_frames(0, V, 0, 7)


def test_window_repr_and_type(inputs):
    src = inputs[1]["pc2"]
    text = repr(FrameWindow(src, 2, 7))
    assert text == f"FrameWindow({src!r}, first=2, last=7)"
    with pytest.raises(TypeError, match="VertexSource"):
        FrameWindow(np.zeros((F, V, 3)), 0, 1)
