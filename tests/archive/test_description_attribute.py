"""The group attribute ``coddyac_source`` (FORMAT.md section 11): what a USD or glTF input said
of itself, its uniform time lists stored as {start, step, count}, and malformed ones reported as
a malformed archive."""

import shutil

import pytest
import zarr

from coddyac_batch.archive import ArchiveBuilder, read_archive
from coddyac_batch.archive.description import compact_description
from coddyac_batch.archive.format import DESCRIPTION_KEY
from coddyac_batch.codec.encoder import encode_source
from coddyac_batch.codec.settings import Settings
from coddyac_batch.codec.tasks import serial_map
from coddyac_batch.errors import FormatError
from coddyac_batch.io import Animation, AnimationSource
from coddyac_batch.testing.sample import sample_animation


def test_uniform_time_lists_are_kept_as_start_step_count_and_others_as_they_are():
    uniform = compact_description({"fps": 24.0, "time_codes": [101.0, 103.0, 105.0, 107.0], "prim": "/M"})
    assert uniform == {"fps": 24.0, "time_codes": {"start": 101.0, "step": 2.0, "count": 4}, "prim": "/M"}
    uneven = [0.0, 0.5, 0.75, 2.0]
    assert compact_description({"times": uneven})["times"] == uneven
    assert compact_description({"times": [0.0, 1.0]})["times"] == [0.0, 1.0]  # too short to gain


@pytest.fixture(scope="module")
def archive(tmp_path_factory):
    vertices, faces = sample_animation(6)
    source = AnimationSource(Animation(vertices=vertices, faces=faces, source="x"))
    source.metadata = {"fps": 30.0, "times": [k / 30 for k in range(6)], "animation": "Run"}
    root = tmp_path_factory.mktemp("source") / "a.cdy"
    builder = ArchiveBuilder(root)
    builder.finish(encode_source(source, Settings(), serial_map, builder).contents)
    return root, source.metadata


def test_the_description_round_trips_through_an_archive(archive):
    root, metadata = archive
    assert zarr.open_group(str(root), mode="r").attrs[DESCRIPTION_KEY]["times"] == {
        "start": 0.0, "step": pytest.approx(1 / 30), "count": 6}
    back = read_archive(root).description
    assert back["animation"] == "Run" and back["times"] == pytest.approx(metadata["times"], abs=1e-12)


@pytest.mark.parametrize("bad", ["a string", {"times": "soon"}, {"times": [0.0, "x"]},
                                 {"time_codes": {"start": 0.0, "step": 1.0}},
                                 {"times": {"start": float("nan"), "step": 1.0, "count": 3}}])
def test_a_malformed_description_is_a_malformed_archive(archive, tmp_path, bad):
    root = tmp_path / "bad.cdy"
    shutil.copytree(archive[0], root)
    zarr.open_group(str(root), mode="a").attrs[DESCRIPTION_KEY] = bad
    with pytest.raises(FormatError, match=DESCRIPTION_KEY):
        read_archive(root)
