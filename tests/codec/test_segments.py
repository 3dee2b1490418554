"""Temporal segments (format version 8): a sequence longer than a segment is cut into segments
with bases of their own, cross-faded where they share frames, within one error target; frames
decode from the segments holding them only."""

from __future__ import annotations

import numpy as np
import pytest

from coddyac_batch import metrics, open_archive
from coddyac_batch.archive import read_archive, write_archive
from coddyac_batch.archive.header import Segment, check_layout
from coddyac_batch.codec import decoder, encoder
from coddyac_batch.codec.readers import segment_views
from coddyac_batch.codec.segments import (
    SEGMENT_OVERLAP,
    SHORTEST_SEGMENT,
    covering,
    frame_weights,
    pieces,
    plan_segments,
)
from coddyac_batch.codec.settings import Settings
from coddyac_batch.errors import InputError
from coddyac_batch.testing import strategies as s


def _long_animation(frames: int = 90, seed: int = 3):
    """A 12 x 9 grid whose motion changes along the sequence (two modes whose frequencies drift),
    so that segments want different bases."""
    faces, n = s.grid(12, 9)
    i, j = np.meshgrid(np.arange(13), np.arange(10), indexing="ij")
    rest = np.stack([i.ravel() / 12.0, j.ravel() / 9.0, np.zeros(n)], axis=-1)
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 1, frames)
    vertices = np.repeat(rest[None], frames, axis=0)
    for mode in range(3):
        spatial = rng.normal(size=(n, 3)) * 0.05
        temporal = np.sin((mode + 1) * 6.0 * t * (1 + t) + rng.uniform(0, 6))
        vertices = vertices + temporal[:, None, None] * spatial[None]
    return vertices.astype(np.float32), np.asarray(faces, np.int64)


