"""PC2 and MDD point caches: layouts byte by byte, round trips, the MDD rest frame, --faces
meshes, malformed files (one-line errors naming file and field), and bounded memory."""

from __future__ import annotations

import os
import struct
import tracemalloc

import numpy as np
import pytest

from coddyac_batch.errors import InputError, OutputExistsError
from coddyac_batch.io import (
    Animation,
    MDDWriter,
    PC2Writer,
    iter_blocks,
    open_source,
    read_mdd_header,
    read_pc2_header,
    write_frames,
    write_mdd,
    write_pc2,
)
from tests.io._io_helpers import bits_equal, input_error, messy_animation

FACES = np.array([[0, 1, 2], [1, 2, 3]], dtype=np.int64)


_bits_equal = bits_equal
_error = input_error


def _pc2_bytes(v, *, magic=b"POINTCACHE2\x00", version=1, points=None, samples=None,
               start=0.0, rate=1.0) -> bytes:
    # Written independently of the library's writer: the layout of GUIDE.md section 5.
    f, p = v.shape[0], v.shape[1]
    header = struct.pack("<12siiffi", magic, version, p if points is None else points, start,
                         rate, f if samples is None else samples)
    return header + np.ascontiguousarray(v, dtype="<f4").tobytes()


def _mdd_bytes(v, *, rest=None, frames=None, points=None, times=None) -> bytes:
    f, p = v.shape[0], v.shape[1]
    t = np.asarray(np.arange(f) / 24 if times is None else times, dtype=">f4")
    out = struct.pack(">2i", f if frames is None else frames, p if points is None else points)
    out += t.tobytes()
    if rest is not None:
        out += np.ascontiguousarray(rest, dtype=">f4").tobytes()
    return out + np.ascontiguousarray(v, dtype=">f4").tobytes()


@pytest.fixture
def mesh(tmp_path):
    """An OBJ faces mesh with 9 vertices (the messy animation, first frame kept)."""
    anim = messy_animation(frames=2)
    write_frames(tmp_path / "mesh", anim, "obj")
    return tmp_path / "mesh" / "frame_00000.obj", anim


# ---------------------------------------------------------------------------------------------
# layouts and round trips


def test_pc2_hand_written_file_reads(tmp_path, mesh):
    mesh_path, anim = mesh
    v = messy_animation(frames=5).vertices
    path = tmp_path / "a.pc2"
    path.write_bytes(_pc2_bytes(v, start=12.0, rate=0.5))
    info = read_pc2_header(path)
    assert (info.n_points, info.n_frames, info.start_frame, info.sample_rate) == (9, 5, 12.0, 0.5)
    src = open_source(path, faces=mesh_path)
    assert (src.n_frames, src.n_vertices) == (5, 9)
    np.testing.assert_array_equal(src.faces, anim.faces)  # degenerate, duplicate faces kept
    assert src.faces.dtype == np.int64
    _bits_equal(v, src.read(0, 9))  # -0.0, subnormals, float32 max: bit-exact


def test_pc2_writer_bytes(tmp_path):
    v = messy_animation(frames=3).vertices
    write_pc2(tmp_path / "w.pc2", v, start_frame=3.0, sample_rate=2.0)
    assert (tmp_path / "w.pc2").read_bytes() == _pc2_bytes(v, start=3.0, rate=2.0)
    assert sorted(os.listdir(tmp_path)) == ["w.pc2"]


def test_mdd_hand_written_file_reads(tmp_path):
    v = messy_animation(frames=4).vertices
    path = tmp_path / "a.mdd"
    path.write_bytes(_mdd_bytes(v))
    info = read_mdd_header(path)
    assert (info.n_frames, info.n_points, info.rest_frame) == (4, 9, False)
    np.testing.assert_allclose(info.times, np.arange(4) / 24, rtol=1e-6)
    src = open_source(path, faces=FACES)
    _bits_equal(v, src.read(0, 9))


def test_mdd_writer_bytes(tmp_path):
    v = messy_animation(frames=3).vertices
    write_mdd(tmp_path / "w.mdd", v, times=np.arange(3) / 24)
    assert (tmp_path / "w.mdd").read_bytes() == _mdd_bytes(v)


