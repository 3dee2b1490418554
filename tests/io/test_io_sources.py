"""Vertex sources and sinks: every input kind read by arbitrary vertex ranges equals slicing
the whole array; every sink kind written block by block reads back through its source; sinks
never leave a complete-looking output when aborted; dispatch errors."""

from __future__ import annotations

import os

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from coddyac_batch.errors import InputError, OutputExistsError
from coddyac_batch.io import (
    Animation,
    AnimationSource,
    VertexSource,
    iter_blocks,
    open_sink,
    open_source,
    read_animation,
    write_frames,
    write_mdd,
    write_npz,
    write_pc2,
    write_store,
)
from coddyac_batch.io.dispatch import sink_kind
from coddyac_batch.io.sink import WriteBehind
from coddyac_batch.io.source import validate_block
from tests.io._io_helpers import messy_animation, write_rest_mdd

F, V = 4, 157
KINDS = ["pc2", "mdd", "mdd-rest", "store", "npz", "obj", "ply"]


def _animation() -> Animation:
    rng = np.random.default_rng(7)
    v = (rng.standard_normal((F, V, 3)) * 100).astype(np.float32)
    v[1, 3] = [-0.0, np.float32(1e-45), np.finfo(np.float32).max]
    faces = rng.integers(0, V, size=(60, 3))
    faces[0] = [5, 5, 9]
    return Animation(v, faces, "<sources>")


def _bits_equal(a, b):
    assert a.shape == b.shape and b.dtype == np.float32
    np.testing.assert_array_equal(np.asarray(a, np.float32).view(np.uint32), b.view(np.uint32))


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    """One input of every kind holding the same animation; opened sources by kind."""
    root = tmp_path_factory.mktemp("inputs")
    anim = _animation()
    write_frames(root / "mesh", Animation(anim.vertices[:1], anim.faces), "ply")
    mesh = root / "mesh" / "frame_00000.ply"
    write_pc2(root / "a.pc2", anim.vertices)
    write_mdd(root / "a.mdd", anim.vertices)
    write_rest_mdd(root / "rest.mdd", anim.vertices)
    write_npz(root / "a.npz", anim)
    write_frames(root / "obj", anim, "obj")
    write_frames(root / "ply", anim, "ply")
    write_store(root / "a.zarr", AnimationSource(anim), chunk_vertices=32)
    sources = {
        "pc2": open_source(root / "a.pc2", faces=mesh),
        "mdd": open_source(root / "a.mdd", faces=mesh),
        "mdd-rest": open_source(root / "rest.mdd", faces=mesh),
        "store": open_source(root / "a.zarr"),
        "npz": open_source(root / "a.npz"),
        "obj": open_source(root / "obj"),
        "ply": open_source(root / "ply"),
    }
    return anim, sources


@pytest.mark.parametrize("kind", KINDS)
def test_every_kind_holds_the_animation(inputs, kind):
    anim, sources = inputs
    src = sources[kind]
    assert isinstance(src, VertexSource)
    assert (src.n_frames, src.n_vertices, src.n_faces) == (F, V, 60)
    np.testing.assert_array_equal(src.faces, anim.faces)
    assert src.faces.dtype == np.int64
    assert src.chunk_vertices == (32 if kind == "store" else 8192)
    block = src.read(0, V)
    assert block.flags.c_contiguous
    _bits_equal(anim.vertices, block)
    assert repr(src).startswith(type(src).__name__)


@given(data=st.data())
def test_ranges_equal_slices(inputs, data):
    anim, sources = inputs
    kind = data.draw(st.sampled_from(KINDS), label="kind")
    start = data.draw(st.integers(0, V), label="start")
    stop = data.draw(st.integers(start, V), label="stop")
    block = sources[kind].read(start, stop)
    assert block.shape == (F, stop - start, 3) and block.flags.c_contiguous
    _bits_equal(anim.vertices[:, start:stop], block)


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("size", [1, 32, 50, V, 1000])
def test_iter_chunks_covers_everything(inputs, kind, size):
    anim, sources = inputs
    blocks = list(iter_blocks(sources[kind], size))
    assert [(a, b) for a, b, _ in blocks] == [(a, min(a + size, V)) for a in range(0, V, size)]
    _bits_equal(anim.vertices, np.concatenate([blk for _, _, blk in blocks], axis=1))