@pytest.mark.parametrize("n_frames", [17, 40, 41, 100, 1000, 18000])
@pytest.mark.parametrize("length", [SHORTEST_SEGMENT, 24, 64, 1024])
def test_plans_cover_every_frame_in_segments_of_at_most_the_length(n_frames, length):
    plan = plan_segments(n_frames, length)
    assert check_layout(plan, n_frames) is None
    assert all((frame_weights(plan, k) == 1.0).any() for k in range(len(plan)))
    assert all(seg.frames <= length for seg in plan)
    assert (len(plan) == 1) == (n_frames <= length)
    assert all(a.stop - b.first == SEGMENT_OVERLAP for a, b in zip(plan, plan[1:]))
    # In every frame the weights of the segments holding it add up to one.
    total = np.zeros(n_frames)
    for k, seg in enumerate(plan):
        total[seg.first:seg.stop] += frame_weights(plan, k)
    assert np.allclose(total, 1.0)
    # The pieces of any range are the frames of that range once each, held by their segments.
    for start, stop in [(0, n_frames), (n_frames // 3, n_frames // 3 + 1), (max(0, n_frames - 20), n_frames)]:
        runs = list(pieces(plan, start, stop))
        assert runs[0][0] == start and runs[-1][1] == stop
        assert all(a[1] == b[0] for a, b in zip(runs, runs[1:]))
        for a, b, k, later in runs:
            assert plan[k].first <= a and b <= plan[k].stop
            assert later is None or (plan[later].first <= a and b <= plan[later].stop)
            assert set(covering(plan, a, b)) == {k} | ({later} if later is not None else set())


def test_every_segment_keeps_a_frame_of_its_own_from_the_shortest_length_on():
    """From SHORTEST_SEGMENT on, no sequence of up to 1200 frames has a middle segment whose
    every frame is shared (its neighbours' overlaps meeting); a shorter length is refused (at
    20 frames, 33 frames would cut into such a segment)."""
    def every_segment_has_its_own(n_frames, length):
        plan = plan_segments(n_frames, length)
        return all((frame_weights(plan, k) == 1.0).any() for k in range(len(plan)))

    for length in range(SHORTEST_SEGMENT, SHORTEST_SEGMENT + 6):
        assert all(every_segment_has_its_own(n, length) for n in range(length + 1, 1200)), length
    with pytest.raises(ValueError, match=f"at least {SHORTEST_SEGMENT}"):
        plan_segments(33, SHORTEST_SEGMENT - 1)


@pytest.mark.parametrize("bad, problem", [
    ([Segment(1, 10)], "cover"),
    ([Segment(0, 10), Segment(12, 8)], "start inside"),
    ([Segment(0, 10), Segment(5, 4)], "end after"),
    ([Segment(0, 10), Segment(5, 10), Segment(8, 12)], "three"),
])
def test_a_bad_layout_is_named(bad, problem):
    assert problem in check_layout(bad, bad[-1].stop if problem != "cover" else 11)


@pytest.fixture(scope="module")
def segmented():
    vertices, faces = _long_animation()
    result = encoder.encode(vertices, faces, Settings(target_kg=0.5, segment_frames=32))
    return vertices, faces, result.contents


def test_a_long_sequence_is_coded_in_segments_within_the_target(segmented):
    vertices, faces, contents = segmented
    h = contents.header
    assert h["format_version"] == 8 and len(h["segments"]) == 4
    decoded, _ = decoder.decode(contents)
    measured = metrics.error_report(vertices, decoded)
    # The header's error is the cross-faded whole's, as a decoder rebuilds it.
    assert measured["kg"] == pytest.approx(h["error"]["kg"], rel=1e-9)
    assert measured["max_error"] == pytest.approx(h["error"]["max_error"], rel=1e-6)
    assert measured["kg"] <= 0.5


def test_each_shared_frame_is_the_cross_fade_of_its_two_segments(segmented):
    """Against a slow reference: each segment decoded alone as the version-7 archive of its
    frames, the shared frames blended by hand with weights (j + 1) / (L + 1)."""
    vertices, faces, contents = segmented
    decoded, _ = decoder.decode(contents)
    views = segment_views(contents)
    alone = [decoder.decode(view)[0] for view in views]
    plan = [Segment(e["first"], e["frames"]) for e in contents.header["segments"]]
    for f in range(contents.header["frames"]):
        holding = [k for k, seg in enumerate(plan) if seg.first <= f < seg.stop]
        if len(holding) == 1:
            k = holding[0]
            assert np.array_equal(decoded[f], alone[k][f - plan[k].first])
            continue
        k, later = holding
        shared = plan[k].stop - plan[later].first
        w = (f - plan[later].first + 1) / (shared + 1)
        a = alone[k][f - plan[k].first].astype(np.float64)
        b = alone[later][f - plan[later].first].astype(np.float64)
        assert np.array_equal(decoded[f], ((1 - w) * a + w * b).astype(np.float32))


def test_no_seam_jumps_more_than_the_motion_inside_the_segments(segmented):
    """The error's change from frame to frame (what a viewer sees as a jump) is no larger where
    segments meet than within them."""
    vertices, _, contents = segmented
    decoded, _ = decoder.decode(contents)
    error = decoded.astype(np.float64) - vertices
    jump = np.sqrt((np.diff(error, axis=0) ** 2).sum(-1)).max(axis=1)  # (F - 1,)
    plan = [Segment(e["first"], e["frames"]) for e in contents.header["segments"]]
    near = np.zeros(len(jump), bool)
    for a, b in zip(plan, plan[1:]):
        near[max(0, b.first - 2):a.stop + 1] = True
    assert jump[near].max() <= 1.5 * jump[~near].max()


def test_hard_cuts_would_jump_where_the_cross_fade_does_not(segmented):
    """The same segments without the cross-fade (each shared frame from the earlier segment,
    the next from the later): the jump at the cut exceeds the cross-faded one."""
    vertices, _, contents = segmented
    decoded, _ = decoder.decode(contents)
    alone = [decoder.decode(view)[0] for view in segment_views(contents)]
    plan = [Segment(e["first"], e["frames"]) for e in contents.header["segments"]]
    worse = 0
    for k, (a, b) in enumerate(zip(plan, plan[1:])):
        cut = (a.stop + b.first) // 2
        hard_before = alone[k][cut - 1 - a.first].astype(np.float64) - vertices[cut - 1]
        hard_after = alone[k + 1][cut - b.first].astype(np.float64) - vertices[cut]
        hard = np.sqrt(((hard_after - hard_before) ** 2).sum(-1)).max()
        faded = decoded[b.first - 1:a.stop + 1].astype(np.float64) - vertices[b.first - 1:a.stop + 1]
        soft = np.sqrt((np.diff(faded, axis=0) ** 2).sum(-1)).max()
        worse += hard > soft
    assert worse == len(plan) - 1


def test_frames_decode_from_the_segments_holding_them(segmented, tmp_path, monkeypatch):
    vertices, faces, contents = segmented
    path = write_archive(tmp_path / "long.zarr", _with_blobs(contents))
    every, _ = decoder.decode(read_archive(path))
    anim = open_archive(path)
    assert np.array_equal(anim[40:52], every[40:52])
    assert np.array_equal(anim.frame(89), every[89])
    assert np.array_equal(anim.to_dask(frames_per_chunk=7)[30:60].compute(), every[30:60])
    # ... and those frames are the input's, within the archive's stored max error.
    bound = anim.header["error"]["max_error"] * (1 + 1e-6)
    for got, want in ((anim[40:52], vertices[40:52]), (anim.frame(89), vertices[89]),
                      (anim.to_dask(frames_per_chunk=7)[30:60].compute(), vertices[30:60])):
        assert np.sqrt(((got.astype(np.float64) - want) ** 2).sum(axis=-1)).max() <= bound
    # A seek to frames 40..51 decodes their segments (1 and 2 of 0..3), and no other.
    plan = [Segment(e["first"], e["frames"]) for e in contents.header["segments"]]
    decoded_frames = []
    real = decoder.coefficients

    def counting(view, *args):
        decoded_frames.append(view.header["frames"])
        return real(view, *args)

    fresh = open_archive(path)
    monkeypatch.setattr(decoder, "coefficients", counting)
    assert np.array_equal(fresh[40:52], every[40:52])
    assert decoded_frames == [plan[k].frames for k in covering(plan, 40, 52)] and len(decoded_frames) == 2


def _with_blobs(contents):
    contents.patches = [contents.patches[p] for p in range(len(contents.patches))]
    return contents


def test_decompress_of_a_frame_range_across_a_border(segmented, tmp_path):
    from coddyac_batch.io import open_source
    from pipelines.decompress import decompress
    vertices, faces, contents = segmented
    path = write_archive(tmp_path / "long.zarr", _with_blobs(contents))
    every, _ = decoder.decode(read_archive(path))
    for suffix in (".npz", ".zarr", ".pc2"):
        out = tmp_path / f"part{suffix}"
        decompress(path, out, frames=(20, 70))
        kwargs = {"faces": faces} if suffix == ".pc2" else {}
        with open_source(out, **kwargs) as part:
            assert np.array_equal(part.read(0, part.n_vertices), every[20:70]), suffix


def test_a_bit_target_holds_over_the_whole_sequence(tmp_path):
    from coddyac_batch.api import inspect_archive
    vertices, faces = _long_animation()
    result = encoder.encode(vertices, faces, Settings(target_bpvf=3.0, segment_frames=32))
    path = write_archive(tmp_path / "b.zarr", _with_blobs(result.contents))
    info = inspect_archive(path)
    assert len(info["segments"]) == 4
    assert info["bpvf"] <= 3.0
    # Too few bits for a segment: the message names the target asked for and the segment.
    with pytest.raises(InputError, match=r"^input: 1 bpvf is too few for frames 0\.\.27 \(segment 0 of 4\)"):
        encoder.encode(vertices, faces, Settings(target_bpvf=1.0, segment_frames=32))


def test_a_max_error_holds_in_every_frame_shared_or_not():
    vertices, faces = _long_animation()
    result = encoder.encode(vertices, faces, Settings(max_error=0.004, segment_frames=32))
    decoded, _ = decoder.decode(result.contents)
    assert np.sqrt(((decoded.astype(np.float64) - vertices) ** 2).sum(-1)).max() <= 0.004


def test_one_segment_is_the_archive_of_before():
    """A sequence no longer than a segment is format version 7, as if segments did not exist."""
    vertices, faces = _long_animation(30)
    one = encoder.encode(vertices, faces, Settings(segment_frames=30)).contents
    assert one.header["format_version"] == 7 and "segments" not in one.header
    again = encoder.encode(vertices, faces, Settings(segment_frames=1024)).contents
    assert one.header == again.header and one.streams == again.streams


def test_the_paper_profile_refuses_segments_with_a_clear_message():
    vertices, faces = _long_animation(40)
    with pytest.raises(InputError, match="paper's one basis.*--segment-frames 40"):
        encoder.encode(vertices, faces, Settings(profile="paper", segment_frames=24))
    assert encoder.encode(vertices, faces, Settings(profile="paper", segment_frames=40)).contents \
        .header["format_version"] == 7


def test_a_long_sequence_decompresses_to_a_store_chunked_by_frames(segmented, tmp_path, monkeypatch):
    """A store output of a long sequence is written in tiles of one frame chunk (store version
    2), so that no block holds every frame of its vertices: the same values as decode."""
    import pipelines.decompress as job
    from coddyac_batch.io import open_source
    vertices, faces, contents = segmented
    path = write_archive(tmp_path / "long.zarr", _with_blobs(contents))
    every, _ = decoder.decode(read_archive(path))
    monkeypatch.setattr(job, "store_chunk_frames", lambda n_frames: 16)
    tiles = []
    real = job.WriteBehind.write_tile

    def counting(self, start, stop, first, last, block):
        tiles.append(last - first)
        return real(self, start, stop, first, last, block)

    monkeypatch.setattr(job.WriteBehind, "write_tile", counting)
    job.decompress(path, tmp_path / "out.zarr", frames=(5, 85))
    with open_source(tmp_path / "out.zarr") as store:
        assert (store.version, store.chunk_frames) == (2, 16)
        assert np.array_equal(store.read(0, store.n_vertices), every[5:85])
    assert tiles == [16] * 5


def _encode_at_once(vertices, faces, settings, at_once, root):
    from coddyac_batch.archive import ArchiveBuilder
    from coddyac_batch.codec.tasks import serial_map
    from coddyac_batch.io import Animation, AnimationSource
    from coddyac_batch.testing.compare import archive_bytes
    builder = ArchiveBuilder(root)
    source = AnimationSource(Animation(vertices=vertices, faces=faces, source="input"))
    result = encoder.encode_source(source, settings, serial_map, builder, segments_at_once=at_once)
    builder.finish(result.contents)
    return archive_bytes(root)


def test_segments_coded_side_by_side_give_the_same_bytes(tmp_path):
    vertices, faces = _long_animation()
    settings = Settings(target_kg=0.5, segment_frames=32)
    one = _encode_at_once(vertices, faces, settings, 1, tmp_path / "one.zarr")
    assert _encode_at_once(vertices, faces, settings, 3, tmp_path / "three.zarr") == one


def test_a_failing_segment_side_by_side_ends_the_job_with_its_message(tmp_path):
    vertices, faces = _long_animation()
    with pytest.raises(InputError, match=r"too few for frames 0\.\.27 \(segment 0 of 4\)"):
        _encode_at_once(vertices, faces, Settings(target_bpvf=1.0, segment_frames=32), 3, tmp_path / "a.zarr")
