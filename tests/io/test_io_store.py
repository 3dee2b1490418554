"""The trajectory store: layout of docs/format/store.md, chunk-aligned writes, completeness,
interrupted writes, validation, and the reader's refusals."""

from __future__ import annotations

import json
import os
import pickle
import shutil

import numpy as np
import pytest
import zarr
from hypothesis import given, settings
from hypothesis import strategies as st

from coddyac_batch.errors import InputError, OutputExistsError
from coddyac_batch.io import (
    Animation,
    AnimationSource,
    StoreWriter,
    open_source,
    write_store,
)
from coddyac_batch.storage import atomic as _atomic
from tests.io._io_helpers import bits_equal, edit_store_header, input_error, messy_animation


def _animation(frames=5, vertices=203, seed=0) -> Animation:
    rng = np.random.default_rng(seed)
    v = rng.standard_normal((frames, vertices, 3)).astype(np.float32)
    v[0, 0, 0] = -0.0
    faces = rng.integers(0, vertices, size=(vertices // 2, 3))
    faces[0] = [4, 4, 4]  # degenerate faces are kept as they are
    return Animation(v, faces, "<test animation>")


_bits_equal = bits_equal
def _error(call, path, *fragments) -> str:
    return input_error(call, path, *fragments, separator="")


def test_layout_matches_the_specification(tmp_path):
    anim = _animation()
    path = write_store(tmp_path / "a.zarr", AnimationSource(anim), chunk_vertices=64)
    assert path == tmp_path / "a.zarr"
    assert sorted(os.listdir(tmp_path)) == ["a.zarr"]  # no temporary left
    group = zarr.open_group(str(path), mode="r")
    assert dict(group.attrs) == {
        "coddyac_store": {
            "version": 1, "frames": 5, "vertices": 203, "triangles": 101,
            "chunk_vertices": 64, "source": "<test animation>", "complete": True,
        }
    }
    v, f = group["vertices"], group["faces"]
    assert (v.dtype, v.shape, v.chunks) == (np.float32, (5, 203, 3), (5, 64, 3))
    assert (f.dtype, f.shape) == (np.int64, (101, 3))
    _bits_equal(anim.vertices, v[...])
    np.testing.assert_array_equal(anim.faces, f[...])
    meta = json.loads((path / "vertices" / "zarr.json").read_text())
    assert [c["name"] for c in meta["codecs"]] == ["bytes", "zstd"]
    assert meta["codecs"][0]["configuration"]["endian"] == "little"
    assert meta["codecs"][1]["configuration"]["level"] == 3
    assert meta["dimension_names"] == ["frame", "vertex", "axis"]
    # Every frame of a vertex range in one chunk: chunk keys are c/0/k/0, k = 0 .. ceil(V/C)-1.
    keys = sorted(os.listdir(path / "vertices" / "c" / "0"), key=int)
    assert keys == ["0", "1", "2", "3"]
    assert all(os.listdir(path / "vertices" / "c" / "0" / k) == ["0"] for k in keys)


def test_round_trip_and_chunk_size(tmp_path):
    anim = messy_animation(frames=3)
    write_store(tmp_path / "m.zarr", AnimationSource(anim), chunk_vertices=4)
    src = open_source(tmp_path / "m.zarr")
    assert (src.n_frames, src.n_vertices, src.chunk_vertices) == (3, 9, 4)
    assert src.stored_source == "<test>"
    _bits_equal(anim.vertices, src.read(0, 9))  # -0.0, subnormals, float32 max
    np.testing.assert_array_equal(anim.faces, src.faces)
    # A chunk size above V is capped at V: one chunk.
    write_store(tmp_path / "one.zarr", AnimationSource(anim))
    assert open_source(tmp_path / "one.zarr").chunk_vertices == 9


def _spy_zarr_writes(monkeypatch) -> list:
    """Record every vertex range StoreWriter writes as chunk files (write and write_tile)."""
    seen = []
    original = StoreWriter._store_tile

    def spy(self, start, stop, first, last, block):
        seen.append((start, stop))
        return original(self, start, stop, first, last, block)

    monkeypatch.setattr(StoreWriter, "_store_tile", spy)
    return seen


def _whole_chunks(ranges, c, n):
    return all(a % c == 0 and (b % c == 0 or b == n) and a < b for a, b in ranges)


def test_writes_are_whole_chunks(tmp_path, monkeypatch):
    # Every write that reaches zarr starts on a chunk boundary and ends on one (or at V), so
    # that no two writes share a chunk (the dask to_zarr pitfall, GUIDE.md 5).
    anim = _animation(vertices=1000)
    seen = _spy_zarr_writes(monkeypatch)
    write_store(tmp_path / "a.zarr", AnimationSource(anim), chunk_vertices=96)
    assert seen == [(a, min(a + 96, 1000)) for a in range(0, 1000, 96)]
    back = zarr.open_array(str(tmp_path / "a.zarr"), path="vertices", mode="r")
    _bits_equal(anim.vertices, back[...])
    for k in range(0, 1000, 96):  # chunk by chunk, through plain zarr
        _bits_equal(anim.vertices[:, k : k + 96], back[:, k : k + 96])


def test_unaligned_writes_are_gathered_into_whole_chunks(tmp_path, monkeypatch):
    anim = _animation(vertices=100)
    seen = _spy_zarr_writes(monkeypatch)
    with StoreWriter(tmp_path / "a.zarr", 5, 100, anim.faces, chunk_vertices=32) as w:
        for a in range(0, 100, 27):  # 27-vertex blocks: every one straddles a chunk boundary
            w.write(a, min(100, a + 27), anim.vertices[:, a : a + 27])
            assert len(w._pending) <= 1  # sequential writes hold at most about one chunk
    assert _whole_chunks(seen, 32, 100) and sorted(seen) == [(0, 32), (32, 64), (64, 96),
                                                              (96, 100)]
    _bits_equal(anim.vertices, open_source(tmp_path / "a.zarr").read(0, 100))


@settings(max_examples=30)
@given(data=st.data())
def test_any_write_sequence_stores_whole_chunks(tmp_path_factory, data):
    n, c = data.draw(st.integers(1, 70), label="V"), data.draw(st.integers(1, 20), label="C")
    cuts = sorted(set(data.draw(st.lists(st.integers(1, n - 1), max_size=8)) if n > 1 else []))
    spans = list(zip([0, *cuts], [*cuts, n]))
    spans = data.draw(st.permutations(spans), label="order")
    extra = data.draw(st.lists(st.tuples(st.integers(0, n - 1), st.integers(1, n)),
                               max_size=3), label="rewrites")
    spans += [(a, min(n, a + k)) for a, k in extra]  # rewrites, over stored or pending chunks
    rng = np.random.default_rng(len(spans))
    truth = rng.standard_normal((3, n, 3)).astype(np.float32)
    seen = []
    path = tmp_path_factory.mktemp("seq") / "s.zarr"
    with StoreWriter(path, 3, n, [[0, 0, 0]], chunk_vertices=c) as w:
        original = w._store_chunks
        w._store_chunks = lambda a, b, blk: (seen.append((a, b)), original(a, b, blk))
        for a, b in spans:
            w.write(a, b, truth[:, a:b])
    assert _whole_chunks(seen, min(c, n), n)
    _bits_equal(truth, open_source(path).read(0, n))


def test_all_zero_chunk_is_stored(tmp_path):
    # zarr skips chunks equal to the fill value unless told otherwise; the reader would then
    # (rightly) call the store incomplete.
    v = np.zeros((2, 10, 3), np.float32)
    v[:, 8:] = 1.0
    write_store(tmp_path / "z.zarr", AnimationSource(Animation(v, [[0, 1, 2]])),
                chunk_vertices=4)
    _bits_equal(v, open_source(tmp_path / "z.zarr").read(0, 10))


class _FailingSource(AnimationSource):
    def __init__(self, animation, fail_at):
        super().__init__(animation)
        self.fail_at, self.reads = fail_at, 0

    def _read(self, start, stop):
        self.reads += 1
        if self.reads == self.fail_at:
            raise RuntimeError("injected failure")
        return super()._read(start, stop)


def test_interrupted_write_leaves_nothing(tmp_path):
    src = _FailingSource(_animation(vertices=300), fail_at=3)
    with pytest.raises(RuntimeError, match="injected"):
        write_store(tmp_path / "a.zarr", src, chunk_vertices=64)
    assert os.listdir(tmp_path) == []


def test_interrupted_overwrite_keeps_old_store(tmp_path):
    old = _animation(vertices=50, seed=1)
    write_store(tmp_path / "a.zarr", AnimationSource(old), chunk_vertices=16)
    with pytest.raises(RuntimeError, match="injected"):
        write_store(tmp_path / "a.zarr", _FailingSource(_animation(vertices=300), 2),
                    chunk_vertices=64, overwrite=True)
    assert os.listdir(tmp_path) == ["a.zarr"]
    _bits_equal(old.vertices, open_source(tmp_path / "a.zarr").read(0, 50))


def test_killed_write_leaves_only_an_incomplete_hidden_store(tmp_path, monkeypatch):
    # A process killed mid-way runs no cleanup: simulate by disabling the temporary's removal.
    monkeypatch.setattr(_atomic.shutil, "rmtree", lambda *a, **k: None)
    with pytest.raises(RuntimeError):
        write_store(tmp_path / "a.zarr", _FailingSource(_animation(vertices=300), 4),
                    chunk_vertices=64)
    (left,) = os.listdir(tmp_path)
    assert left.startswith(".a.zarr.") and left.endswith(".tmp")
    leftover = tmp_path / left
    _error(lambda: open_source(leftover), leftover, "store is incomplete",
           "'coddyac_store.complete'")
    header = zarr.open_group(str(leftover), mode="r").attrs["coddyac_store"]
    assert header["complete"] is False


def test_complete_is_the_last_write(tmp_path, monkeypatch):
    # Every chunk is on disk when the header first says complete: true.
    events = []
    original_write, original_finish = StoreWriter._store_tile, StoreWriter._finish

    def write(self, *args):
        events.append("chunk")
        return original_write(self, *args)

    def finish(self):
        head = zarr.open_group(str(self._staging.target), mode="r").attrs["coddyac_store"]
        events.append(("before finish", head["complete"],
                       self._vertices.nchunks_initialized == self._vertices.nchunks))
        original_finish(self)

    monkeypatch.setattr(StoreWriter, "_store_tile", write)
    monkeypatch.setattr(StoreWriter, "_finish", finish)
    write_store(tmp_path / "a.zarr", AnimationSource(_animation(vertices=100)),
                chunk_vertices=32)
    assert events == ["chunk"] * 4 + [("before finish", False, True)]


def test_nan_in_a_chunk_names_frame_and_global_vertex(tmp_path):
    anim = _animation(vertices=300)
    v = anim.vertices.copy()
    v[3, 201, 2] = np.inf
    bad = Animation(v, anim.faces, "bad.npz")
    with pytest.raises(InputError) as info:
        write_store(tmp_path / "a.zarr", AnimationSource(bad), chunk_vertices=64)
    assert str(info.value) == "bad.npz: frame 3, vertex 201: coordinate is infinite (+inf) (axis z)"
    assert os.listdir(tmp_path) == []


def test_duck_typed_source_is_validated(tmp_path):
    class Plain:  # not a VertexSource: write_store validates what it returns
        n_frames, n_vertices, source = 2, 40, "plain"
        faces = np.array([[0, 1, 2]])

        def read(self, start, stop):
            block = np.ones((2, stop - start, 3), np.float32)
            if start <= 37 < stop:
                block[1, 37 - start, 0] = np.nan
            return block

    with pytest.raises(InputError, match=r"^plain: frame 1, vertex 37: coordinate is NaN"):
        write_store(tmp_path / "p.zarr", Plain(), chunk_vertices=16)
    Plain.faces = np.array([[0, 1, 40]])
    with pytest.raises(InputError, match="face 0 refers to vertex 40"):
        write_store(tmp_path / "p.zarr", Plain(), chunk_vertices=16)
    assert os.listdir(tmp_path) == []


def test_output_exists(tmp_path):
    src = AnimationSource(_animation(vertices=20))
    write_store(tmp_path / "a.zarr", src)
    with pytest.raises(OutputExistsError):
        write_store(tmp_path / "a.zarr", src)
    write_store(tmp_path / "a.zarr", src, chunk_vertices=8, overwrite=True)
    assert open_source(tmp_path / "a.zarr").chunk_vertices == 8
    other = tmp_path / "precious.zarr"
    other.mkdir()
    (other / "notes.txt").write_text("keep me")
    with pytest.raises(OutputExistsError, match="not a trajectory store"):
        write_store(other, src, overwrite=True)
    assert (other / "notes.txt").read_text() == "keep me"


# ---------------------------------------------------------------------------------------------
# reader refusals


@pytest.fixture
def store(tmp_path):
    path = tmp_path / "s.zarr"
    write_store(path, AnimationSource(_animation(vertices=100)), chunk_vertices=32)
    return path


@pytest.mark.parametrize(
    "changes, fragments",
    [
        ({"complete": False}, ("store is incomplete",)),
        ({"complete": None}, ("store is incomplete",)),
        ({"complete": 1}, ("store is incomplete",)),
        ({"version": 3}, ("'coddyac_store.version' is 3", "knows versions 1, 2")),
        ({"version": 1.0}, ("'coddyac_store.version' is 1.0",)),
        ({"frames": 0}, ("'coddyac_store.frames' is 0",)),
        ({"vertices": "100"}, ("'coddyac_store.vertices'",)),
        ({"chunk_vertices": 16}, ("array 'vertices' has chunks (5, 32, 3)",)),
        ({"vertices": 99}, ("array 'vertices' is float32 (5, 100, 3)",)),
        ({"triangles": 7}, ("array 'faces'",)),
        ({"source": 3}, ("'coddyac_store.source'",)),
    ],
)
def test_reader_refuses_bad_headers(store, changes, fragments):
    edit_store_header(store, **changes)
    _error(lambda: open_source(store), store, *fragments)


def test_reader_refuses_missing_chunk(store):
    os.remove(store / "vertices" / "c" / "0" / "1" / "0")
    _error(lambda: open_source(store), store, "1 of its 4 chunks missing")


def test_reader_refuses_missing_array(store):
    shutil.rmtree(store / "faces")
    _error(lambda: open_source(store), store, "array 'faces' is missing")


def test_reader_refuses_plain_zarr_and_other_dirs(tmp_path):
    zarr.open_group(str(tmp_path / "g.zarr"), mode="w")
    _error(lambda: open_source(tmp_path / "g.zarr"), tmp_path / "g.zarr",
           "no 'coddyac_store' group attribute")
    (tmp_path / "e.zarr").mkdir()
    _error(lambda: open_source(tmp_path / "e.zarr"), tmp_path / "e.zarr", "no zarr.json")
    (tmp_path / "j.zarr").mkdir()
    (tmp_path / "j.zarr" / "zarr.json").write_text("{not json")
    _error(lambda: open_source(tmp_path / "j.zarr"), tmp_path / "j.zarr", "zarr.json")


def test_reader_reports_corrupt_chunk_on_read(store):
    (store / "vertices" / "c" / "0" / "2" / "0").write_bytes(b"garbage")
    src = open_source(store)
    src.read(0, 64)  # chunks 0 and 1 are fine
    _error(lambda: src.read(60, 70), store, "array 'vertices' cannot be read at vertices 60..69")


def test_nan_in_store_names_global_vertex(store):
    arr = zarr.open_array(str(store), path="vertices", mode="r+")
    arr[4, 77, 0] = np.nan
    src = open_source(store)
    _error(lambda: src.read(70, 90), store, "frame 4, vertex 77", "NaN")


def test_store_source_pickles_and_reads_ranges(store):
    src = pickle.loads(pickle.dumps(open_source(store)))
    full = zarr.open_array(str(store), path="vertices", mode="r")[...]
    for a, b in [(0, 100), (31, 33), (32, 64), (99, 100), (5, 5)]:
        _bits_equal(full[:, a:b], src.read(a, b))


@pytest.mark.parametrize("frames, vertices, chunk", [(7, 1000, 128), (3, 50, 64), (3, 50, 16), (2, 1, 1)])
def test_store_writer_chunk_files_are_the_ones_zarr_writes(tmp_path, frames, vertices, chunk):
    """The writer encodes each chunk itself (little-endian bytes, then zstd level 3, the last
    chunk padded): every file is byte for byte what zarr writes for the same array."""
    import zarr

    from coddyac_batch.io import StoreWriter
    from coddyac_batch.io.store.layout import store_codecs

    rng = np.random.default_rng(frames)
    v = (rng.standard_normal((frames, vertices, 3)) * 10).astype(np.float32)
    v[:, ::7] = 0
    faces = np.zeros((1, 3), np.int64)
    with StoreWriter(tmp_path / "ours.zarr", frames, vertices, faces, chunk_vertices=chunk) as sink:
        sink.write(0, vertices, v)
    theirs = zarr.open_group(tmp_path / "theirs.zarr", mode="w", zarr_format=3).create_array(
        "vertices", shape=v.shape, dtype="float32", chunks=(frames, sink.chunk_vertices, 3), compressors=store_codecs(),
        filters=None,
        fill_value=0.0, config={"write_empty_chunks": True})
    theirs[...] = v
    ours_dir, theirs_dir = tmp_path / "ours.zarr" / "vertices" / "c", tmp_path / "theirs.zarr" / "vertices" / "c"
    names = sorted(p.relative_to(theirs_dir) for p in theirs_dir.rglob("*") if p.is_file())
    assert names == sorted(p.relative_to(ours_dir) for p in ours_dir.rglob("*") if p.is_file())
    assert len(names) == -(-vertices // sink.chunk_vertices)
    for name in names:
        assert (ours_dir / name).read_bytes() == (theirs_dir / name).read_bytes(), name