def test_mdd_rest_frame_is_detected_and_dropped(tmp_path):
    v = messy_animation(frames=4).vertices
    rest = np.full((9, 3), 7.5, np.float32)  # distinct from every frame
    path = tmp_path / "rest.mdd"
    path.write_bytes(_mdd_bytes(v, rest=rest))
    info = read_mdd_header(path)
    assert info.rest_frame and info.n_frames == 4
    src = open_source(path, faces=FACES)
    assert src.n_frames == 4
    _bits_equal(v, src.read(0, 9))
    _bits_equal(v[:, 3:7], src.read(3, 7))


@pytest.mark.parametrize("kind", ["pc2", "mdd"])
def test_streaming_writer_any_block_order(tmp_path, kind):
    rng = np.random.default_rng(1)
    v = rng.standard_normal((7, 50, 3)).astype(np.float32)
    writer = PC2Writer if kind == "pc2" else MDDWriter
    path = tmp_path / f"o.{kind}"
    with writer(path, 7, 50) as sink:
        assert sink.axis == "frames"
        for a, b in [(4, 7), (0, 2), (2, 4), (1, 2)]:  # out of order, one frame rewritten
            sink.write(a, b, v[a:b])
        assert not path.exists()  # nothing under the final name before close
    src = open_source(path, faces=FACES)
    _bits_equal(v, src.read(0, 50))


@pytest.mark.parametrize("kind", ["pc2", "mdd"])
def test_vertex_block_writer_gives_the_frame_writers_bytes(tmp_path, kind):
    """axis="vertices": each frame's part of a vertex block lands at its place in the file, in
    any block order, and the file is the one frame blocks make (header included)."""
    rng = np.random.default_rng(2)
    v = rng.standard_normal((6, 40, 3)).astype(np.float32)
    writer = PC2Writer if kind == "pc2" else MDDWriter
    by_frames, by_vertices = tmp_path / f"f.{kind}", tmp_path / f"v.{kind}"
    with writer(by_frames, 6, 40) as sink:
        sink.write(0, 6, v)
    with writer(by_vertices, 6, 40, axis="vertices") as sink:
        assert sink.axis == "vertices"
        for a, b in [(30, 40), (0, 13), (13, 30), (5, 6)]:  # out of order, one vertex rewritten
            sink.write(a, b, v[:, a:b])
        assert not by_vertices.exists()
    assert by_vertices.read_bytes() == by_frames.read_bytes()


def test_vertex_block_writer_refuses_to_close_with_vertices_missing(tmp_path):
    path = tmp_path / "o.pc2"
    sink = PC2Writer(path, 3, 10, axis="vertices")
    sink.write(0, 4, np.zeros((3, 4, 3)))
    with pytest.raises(ValueError, match=r"vertices \[4, 10\) were never written"):
        sink.close()
    assert not path.exists() and not list(tmp_path.iterdir())
    with pytest.raises(ValueError, match="axis"):
        PC2Writer(path, 3, 10, axis="points")


def test_writer_refuses_existing_output(tmp_path):
    path = tmp_path / "a.pc2"
    path.write_bytes(b"old")
    with pytest.raises(OutputExistsError):
        PC2Writer(path, 1, 3)
    write_pc2(path, np.zeros((1, 3, 3)), overwrite=True)
    assert read_pc2_header(path).n_points == 3


def test_ply_faces_mesh(tmp_path):
    anim = messy_animation(frames=2)
    write_frames(tmp_path / "m", anim, "ply")
    write_pc2(tmp_path / "a.pc2", anim.vertices)
    src = open_source(tmp_path / "a.pc2", faces=tmp_path / "m" / "frame_00000.ply")
    np.testing.assert_array_equal(src.faces, anim.faces)
    assert src.faces_source == os.fspath(tmp_path / "m" / "frame_00000.ply")


# ---------------------------------------------------------------------------------------------
# --faces


def test_faces_required_for_point_caches(tmp_path):
    write_pc2(tmp_path / "a.pc2", np.zeros((1, 4, 3)))
    write_mdd(tmp_path / "a.mdd", np.zeros((1, 4, 3)))
    for name in ("a.pc2", "a.mdd"):
        _error(lambda: open_source(tmp_path / name), tmp_path / name, "holds no faces",
               "--faces")


def test_faces_mesh_point_count_mismatch(tmp_path, mesh):
    mesh_path, _ = mesh
    for name, write in (("a.pc2", write_pc2), ("a.mdd", write_mdd)):
        write(tmp_path / name, np.zeros((2, 8, 3)))
        _error(lambda: open_source(tmp_path / name, faces=mesh_path), mesh_path,
               "9 vertices", "8 points", os.fspath(tmp_path / name))


