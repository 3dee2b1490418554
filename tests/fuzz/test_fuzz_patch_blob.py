"""Fuzzing the patch-blob decoders of versions 2 to 5 (``tasks.patch_task``), each told its golden
archive's sizes and, in version 5, the patch's faces and owned vertices.

Any input must decode or raise CoddyacError, within the memory bound of fuzz.targets.memory_bound;
what decodes is checked: one coefficient row per owned vertex, ids within the mesh. ``make fuzz
TARGET=patch_blob`` runs the same target (fuzz/targets.py) under atheris; the inputs it found bugs
with are in regressions/patch_blob/.
"""

import pytest
from hypothesis import given, settings

from fuzz import targets
from fuzz.corpus import regressions, seeds
from fuzz.strategies import fuzz_inputs

TARGET = "patch_blob"


@settings(max_examples=250)
@given(fuzz_inputs(TARGET))
def test_any_input_decodes_or_is_refused(data):
    targets.fuzz_patch_blob(data)


@pytest.mark.parametrize("name,data", regressions(TARGET), ids=[name for name, _ in regressions(TARGET)])
def test_inputs_that_found_bugs(name, data):
    targets.fuzz_patch_blob(data)


def test_every_seed_decodes(monkeypatch):
    # A seed its decoder refuses would only ever fuzz the first checks: make refusals fail.
    monkeypatch.setattr(targets, "CoddyacError", type("NeverRaised", (Exception,), {}))
    for seed in seeds(TARGET):
        targets.fuzz_patch_blob(seed)


def test_a_v2_id_count_beyond_its_stream_is_refused_before_allocating():
    # Found in review: a context per declared id was built before the count was checked (a v2
    # blob's 'owned' count is bounded only by the header's vertex count).
    from coddyac_batch.errors import CorruptArchiveError
    from coddyac_batch.patches import decode_patch_v2
    from coddyac_batch.varint import put_varint
    blob = bytearray()
    for value in (10 ** 11, 0, 2, 0, 0, 0, 0):  # owned, ghosts, then the five stream lengths
        put_varint(blob, value)
    with targets.memory_bound(len(blob)), pytest.raises(CorruptArchiveError, match="cannot hold"):
        decode_patch_v2(bytes(blob) + b"\0\0", 10 ** 12, 3, "parallelogram", "patch 0")