def test_iter_chunks_default_size_is_the_natural_one(inputs):
    _, sources = inputs
    assert [(a, b) for a, b, _ in iter_blocks(sources["store"])][:2] == [(0, 32), (32, 64)]
    with pytest.raises(ValueError, match="positive"):
        list(iter_blocks(sources["npz"], 0))


def test_blocks_are_owned_by_the_caller(inputs):
    anim, sources = inputs
    for kind in ("npz", "obj"):
        block = sources[kind].read(0, V)
        block[:] = 0
        _bits_equal(anim.vertices, sources[kind].read(0, V))


@pytest.mark.parametrize("bad", [(-1, 3), (3, 2), (0, V + 1), ("a", 3)])
def test_out_of_range_reads(inputs, bad):
    _, sources = inputs
    with pytest.raises(ValueError):
        sources["pc2"].read(*bad)


def test_validate_block_names_global_vertex():
    block = np.zeros((2, 5, 3), np.float32)
    block[1, 2, 0] = -np.inf
    with pytest.raises(InputError) as info:
        validate_block(block, "x.pc2", 1000)
    assert str(info.value) == "x.pc2: frame 1, vertex 1002: coordinate is infinite (-inf) (axis x)"
    with pytest.raises(InputError, match=r"^x\.pc2: frame 1, vertex 2:"):
        validate_block(block, "x.pc2", 0)
    big = np.zeros((1, 3, 3))
    big[0, 1, 2] = 1e300
    with pytest.raises(InputError, match=r"frame 0, vertex 8: coordinate overflows float32"):
        validate_block(big, "y", 7)
    assert validate_block(np.zeros((2, 0, 3)), "z", 4).shape == (2, 0, 3)


# ---------------------------------------------------------------------------------------------
# dispatch


def _error(call, path, *fragments) -> str:
    with pytest.raises(InputError) as info:
        call()
    msg = str(info.value)
    assert "\n" not in msg and msg.startswith(f"{os.fspath(path)}: "), msg
    for fragment in fragments:
        assert fragment in msg, msg
    return msg


def test_open_source_dispatch_errors(tmp_path, inputs):
    anim, _ = inputs
    _error(lambda: open_source(tmp_path / "nope.pc2"), tmp_path / "nope.pc2", "no such")
    (tmp_path / "a.abc").write_bytes(b"x")
    _error(lambda: open_source(tmp_path / "a.abc"), tmp_path / "a.abc", "unknown '.abc' file",
           ".pc2 or .mdd")
    (tmp_path / "m.obj").write_text("v 0 0 0\n")
    _error(lambda: open_source(tmp_path / "m.obj"), tmp_path / "m.obj", "single .obj mesh")
    write_npz(tmp_path / "a.npz", anim)
    _error(lambda: open_source(tmp_path / "a.npz", faces=tmp_path / "m.obj"),
           tmp_path / "a.npz", "carries its own faces", "--faces")
    write_store(tmp_path / "s.zarr", AnimationSource(anim))
    _error(lambda: open_source(tmp_path / "s.zarr", faces=anim.faces), tmp_path / "s.zarr",
           "trajectory store carries its own faces")
    write_frames(tmp_path / "fr", anim, "obj")
    _error(lambda: open_source(tmp_path / "fr", faces=anim.faces), tmp_path / "fr",
           "carries its own faces")
    (tmp_path / "empty").mkdir()
    _error(lambda: open_source(tmp_path / "empty"), tmp_path / "empty", "no .obj or .ply")


def test_read_animation_is_unchanged_for_point_caches(tmp_path):
    # read_animation keeps its in-memory kinds; point caches go through open_source.
    write_pc2(tmp_path / "a.pc2", np.zeros((1, 3, 3)))
    with pytest.raises(InputError, match="unknown"):
        read_animation(tmp_path / "a.pc2")


# ---------------------------------------------------------------------------------------------
# sinks


SINK_KINDS = ["a.pc2", "a.mdd", "a.npz", "a.zarr", "objdir", "plydir"]


def _write_blocks(sink, anim):
    if sink.axis == "frames":
        for a, b in [(2, 4), (0, 1), (1, 2)]:
            sink.write(a, b, anim.vertices[a:b])
    else:
        c = sink.chunk_vertices
        for a in reversed(range(0, V, c)):
            sink.write(a, min(V, a + c), anim.vertices[:, a : a + c])


