"""Header fields checked against the archive's version: the optional 'target' (what compress was
asked for: read when present and sound, refused when malformed, absent from older archives) and
a predictor newer than the version."""

from pathlib import Path

import pytest

from coddyac_batch.api import inspect_archive
from coddyac_batch.archive import read_archive
from coddyac_batch.errors import FormatError
from tests.archive.header_edit import with_header

GOLDEN = Path(__file__).resolve().parents[1] / "fixtures" / "v5" / "messy-default.zarr"


def _with_target(tmp_path, target):
    return _with_header(tmp_path, target=target)


def _with_header(tmp_path, **fields):
    return with_header(GOLDEN, tmp_path, **fields)


def test_an_archive_without_a_target_reads_as_not_recorded():
    assert "target" not in read_archive(GOLDEN).header
    assert inspect_archive(GOLDEN)["target"] is None


def test_a_recorded_target_is_read_back(tmp_path):
    root = _with_target(tmp_path, {"kg": 0.3, "max_error": 0.01})
    assert inspect_archive(root)["target"] == {"kg": 0.3, "max_error": 0.01}


@pytest.mark.parametrize("target", ["kg 0.3", [0.3], {"kg": "0.3"}, {"kg": True}])
def test_a_malformed_target_is_refused(tmp_path, target):
    with pytest.raises(FormatError, match="'target'"):
        read_archive(_with_target(tmp_path, target))


def test_a_version_5_header_naming_a_version_6_predictor_is_corrupt(tmp_path):
    from coddyac_batch.errors import CorruptArchiveError
    assert read_archive(GOLDEN).header["format_version"] == 5
    with pytest.raises(CorruptArchiveError, match="from format version 6 on"):
        read_archive(_with_header(tmp_path, predictor="weighted-parallelogram"))
