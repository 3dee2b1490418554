"""Long test sequences: ping-pong order, drift, subdivision, the PC2 + PLY read back, bounded memory."""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

from coddyac_batch.errors import OutputExistsError
from coddyac_batch.io import open_source, read_pc2_header
from coddyac_batch.testing import strategies as st
from tools import long_sequence as ls
from tools.loop_subdivide import ping_pong_indices, subdivide

OCTA = np.array([(1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1)], dtype=np.float64)


def animation(n_frames=5, seed=0):
    """An octahedron moving at random around its rest shape: (n, 6, 3) float32, faces."""
    faces, _ = st.octahedron()
    rng = np.random.default_rng(seed)
    vertices = OCTA[None] + 0.1 * rng.standard_normal((n_frames, 6, 3))
    return vertices.astype(np.float32), faces


def write_npz(path, vertices, faces):
    np.savez(path, vertices=np.asarray(vertices, np.float32), faces=np.asarray(faces, np.int32))
    return path


def expected(vertices, frames, drift, levels=0, faces=None):
    """The sequence the module docstring defines, computed the plain way (all frames at once)."""
    base = vertices.astype(np.float64)
    if levels:
        _, s = subdivide(faces, vertices.shape[1], levels)
        base = np.stack([s @ f for f in base])
    idx = ping_pong_indices(len(vertices), frames)
    out = base[idx].copy()
    diag = np.linalg.norm(base[0].max(0) - base[0].min(0))
    if frames > 1:
        out[:, :, 0] += (drift * diag * np.arange(frames) / (frames - 1))[:, None]
    return out.astype(np.float32)


def test_ping_pong_matches_the_store_tool_order():
    for n in (1, 2, 3, 5, 48):
        for frames in (1, 4, 5, 9, 100):
            np.testing.assert_array_equal(ls.ping_pong(n, np.arange(frames)), ping_pong_indices(n, frames))
    np.testing.assert_array_equal(ls.ping_pong(4, np.arange(11)), [0, 1, 2, 3, 2, 1, 0, 1, 2, 3, 2])
    np.testing.assert_array_equal(ls.ping_pong(4, np.array([100, 101])), ping_pong_indices(4, 102)[100:])


def test_frames_are_the_ping_pong_plus_drift_and_read_back_with_the_ply(tmp_path):
    vertices, faces = animation(4)
    npz = write_npz(tmp_path / "a.npz", vertices, faces)
    pc2, ply = tmp_path / "long.pc2", tmp_path / "long.ply"
    meta = ls.write_long_sequence(npz, pc2, 11, faces_out=ply, drift=0.5, block_frames=3)
    assert meta["frames"] == 11 and meta["vertices"] == 6 and meta["triangles"] == 8
    assert meta["block_frames"] == 3 and meta["source_frames"] == 4
    diag = float(np.linalg.norm(vertices[0].astype(np.float64).max(0) - vertices[0].astype(np.float64).min(0)))
    assert meta["diagonal"] == pytest.approx(diag) and meta["drift_length"] == pytest.approx(0.5 * diag)
    assert read_pc2_header(pc2).n_frames == 11
    with open_source(pc2, faces=ply) as source:
        np.testing.assert_array_equal(source.faces, faces)
        got = source.read(0, 6)
        np.testing.assert_array_equal(got, expected(vertices, 11, 0.5))
        # Frames 0..3 are the input, then back: frame 4 is input frame 2 and frame 6 input frame 0,
        # each shifted along x only, by the drift of its frame number.
        step = 0.5 * diag / 10
        for t, i in ((0, 0), (3, 3), (4, 2), (6, 0), (10, 2)):
            np.testing.assert_allclose(got[t] - vertices[i], np.tile([t * step, 0, 0], (6, 1)), atol=1e-6)
        np.testing.assert_array_equal(source.read_frames(2, 5, 4, 9), got[4:9, 2:5])


def test_subdivision_levels_and_no_drift(tmp_path):
    vertices, faces = animation(3)
    npz = write_npz(tmp_path / "a.npz", vertices, faces)
    pc2, ply = tmp_path / "long.pc2", tmp_path / "long.ply"
    meta = ls.write_long_sequence(npz, pc2, 7, faces_out=ply, drift=0.0, levels=2)
    new_faces, s = subdivide(faces, 6, 2)
    assert meta["vertices"] == s.shape[0] == 66 and meta["triangles"] == 128
    with open_source(pc2, faces=ply) as source:
        np.testing.assert_array_equal(source.faces, new_faces)
        np.testing.assert_array_equal(source.read(0, 66), expected(vertices, 7, 0.0, 2, faces))