@pytest.mark.parametrize("name", SINK_KINDS)
def test_sink_round_trip(tmp_path, name):
    anim = _animation()
    path = tmp_path / name
    fmt = "ply" if name == "plydir" else None
    with open_sink(path, F, V, anim.faces, fmt=fmt, chunk_vertices=40, source="src") as sink:
        assert sink.axis == ("vertices" if name.endswith(".zarr") else "frames")
        _write_blocks(sink, anim)
        assert not path.exists()
    assert sorted(os.listdir(tmp_path)) == [name]
    faces = anim.faces if name.endswith((".pc2", ".mdd")) else None
    src = open_source(path, faces=faces)
    _bits_equal(anim.vertices, src.read(0, V))
    np.testing.assert_array_equal(anim.faces, src.faces)
    if name.endswith(".zarr"):
        assert (src.chunk_vertices, src.stored_source) == (40, "src")
    if name == "plydir":
        assert sorted(os.listdir(path))[0] == "frame_00000.ply"


@pytest.mark.parametrize("name", SINK_KINDS)
def test_sink_abort_and_exceptions_leave_nothing(tmp_path, name):
    anim = _animation()
    path = tmp_path / name
    sink = open_sink(path, F, V, anim.faces, chunk_vertices=40)
    _write_blocks(sink, anim)
    sink.abort()
    sink.abort()  # idempotent
    assert os.listdir(tmp_path) == []
    with pytest.raises(ValueError, match="aborted"):
        sink.write(0, 1, anim.vertices[:1])
    with pytest.raises(RuntimeError), open_sink(path, F, V, anim.faces, chunk_vertices=40) as sink:
        _write_blocks(sink, anim)
        raise RuntimeError("decoder failed")
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize("name", ["a.pc2", "a.mdd"])
def test_point_cache_sinks_take_vertex_blocks_when_asked(tmp_path, name):
    anim = _animation()
    path = tmp_path / name
    with open_sink(path, F, V, anim.faces, axis="vertices") as sink:
        assert sink.axis == "vertices"
        for a in reversed(range(0, V, 50)):
            sink.write(a, min(V, a + 50), anim.vertices[:, a:a + 50])
    _bits_equal(anim.vertices, open_source(path, faces=anim.faces).read(0, V))


@pytest.mark.parametrize("name, axis", [("a.npz", "vertices"), ("objdir", "vertices"), ("a.zarr", "frames")])
def test_sinks_of_one_axis_refuse_the_other(tmp_path, name, axis):
    with pytest.raises(ValueError, match=f"not {axis} blocks"):
        open_sink(tmp_path / name, F, V, _animation().faces, axis=axis)
    assert os.listdir(tmp_path) == []


def test_write_behind_writes_every_block_from_two_alternating_buffers(tmp_path):
    anim = _animation()
    path = tmp_path / "a.pc2"
    seen = []
    with open_sink(path, F, V, anim.faces) as sink, WriteBehind(sink, V * 3) as writer:
        for f in range(F):
            out = writer.buffer((1, V, 3))
            seen.append(out.__array_interface__["data"][0])
            out[...] = anim.vertices[f:f + 1]
            writer.write(f, f + 1, out)
    assert seen[0] == seen[2] != seen[1] == seen[3]
    _bits_equal(anim.vertices, open_source(path, faces=anim.faces).read(0, V))


