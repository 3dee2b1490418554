"""Store version 2: the trajectory store chunked by frames as well as vertices
(docs/format/store.md): the layout, zarr's own bytes, version 1 kept byte for byte when every
frame fits in one chunk, tiles, completeness, the reader's refusals, and ingest's memory."""

from __future__ import annotations

import hashlib
import json
import os
import tracemalloc

import numpy as np
import pytest
import zarr
from hypothesis import given, settings
from hypothesis import strategies as st

from coddyac_batch.codec.segments import DEFAULT_SEGMENT_FRAMES
from coddyac_batch.errors import InputError
from coddyac_batch.io import (
    DEFAULT_CHUNK_FRAMES,
    Animation,
    AnimationSource,
    StoreSource,
    StoreWriter,
    open_sink,
    open_source,
    store_chunk_frames,
    write_store,
)
from coddyac_batch.io.store.layout import FRAME_CHUNKS_ABOVE, STORE_VERSIONS, store_codecs
from tests.io._io_helpers import bits_equal, edit_store_header, input_error

F, V, C, CF = 37, 50, 16, 8  # 5 x 4 chunks, the last partial in both directions


def _animation(frames=F, vertices=V, seed=0, source="<frames test>") -> Animation:
    rng = np.random.default_rng(seed)
    v = (rng.standard_normal((frames, vertices, 3)) * 10).astype(np.float32)
    v[0, 0, 0] = -0.0
    v[:, ::7] = 0  # all-zero columns: chunks equal to the fill value must still be written
    faces = rng.integers(0, vertices, size=(max(1, vertices // 2), 3))
    return Animation(v, faces, source)


def _hashes(root) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def _chunk_files(root) -> list[str]:
    base = root / "vertices" / "c"
    return sorted(str(p.relative_to(base)) for p in base.rglob("*") if p.is_file())


@pytest.fixture
def anim() -> Animation:
    return _animation()


@pytest.fixture
def store(tmp_path, anim):
    return write_store(tmp_path / "s.zarr", AnimationSource(anim), chunk_vertices=C,
                       chunk_frames=CF)


# ---------------------------------------------------------------------------------------------
# the rule


def test_chunk_frames_rule():
    assert DEFAULT_CHUNK_FRAMES == 256 and DEFAULT_SEGMENT_FRAMES == 1024
    # the store chunks by frames above one default segment, so that each segment reads few chunks
    assert FRAME_CHUNKS_ABOVE == DEFAULT_SEGMENT_FRAMES
    assert store_chunk_frames(1) == 1
    assert store_chunk_frames(DEFAULT_SEGMENT_FRAMES) == DEFAULT_SEGMENT_FRAMES  # version 1
    assert store_chunk_frames(DEFAULT_SEGMENT_FRAMES + 1) == DEFAULT_CHUNK_FRAMES
    assert store_chunk_frames(18000) == 256
    assert store_chunk_frames(18000, 100) == 100
    assert store_chunk_frames(50, 100) == 50  # capped at F: every frame in one chunk
    assert store_chunk_frames(50, np.int64(7)) == 7
    for bad in (0, -3, True, 2.5, "8"):
        with pytest.raises(ValueError, match="chunk_frames must be a positive integer"):
            store_chunk_frames(50, bad)
    with pytest.raises(ValueError, match="n_frames"):
        store_chunk_frames(0)


# ---------------------------------------------------------------------------------------------
# layout and round trip


def test_version_2_layout_matches_the_specification(store, anim):
    group = zarr.open_group(str(store), mode="r")
    assert dict(group.attrs) == {
        "coddyac_store": {
            "version": 2, "frames": F, "vertices": V, "triangles": V // 2, "chunk_vertices": C,
            "chunk_frames": CF, "source": "<frames test>", "complete": True,
        }
    }
    v = group["vertices"]
    assert (v.dtype, v.shape, v.chunks) == (np.float32, (F, V, 3), (CF, C, 3))
    bits_equal(anim.vertices, v[...])
    meta = json.loads((store / "vertices" / "zarr.json").read_text())
    assert [c["name"] for c in meta["codecs"]] == ["bytes", "zstd"]
    assert meta["dimension_names"] == ["frame", "vertex", "axis"]
    # Chunk (j, k, 0) is the file vertices/c/j/k/0: ceil(37 / 8) x ceil(50 / 16) = 5 x 4 files.
    assert _chunk_files(store) == sorted(f"{j}/{k}/0" for j in range(5) for k in range(4))


def test_version_2_round_trips_exactly(store, anim):
    src = open_source(store)
    assert isinstance(src, StoreSource)
    assert (src.version, src.n_frames, src.n_vertices) == (2, F, V)
    assert (src.chunk_vertices, src.chunk_frames) == (C, CF)
    bits_equal(anim.vertices, src.read(0, V))
    np.testing.assert_array_equal(anim.faces, src.faces)
    for a, b in [(0, V), (15, 17), (48, V), (0, 1), (32, 48), (7, 7)]:
        bits_equal(anim.vertices[:, a:b], src.read(a, b))
        for first, last in [(0, F), (7, 9), (8, 16), (31, 33), (32, F), (36, F), (0, 1),
                            (5, 30)]:
            bits_equal(anim.vertices[first:last, a:b], src.read_frames(a, b, first, last))


@pytest.mark.parametrize("frames, vertices, chunk, chunk_frames", [
    (37, 50, 16, 8),     # partial last chunks in both directions
    (32, 48, 16, 8),     # no partial chunk
    (9, 1000, 128, 4),
    (3, 50, 64, 2),      # one vertex chunk (C capped at V), partial last frame chunk
    (5, 1, 1, 1),        # one frame per chunk
    (1100, 20, 8, None), # the default rule: 256 frames per chunk
])
def test_chunk_files_are_the_ones_zarr_writes(tmp_path, frames, vertices, chunk, chunk_frames):
    """write_tile (through write_store) and write (the sink API, every frame of a vertex range)
    encode the chunks themselves: every file is byte for byte what zarr writes."""
    anim = _animation(frames, vertices, seed=frames)
    tiled = write_store(tmp_path / "tiled.zarr", AnimationSource(anim), chunk_vertices=chunk,
                        chunk_frames=chunk_frames)
    with StoreWriter(tmp_path / "sink.zarr", frames, vertices, anim.faces, chunk_vertices=chunk,
                     chunk_frames=chunk_frames, source="<frames test>") as sink:
        for a in range(0, vertices, 3 * chunk + 1):  # unaligned: gathered, then split by frames
            sink.write(a, min(vertices, a + 3 * chunk + 1), anim.vertices[:, a:a + 3 * chunk + 1])
    cf = store_chunk_frames(frames, chunk_frames)
    assert cf < frames and sink.version == 2
    theirs = zarr.open_group(tmp_path / "theirs.zarr", mode="w", zarr_format=3).create_array(
        "vertices", shape=anim.vertices.shape, dtype="float32", chunks=(cf, sink.chunk_vertices, 3),
        compressors=store_codecs(), filters=None, fill_value=0.0, config={"write_empty_chunks": True})
    theirs[...] = anim.vertices
    names = _chunk_files(tmp_path / "theirs.zarr")
    assert len(names) == -(-frames // cf) * -(-vertices // sink.chunk_vertices)
    for ours in (tiled, tmp_path / "sink.zarr"):
        assert _chunk_files(ours) == names
        for name in names:
            rel = os.path.join("vertices", "c", name)
            assert (ours / rel).read_bytes() == (tmp_path / "theirs.zarr" / rel).read_bytes(), name
    assert _hashes(tiled) == _hashes(tmp_path / "sink.zarr")


@pytest.mark.parametrize("frames", [1, 5, DEFAULT_SEGMENT_FRAMES])
def test_every_frame_in_one_chunk_is_version_1_byte_for_byte(tmp_path, frames):
    # chunk_frames >= F writes exactly the store the default writes for a short sequence: the
    # store version 1 of before (no chunk_frames field, chunks (F, C, 3), keys c/0/k/0).
    anim = _animation(frames, 40, seed=frames)
    src = AnimationSource(anim)
    default = write_store(tmp_path / "default.zarr", src, chunk_vertices=16)
    hashes = _hashes(default)
    for cf in (frames, frames + 1, 10 * frames):
        other = write_store(tmp_path / f"cf{cf}.zarr", src, chunk_vertices=16, chunk_frames=cf)
        assert _hashes(other) == hashes, cf
    with StoreWriter(tmp_path / "sink.zarr", frames, 40, anim.faces, chunk_vertices=16,
                     chunk_frames=frames, source=anim.source) as sink:
        assert sink.version == 1
        sink.write(0, 40, anim.vertices)
    assert _hashes(tmp_path / "sink.zarr") == hashes
    header = zarr.open_group(str(default), mode="r").attrs["coddyac_store"]
    assert header == {"version": 1, "frames": frames, "vertices": 40, "triangles": 20,
                      "chunk_vertices": 16, "source": anim.source, "complete": True}
    assert _chunk_files(default) == [f"0/{k}/0" for k in range(3)]
    back = open_source(default)
    assert (back.version, back.chunk_frames) == (1, frames)
    bits_equal(anim.vertices, back.read_frames(0, 40, 0, frames))


def test_default_for_a_long_sequence_is_version_2(tmp_path):
    frames = DEFAULT_SEGMENT_FRAMES + 1
    anim = _animation(frames, 6, seed=3)
    path = write_store(tmp_path / "long.zarr", AnimationSource(anim), chunk_vertices=4)
    src = open_source(path)
    assert (src.version, src.chunk_frames) == (2, DEFAULT_CHUNK_FRAMES)
    assert _chunk_files(path) == sorted(f"{j}/{k}/0" for j in range(5) for k in range(2))
    bits_equal(anim.vertices[1000:], src.read_frames(0, 6, 1000, frames))
    # open_sink (what decompress writes through) follows the same rule, or what it is given.
    sink = open_sink(tmp_path / "out.zarr", frames, 6, anim.faces)
    assert (sink.chunk_frames, sink.version) == (DEFAULT_CHUNK_FRAMES, 2)
    sink.abort()
    sink = open_sink(tmp_path / "out.zarr", frames, 6, anim.faces, chunk_frames=frames)
    assert (sink.chunk_frames, sink.version) == (frames, 1)
    sink.abort()
    assert sorted(os.listdir(tmp_path)) == ["long.zarr"]


def test_read_frames_decodes_only_the_chunks_of_its_frames(store, anim):
    # Corrupt every chunk of frames 0..7 (j = 0): reads of later frames never touch them.
    for k in range(4):
        (store / "vertices" / "c" / "0" / str(k) / "0").write_bytes(b"garbage")
    src = open_source(store)
    bits_equal(anim.vertices[8:], src.read_frames(0, V, 8, F))
    bits_equal(anim.vertices[20:30, 16:40], src.read_frames(16, 40, 20, 30))
    input_error(lambda: src.read_frames(0, V, 7, 9), store,
                "array 'vertices' cannot be read at vertices 0..49, frames 7..8", separator="")


def test_nan_in_a_tile_names_the_global_frame_and_vertex(tmp_path, anim):
    v = anim.vertices.copy()
    v[29, 41, 1] = np.nan
    with pytest.raises(InputError) as info:
        write_store(tmp_path / "bad.zarr", AnimationSource(Animation(v, anim.faces, "bad.npz")),
                    chunk_vertices=C, chunk_frames=CF)
    assert str(info.value) == "bad.npz: frame 29, vertex 41: coordinate is NaN (axis y)"
    assert os.listdir(tmp_path) == []


def test_duck_typed_source_without_read_frames(tmp_path, anim):
    class Plain:  # only read(start, stop): each vertex range is read once and cut into tiles
        n_frames, n_vertices, source, faces = F, V, "plain", anim.faces

        def read(self, start, stop):
            return anim.vertices[:, start:stop]

    write_store(tmp_path / "p.zarr", Plain(), chunk_vertices=C, chunk_frames=CF)
    bits_equal(anim.vertices, open_source(tmp_path / "p.zarr").read(0, V))


# ---------------------------------------------------------------------------------------------
# write_tile and completeness


def _writer(tmp_path, anim, **kwargs):
    return StoreWriter(tmp_path / "t.zarr", F, V, anim.faces, chunk_vertices=C, chunk_frames=CF,
                       **kwargs)


def _tiles():
    return [(a, min(V, a + C), f, min(F, f + CF)) for f in range(0, F, CF) for a in range(0, V, C)]


def test_write_tile_refuses_misaligned_tiles(tmp_path, anim):
    w = _writer(tmp_path, anim)
    block = np.zeros((CF, C, 3), np.float32)
    for args, fragment in [
        ((1, 17, 0, 8), r"tile vertices \[1, 17\) are not whole chunks \(chunk_vertices 16"),
        ((0, 15, 0, 8), r"tile vertices \[0, 15\) are not whole chunks"),
        ((0, 16, 4, 12), r"tile frames \[4, 12\) are not whole chunks \(chunk_frames 8"),
        ((0, 16, 0, 7), r"tile frames \[0, 7\) are not whole chunks"),
        ((0, 16, 32, 36), r"tile frames \[32, 36\) are not whole chunks"),  # F is 37, not 36
        ((48, 51, 0, 8), r"tile vertices \[48, 51\) is empty or not within \[0, 50\]"),
        ((16, 16, 0, 8), r"tile vertices \[16, 16\) is empty"),
        ((0, 16, 8, 8), r"tile frames \[8, 8\) is empty"),
    ]:
        with pytest.raises(ValueError, match=fragment):
            w.write_tile(*args, block[: max(0, args[3] - args[2]), : max(0, args[1] - args[0])])
    with pytest.raises(ValueError, match=r"must be a real array of shape \(8, 16, 3\)"):
        w.write_tile(0, 16, 0, 8, block[:, :15])
    with pytest.raises(ValueError, match="must be integers"):
        w.write_tile(0, 16, None, 8, block)
    w.write_tile(48, V, 32, F, np.ones((5, 2, 3)))  # the edge chunk: stop V, last F
    assert w._stored == {(4, 3)}
    w.abort()
    with pytest.raises(ValueError, match="sink is aborted"):
        w.write_tile(0, 16, 0, 8, block)
    assert os.listdir(tmp_path) == []


def test_tiles_in_any_order_make_the_store(tmp_path, anim):
    tiles = _tiles()
    order = np.random.default_rng(5).permutation(len(tiles))
    with _writer(tmp_path, anim, source="tiles") as w:
        for i in order:
            a, b, f, g = tiles[i]
            w.write_tile(a, b, f, g, anim.vertices[f:g, a:b])
        w.write_tile(16, 48, 8, 24, anim.vertices[8:24, 16:48])  # a rewrite of 2 x 2 chunks
    bits_equal(anim.vertices, open_source(tmp_path / "t.zarr").read(0, V))
    # Tile by tile, whole tiles of several chunks, or the sink API: the same files.
    write_store(tmp_path / "w.zarr", AnimationSource(anim), chunk_vertices=C, chunk_frames=CF)
    with _writer(tmp_path, anim, source="tiles", overwrite=True) as w:
        w.write_tile(0, V, 0, 24, anim.vertices[:24])
        w.write_tile(0, 32, 24, F, anim.vertices[24:, :32])
        w.write_tile(32, V, 24, F, anim.vertices[24:, 32:])
    theirs = _hashes(tmp_path / "w.zarr")
    ours = _hashes(tmp_path / "t.zarr")
    assert {k: h for k, h in ours.items() if k != "zarr.json"} == \
        {k: h for k, h in theirs.items() if k != "zarr.json"}


def test_close_refuses_a_missing_tile(tmp_path, anim):
    w = _writer(tmp_path, anim)
    for a, b, f, g in _tiles():
        if (a, f) != (32, 16):
            w.write_tile(a, b, f, g, anim.vertices[f:g, a:b])
    with pytest.raises(ValueError, match=r"chunk \(2, 2\) \(frames \[16, 24\) of vertices "
                                         r"\[32, 48\)\) was never written; output discarded"):
        w.close()
    assert os.listdir(tmp_path) == []
    # The sink API alone still names the vertices never written.
    w = _writer(tmp_path, anim)
    w.write(0, 20, anim.vertices[:, :20])
    with pytest.raises(ValueError, match=r"vertices \[20, 50\) were never written"):
        w.close()
    assert os.listdir(tmp_path) == []
    # Every frame of every vertex written, but by write: complete.
    with _writer(tmp_path, anim) as w:
        w.write(0, 20, anim.vertices[:, :20])
        w.write(20, V, anim.vertices[:, 20:])
    bits_equal(anim.vertices, open_source(tmp_path / "t.zarr").read(0, V))


@settings(max_examples=40, deadline=None)
@given(data=st.data())
def test_any_mix_of_writes_and_tiles_stores_the_last_write(tmp_path_factory, data):
    # write (every frame of any vertex range, gathered per vertex chunk) and write_tile (whole
    # chunks) in any order: every chunk file is written whole, and the store holds, for each
    # frame and vertex, what was written last.
    n_f, n_v = data.draw(st.integers(1, 12), label="F"), data.draw(st.integers(1, 30), label="V")
    c, cf = data.draw(st.integers(1, 10), label="C"), data.draw(st.integers(1, 6), label="Cf")
    path = tmp_path_factory.mktemp("mix") / "m.zarr"
    truth = np.zeros((n_f, n_v, 3), np.float32)
    rng = np.random.default_rng(n_f * 100 + n_v)
    with StoreWriter(path, n_f, n_v, [[0, 0, 0]], chunk_vertices=c, chunk_frames=cf) as w:
        c, cf = w.chunk_vertices, w.chunk_frames
        n_j, n_k = w.n_chunks
        for _ in range(data.draw(st.integers(0, 8), label="operations")):
            if data.draw(st.booleans(), label="tile"):
                j0 = data.draw(st.integers(0, n_j - 1))
                j1 = data.draw(st.integers(j0 + 1, n_j))
                k0 = data.draw(st.integers(0, n_k - 1))
                k1 = data.draw(st.integers(k0 + 1, n_k))
                f, g, a, b = j0 * cf, min(n_f, j1 * cf), k0 * c, min(n_v, k1 * c)
                block = rng.standard_normal((g - f, b - a, 3)).astype(np.float32)
                w.write_tile(a, b, f, g, block)
                truth[f:g, a:b] = block
            else:
                a = data.draw(st.integers(0, n_v - 1))
                b = data.draw(st.integers(a + 1, n_v))
                block = rng.standard_normal((n_f, b - a, 3)).astype(np.float32)
                w.write(a, b, block)
                truth[:, a:b] = block
        for j in range(n_j):  # then whatever chunk is still missing, as a tile
            for k in range(n_k):
                if (j, k) not in w._stored:
                    f, g, a, b = j * cf, min(n_f, (j + 1) * cf), k * c, min(n_v, (k + 1) * c)
                    block = rng.standard_normal((g - f, b - a, 3)).astype(np.float32)
                    w.write_tile(a, b, f, g, block)
                    truth[f:g, a:b] = block
        assert not w._pending  # every gathered chunk was completed by the tiles
    bits_equal(truth, open_source(path).read(0, n_v))


# ---------------------------------------------------------------------------------------------
# ingest reads and holds one tile


class _SpySource(AnimationSource):
    def __init__(self, animation) -> None:
        super().__init__(animation)
        self.reads: list[tuple[int, int, int, int]] = []

    def read(self, start, stop):
        raise AssertionError("write_store read every frame of a vertex range")

    def read_frames(self, start, stop, first, last):
        self.reads.append((start, stop, first, last))
        return super().read_frames(start, stop, first, last)


def test_write_store_reads_and_writes_one_tile_at_a_time(tmp_path, anim, monkeypatch):
    tiles = []
    original = StoreWriter.write_tile

    def spy(self, start, stop, first, last, block):
        tiles.append((start, stop, first, last, np.shape(block)))
        return original(self, start, stop, first, last, block)

    monkeypatch.setattr(StoreWriter, "write_tile", spy)
    src = _SpySource(anim)
    write_store(tmp_path / "s.zarr", src, chunk_vertices=C, chunk_frames=CF)
    # Frame chunks outer, vertex chunks inner: one read and one tile per chunk, Cf frames at most.
    assert src.reads == [(a, b, f, g) for a, b, f, g in _tiles()]
    assert [t[:4] for t in tiles] == src.reads
    assert all(shape == (g - f, b - a, 3) and g - f <= CF and b - a <= C
               for a, b, f, g, shape in tiles)
    bits_equal(anim.vertices, open_source(tmp_path / "s.zarr").read(0, V))


def test_write_store_memory_is_one_tile_not_every_frame(tmp_path):
    frames, vertices, c, cf = 4000, 128, 64, 256
    src = AnimationSource(_animation(frames, vertices, seed=9))  # allocated before measuring
    write_store(tmp_path / "warm.zarr", AnimationSource(_animation(40, 8)), chunk_vertices=4,
                chunk_frames=8)  # zarr's first-use allocations are not the write's
    every_frame = frames * c * 12  # what one vertex chunk of every frame would take: 3 MB
    tracemalloc.start()
    try:
        write_store(tmp_path / "s.zarr", src, chunk_vertices=c, chunk_frames=cf)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < every_frame / 3, (peak, cf * c * 12)
    bits_equal(src.animation.vertices, open_source(tmp_path / "s.zarr").read(0, vertices))


# ---------------------------------------------------------------------------------------------
# reader refusals of version 2


@pytest.mark.parametrize("changes, fragments", [
    ({"chunk_frames": 0}, ("attribute 'coddyac_store.chunk_frames' is 0, expected a positive "
                           "integer",)),
    ({"chunk_frames": None}, ("attribute 'coddyac_store.chunk_frames' is None",)),
    ({"chunk_frames": "8"}, ("attribute 'coddyac_store.chunk_frames' is '8'",)),
    ({"chunk_frames": True}, ("attribute 'coddyac_store.chunk_frames' is True",)),
    ({"chunk_frames": 8.0}, ("attribute 'coddyac_store.chunk_frames' is 8.0",)),
    ({"chunk_frames": F + 1}, (f"attribute 'coddyac_store.chunk_frames' is {F + 1}, more than "
                               f"the {F} frames",)),
    ({"chunk_frames": 4}, ("array 'vertices' has chunks (8, 16, 3), the header says "
                           "(4, 16, 3)",)),
    ({"chunk_frames": F}, ("array 'vertices' has chunks (8, 16, 3), the header says "
                           f"({F}, 16, 3)",)),
    ({"version": 1}, ("array 'vertices' has chunks (8, 16, 3), the header says "
                      f"({F}, 16, 3)",)),  # version 1 has every frame in one chunk
    ({"chunk_vertices": 8}, ("array 'vertices' has chunks (8, 16, 3), the header says "
                             "(8, 8, 3)",)),
    ({"frames": 36}, ("array 'vertices' is float32 (37, 50, 3), the header says float32 "
                      "(36, 50, 3)",)),
    ({"complete": False}, ("store is incomplete",)),
])
def test_reader_refuses_bad_version_2_headers(store, changes, fragments):
    edit_store_header(store, **changes)
    input_error(lambda: open_source(store), store, *fragments, separator="")


def test_reader_refuses_a_missing_frame_chunk(store):
    os.remove(store / "vertices" / "c" / "3" / "1" / "0")
    input_error(lambda: open_source(store), store, "array 'vertices' has 1 of its 20 chunks "
                "missing", separator="")


def test_reader_knows_both_versions():
    assert STORE_VERSIONS == (1, 2)


def test_a_version_1_header_ignores_chunk_frames(tmp_path):
    anim = _animation(6, 20)
    path = write_store(tmp_path / "one.zarr", AnimationSource(anim), chunk_vertices=8)
    edit_store_header(path, chunk_frames=2)  # not a version-1 field
    src = open_source(path)
    assert (src.version, src.chunk_frames) == (1, 6)
    bits_equal(anim.vertices[2:5], src.read_frames(0, 20, 2, 5))