def test_faces_mesh_bad_kind_or_missing(tmp_path):
    write_pc2(tmp_path / "a.pc2", np.zeros((1, 4, 3)))
    (tmp_path / "m.stl").write_text("solid")
    _error(lambda: open_source(tmp_path / "a.pc2", faces=tmp_path / "m.stl"),
           tmp_path / "m.stl", ".obj or .ply")
    _error(lambda: open_source(tmp_path / "a.pc2", faces=tmp_path / "none.obj"),
           tmp_path / "none.obj", "no such")


def test_faces_index_beyond_points(tmp_path):
    write_pc2(tmp_path / "a.pc2", np.zeros((1, 3, 3)))
    _error(lambda: open_source(tmp_path / "a.pc2", faces=FACES), tmp_path / "a.pc2",
           "face 1 refers to vertex 3")


# ---------------------------------------------------------------------------------------------
# malformed files


V3 = np.arange(2 * 3 * 3, dtype=np.float32).reshape(2, 3, 3)


@pytest.mark.parametrize("cut", [0, 5, 11, 12, 20, 31])
def test_pc2_truncated_header(tmp_path, cut):
    path = tmp_path / "t.pc2"
    path.write_bytes(_pc2_bytes(V3)[:cut])
    _error(lambda: open_source(path, faces=FACES[:1]), path, "header")


@pytest.mark.parametrize("cut", [1, 4, 12, 35])
def test_pc2_truncated_data(tmp_path, cut):
    path = tmp_path / "t.pc2"
    data = _pc2_bytes(V3)
    path.write_bytes(data[:-cut])
    _error(lambda: open_source(path, faces=FACES[:1]), path, "truncated", "'samples' (2)",
           "'points' (3)", str(len(data)), str(len(data) - cut))


def test_pc2_trailing_bytes(tmp_path):
    path = tmp_path / "t.pc2"
    path.write_bytes(_pc2_bytes(V3) + b"\0" * 5)
    _error(lambda: read_pc2_header(path), path, "wrong size", "5 bytes too many")


@pytest.mark.parametrize(
    "kwargs, fragments",
    [
        ({"magic": b"POINTCACHE3\x00"}, ("field 'signature'", "not a PC2")),
        ({"magic": b"pointcache2\x00"}, ("field 'signature'",)),
        ({"version": 2}, ("field 'version' is 2",)),
        ({"points": 0}, ("field 'points' is 0",)),
        ({"points": -3}, ("field 'points' is -3",)),
        ({"samples": 0}, ("field 'samples' is 0",)),
        ({"samples": 3}, ("truncated", "'samples' (3)")),
        ({"rate": float("nan")}, ("field 'sample_rate'",)),
        ({"start": float("inf")}, ("field 'start_frame'",)),
    ],
)
def test_pc2_bad_header(tmp_path, kwargs, fragments):
    path = tmp_path / "bad.pc2"
    path.write_bytes(_pc2_bytes(V3, **kwargs))
    _error(lambda: open_source(path, faces=FACES[:1]), path, *fragments)


def test_pc2_not_a_file(tmp_path):
    _error(lambda: read_pc2_header(tmp_path / "none.pc2"), tmp_path / "none.pc2", "no such")


@pytest.mark.parametrize("cut", [0, 3, 7])
def test_mdd_truncated_header(tmp_path, cut):
    path = tmp_path / "t.mdd"
    path.write_bytes(_mdd_bytes(V3)[:cut])
    _error(lambda: read_mdd_header(path), path, "truncated header", "'frames'")


def test_mdd_truncated_times(tmp_path):
    path = tmp_path / "t.mdd"
    path.write_bytes(_mdd_bytes(V3)[:11])
    _error(lambda: read_mdd_header(path), path, "truncated", "field 'times'")


@pytest.mark.parametrize("delta", [-1, -12, 1, 12, 35, 36 + 1, -36])
def test_mdd_wrong_sizes(tmp_path, delta):
    # 36 bytes = one frame of 3 points: +36 is a rest frame (valid), so +37 and -36 are wrong.
    path = tmp_path / "t.mdd"
    data = _mdd_bytes(V3)
    path.write_bytes(data[:delta] if delta < 0 else data + b"\0" * delta)
    msg = _error(lambda: read_mdd_header(path), path, "'frames' (2)", "'points' (3)",
                 "rest frame")
    assert ("truncated" in msg) == (delta < 0)