def test_single_frame_input_and_output(tmp_path):
    vertices, faces = animation(1)
    npz = write_npz(tmp_path / "a.npz", vertices, faces)
    ls.write_long_sequence(npz, tmp_path / "a.pc2", 5, drift=1.0)
    with open_source(tmp_path / "a.pc2", faces=faces) as source:
        np.testing.assert_array_equal(source.read(0, 6), expected(vertices, 5, 1.0))
    ls.write_long_sequence(npz, tmp_path / "b.pc2", 1, drift=1.0)
    with open_source(tmp_path / "b.pc2", faces=faces) as source:
        np.testing.assert_array_equal(source.read(0, 6), vertices[:1])


def test_output_is_deterministic(tmp_path):
    vertices, faces = animation(6, seed=3)
    npz = write_npz(tmp_path / "a.npz", vertices, faces)
    for name in ("x", "y"):
        ls.write_long_sequence(npz, tmp_path / f"{name}.pc2", 40, faces_out=tmp_path / f"{name}.ply", levels=1,
                               block_frames=7 if name == "x" else 40)
    assert (tmp_path / "x.pc2").read_bytes() == (tmp_path / "y.pc2").read_bytes()
    # The PLY names its point cache in a comment; the rest is the same.
    assert (tmp_path / "x.ply").read_bytes().replace(b"x.pc2", b"y.pc2") == (tmp_path / "y.ply").read_bytes()


class SpyWriter(ls.PC2Writer):
    blocks: list[int] = []

    def write(self, start, stop, block):
        SpyWriter.blocks.append(stop - start)
        super().write(start, stop, block)


def test_writer_is_fed_bounded_blocks_and_peak_memory_does_not_grow_with_frames(tmp_path, monkeypatch):
    vertices, faces = animation(5)
    npz = write_npz(tmp_path / "a.npz", vertices, faces)
    monkeypatch.setattr(ls, "PC2Writer", SpyWriter)
    peaks = {}
    for frames in (400, 6400):
        SpyWriter.blocks = []
        tracemalloc.start()
        try:
            ls.write_long_sequence(npz, tmp_path / f"{frames}.pc2", frames, levels=3, block_frames=64)
            peaks[frames] = tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()
        assert sum(SpyWriter.blocks) == frames and max(SpyWriter.blocks) == 64
    whole = 6400 * 258 * 3 * 4  # the 6400-frame sequence in float32: 19.8 MB
    assert peaks[6400] < whole / 10
    # 16 times the frames: the same peak (a block, the input), but for the sink's list of the
    # ranges written (a tuple a block).
    assert peaks[6400] < 1.1 * peaks[400]
    # The default block: about BLOCK_BYTES of float32, at least one frame.
    SpyWriter.blocks = []
    ls.write_long_sequence(npz, tmp_path / "d.pc2", 30)
    assert SpyWriter.blocks == [30]
    monkeypatch.setattr(ls, "BLOCK_BYTES", 3 * 12 * 6)
    SpyWriter.blocks = []
    ls.write_long_sequence(npz, tmp_path / "e.pc2", 10)
    assert SpyWriter.blocks == [3, 3, 3, 1]


def test_existing_outputs_and_bad_options(tmp_path):
    vertices, faces = animation(3)
    npz = write_npz(tmp_path / "a.npz", vertices, faces)
    ls.write_long_sequence(npz, tmp_path / "a.pc2", 4)
    with pytest.raises(OutputExistsError):
        ls.write_long_sequence(npz, tmp_path / "a.pc2", 4)
    (tmp_path / "m.ply").write_bytes(b"x")
    with pytest.raises(OutputExistsError):
        ls.write_long_sequence(npz, tmp_path / "b.pc2", 4, faces_out=tmp_path / "m.ply")
    assert not (tmp_path / "b.pc2").exists()
    ls.write_long_sequence(npz, tmp_path / "a.pc2", 4, faces_out=tmp_path / "m.ply", overwrite=True)
    for kwargs in ({"frames": 0}, {"frames": 3, "levels": -1}, {"frames": 3, "drift": float("nan")},
                   {"frames": 3, "block_frames": 0}):
        with pytest.raises(ValueError):
            ls.write_long_sequence(npz, tmp_path / "c.pc2", **kwargs)


def test_command_line(tmp_path, capsys):
    vertices, faces = animation(4)
    npz = write_npz(tmp_path / "a.npz", vertices, faces)
    out, ply = tmp_path / "o.pc2", tmp_path / "o.ply"
    argv = [str(npz), str(out), "--frames", "9", "--faces-out", str(ply), "--drift", "0.1", "--levels", "1"]
    assert ls.main(argv) == 0
    assert "9 frames x 18 vertices" in capsys.readouterr().out
    with open_source(out, faces=ply) as source:
        np.testing.assert_array_equal(source.read(0, 18), expected(vertices, 9, 0.1, 1, faces))
    assert ls.main(argv) == 2
    assert "exists" in capsys.readouterr().err
    assert ls.main([*argv, "--overwrite"]) == 0
    assert ls.main([str(tmp_path / "missing.npz"), str(tmp_path / "m.pc2"), "--frames", "3"]) == 2
    with pytest.raises(SystemExit):
        ls.main([str(npz), str(out), "--frames", "0"])
