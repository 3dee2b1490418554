"""Fuzzing whole archive directories: a golden archive with one part replaced (a file as it is, or the
header, a stream or a patch blob rewritten with their checksums made right so that the change
reaches the decoders), read, decoded and inspected.

Any input must decode or raise CoddyacError, within the memory bound of fuzz.targets.memory_bound;
what decodes has the header's shape. ``make fuzz TARGET=archive`` runs the same target
(fuzz/targets.py) under atheris; the inputs it found bugs with are in regressions/archive/.
"""

import pytest
from hypothesis import given, settings

from fuzz import targets
from fuzz.corpus import archive_seeds, regressions
from fuzz.strategies import fuzz_inputs

TARGET = "archive"


@settings(max_examples=120)
@given(fuzz_inputs(TARGET))
def test_any_input_decodes_or_is_refused(data):
    targets.fuzz_archive(data)


@pytest.mark.parametrize("name,data", regressions(TARGET), ids=[name for name, _ in regressions(TARGET)])
def test_inputs_that_found_bugs(name, data):
    targets.fuzz_archive(data)


def test_every_seed_decodes(monkeypatch):
    # A seed its decoder refuses would only ever fuzz the first checks: make refusals fail.
    # One part of each kind per archive: the parts of a kind are written alike.
    monkeypatch.setattr(targets, "CoddyacError", type("NeverRaised", (Exception,), {}))
    for seed in archive_seeds(one_per_kind=True):
        targets.fuzz_archive(seed)