@pytest.mark.parametrize(
    "kwargs, fragment",
    [({"frames": 0}, "field 'frames' is 0"), ({"points": -1}, "field 'points' is -1"),
     ({"frames": 1 << 30}, "field 'times'")],
)
def test_mdd_bad_header(tmp_path, kwargs, fragment):
    path = tmp_path / "bad.mdd"
    path.write_bytes(_mdd_bytes(V3, **kwargs))
    _error(lambda: read_mdd_header(path), path, fragment)


def test_little_endian_mdd_is_refused(tmp_path):
    # The common mistake: an MDD written little-endian has absurd counts; the size check says so.
    path = tmp_path / "le.mdd"
    path.write_bytes(struct.pack("<2i", 2, 3) + np.zeros(2, "<f4").tobytes()
                     + V3.astype("<f4").tobytes())
    _error(lambda: read_mdd_header(path), path, "field")


@pytest.mark.parametrize("kind", ["pc2", "mdd"])
def test_nan_names_frame_and_global_vertex(tmp_path, kind):
    v = np.zeros((3, 100, 3), np.float32)
    v[2, 73, 1] = np.nan
    path = tmp_path / f"n.{kind}"
    (write_pc2 if kind == "pc2" else write_mdd)(path, v)
    src = open_source(path, faces=FACES)
    src.read(0, 73)  # the range before it is fine
    _error(lambda: src.read(64, 100), path, "frame 2, vertex 73", "NaN", "axis y")
    with pytest.raises(InputError, match="frame 2, vertex 73"):
        list(iter_blocks(src, 16))


def test_file_shrinking_after_open(tmp_path):
    path = tmp_path / "s.pc2"
    write_pc2(path, np.zeros((4, 10, 3)))
    src = open_source(path, faces=FACES)
    with open(path, "r+b") as fh:
        fh.truncate(32 + 12 * 10 * 2)
    _error(lambda: src.read(0, 10), path, "truncated at frame 2")


# ---------------------------------------------------------------------------------------------
# memory


def _vm_hwm_kib() -> int | None:
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1])
    except OSError:
        return None
    return None


def _reset_hwm() -> bool:
    # Linux: writing 5 to clear_refs resets the peak resident set size (VmHWM).
    try:
        with open("/proc/self/clear_refs", "w") as fh:
            fh.write("5")
        return True
    except OSError:
        return False


def test_chunked_read_memory_is_bounded(tmp_path):
    # 200k vertices x 50 frames = 120 MB of float32, read in blocks of 16384 vertices
    # (3.3 MB each): the peak must stay near one block, far below the file size.
    n_frames, n_vertices, block = 50, 200_000, 16384
    path = tmp_path / "big.pc2"
    rng = np.random.default_rng(0)
    with PC2Writer(path, n_frames, n_vertices) as sink:
        for f in range(n_frames):
            sink.write(f, f + 1, rng.standard_normal((1, n_vertices, 3), dtype=np.float32))
    file_size = os.path.getsize(path)
    assert file_size == 32 + 12 * n_frames * n_vertices
    src = open_source(path, faces=FACES)

    hwm_ok = _reset_hwm()
    hwm_before = _vm_hwm_kib()
    tracemalloc.start()
    try:
        total = np.zeros(3, np.float64)
        for _start, _stop, chunk in iter_blocks(src, block):
            total += chunk.sum(axis=(0, 1), dtype=np.float64)
            del chunk
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert np.isfinite(total).all()
    assert peak < file_size / 10, (peak, file_size)
    if hwm_ok and hwm_before is not None:
        # Catches a whole-file memory map too (its touched pages are resident; tracemalloc
        # does not see them).
        grown = (_vm_hwm_kib() - hwm_before) * 1024
        assert grown < file_size / 4, (grown, file_size)


def test_sources_pickle(tmp_path):
    import pickle

    write_mdd(tmp_path / "a.mdd", V3)
    src = open_source(tmp_path / "a.mdd", faces=FACES[:1])
    back = pickle.loads(pickle.dumps(src))
    _bits_equal(V3, back.read(0, 3))
    assert isinstance(back, type(src))


def test_animation_roundtrip_through_pc2(tmp_path):
    anim = messy_animation(frames=6)
    write_pc2(tmp_path / "a.pc2", anim.vertices)
    src = open_source(tmp_path / "a.pc2", faces=anim.faces)
    back = Animation(src.read(0, src.n_vertices), src.faces)
    _bits_equal(anim.vertices, back.vertices)