def test_write_behind_raises_the_writes_error_and_refuses_oversized_blocks(tmp_path):
    anim = _animation()
    sink = open_sink(tmp_path / "a.pc2", F, V, anim.faces)
    with pytest.raises(ValueError, match="does not fit"):
        WriteBehind(sink, 10).buffer((1, V, 3))
    with pytest.raises(ValueError, match=r"range \[3, 9\)"), WriteBehind(sink, V * 3) as writer:
        writer.write(3, 9, writer.buffer((1, V, 3)))  # rejected by the sink, on the thread
    sink.abort()
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize("name", SINK_KINDS)
def test_sink_close_refuses_missing_blocks(tmp_path, name):
    anim = _animation()
    sink = open_sink(tmp_path / name, F, V, anim.faces, chunk_vertices=40)
    if sink.axis == "frames":
        sink.write(0, 2, anim.vertices[:2])
        sink.write(3, 4, anim.vertices[3:])
        gap = r"frames \[2, 3\) were never written"
    else:
        sink.write(0, 40, anim.vertices[:, :40])
        sink.write(120, V, anim.vertices[:, 120:])
        gap = r"vertices \[40, 120\) were never written"
    with pytest.raises(ValueError, match=gap):
        sink.close()
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize("name", SINK_KINDS)
def test_sink_output_exists(tmp_path, name):
    anim = _animation()
    path = tmp_path / name
    with open_sink(path, F, V, anim.faces) as sink:
        _write_blocks(sink, anim)
    with pytest.raises(OutputExistsError):
        open_sink(path, F, V, anim.faces)
    assert sorted(os.listdir(tmp_path)) == [name]
    smaller = Animation(anim.vertices[:2], anim.faces)
    with open_sink(path, 2, V, anim.faces, overwrite=True) as sink:
        if sink.axis == "frames":
            sink.write(0, 2, smaller.vertices)
        else:
            sink.write(0, V, smaller.vertices)
    faces = anim.faces if name.endswith((".pc2", ".mdd")) else None
    assert open_source(path, faces=faces).n_frames == 2
    assert sorted(os.listdir(tmp_path)) == [name]


def test_sink_bad_blocks(tmp_path):
    anim = _animation()
    sink = open_sink(tmp_path / "a.pc2", F, V, None)
    with pytest.raises(ValueError, match=r"must be a real array of shape \(1, 157, 3\)"):
        sink.write(0, 1, anim.vertices[:, :1])
    with pytest.raises(ValueError, match="empty or not within"):
        sink.write(2, 2, anim.vertices[:0])
    with pytest.raises(ValueError, match="empty or not within"):
        sink.write(3, 5, anim.vertices[:2])
    sink.abort()
    with pytest.raises(ValueError, match=r"faces must be a \(T, 3\) integer array"):
        open_sink(tmp_path / "a.npz", F, V, np.zeros((0, 3), int))
    with pytest.raises(ValueError, match="refers to a vertex outside"):
        open_sink(tmp_path / "a.zarr", F, V, [[0, 1, V]])
    with pytest.raises(ValueError, match="at least one frame"):
        open_sink(tmp_path / "a.mdd", 0, V, None)
    assert os.listdir(tmp_path) == []


def test_sink_kinds_from_paths():
    assert sink_kind("x.PC2") == "pc2"
    assert sink_kind("x.mdd") == "mdd"
    assert sink_kind("x.npz") == "npz"
    assert sink_kind("out/x.zarr/") == "zarr"
    assert sink_kind("frames") == "obj"
    assert sink_kind("frames", "PLY") == "ply"
    assert sink_kind("x.zarr", "zarr") == "zarr"
    for path, fmt, fragment in [
        ("x.obj", None, "single .obj file"),
        ("x.npz", "obj", "writes a directory of frames"),
        ("x.pc2", "mdd", "needs a path ending in .mdd"),
        ("frames", "stl", "unknown output format"),
    ]:
        with pytest.raises(ValueError, match=fragment):
            sink_kind(path, fmt)


def test_frames_sink_overwrite_refuses_foreign_directory(tmp_path):
    anim = messy_animation()
    out = tmp_path / "out"
    out.mkdir()
    (out / "data.csv").write_text("x")
    with pytest.raises(OutputExistsError, match="not a frame file"):
        open_sink(out, anim.n_frames, anim.n_vertices, anim.faces, overwrite=True)
    assert os.listdir(out) == ["data.csv"]


def test_store_sink_through_write_store_matches_sink(tmp_path, inputs):
    # write_store is the store sink fed by a source: both give the same chunks.
    anim, sources = inputs
    write_store(tmp_path / "w.zarr", sources["pc2"], chunk_vertices=40)
    with open_sink(tmp_path / "s.zarr", F, V, anim.faces, chunk_vertices=40,
                   source=sources["pc2"].source) as sink:
        for a, b, block in iter_blocks(sources["pc2"], 40):
            sink.write(a, b, block)
    for rel in ("vertices/c/0/0/0", "vertices/c/0/3/0", "faces/c/0/0", "zarr.json"):
        assert (tmp_path / "w.zarr" / rel).read_bytes() == (tmp_path / "s.zarr" / rel).read_bytes()
