"""Fuzzing the EdgeBreaker traversal (``decode_connectivity`` of any CLERS string and side ints, coded
so that the entropy layer accepts them: what reaches the numba kernels).

Any input must decode or raise CoddyacError, within the memory bound of fuzz.targets.memory_bound;
what decodes is checked: faces and prediction triples within the decoded vertices, no dummy in a
face, the face count of the header. ``make fuzz TARGET=clers`` runs the same target
(fuzz/targets.py) under atheris; the inputs it found bugs with are in regressions/clers/.
"""

import pytest
from hypothesis import given, settings

from fuzz import targets
from fuzz.corpus import regressions, seeds
from fuzz.strategies import fuzz_inputs

TARGET = "clers"


@settings(max_examples=400)
@given(fuzz_inputs(TARGET))
def test_any_input_decodes_or_is_refused(data):
    targets.fuzz_clers(data)


@pytest.mark.parametrize("name,data", regressions(TARGET), ids=[name for name, _ in regressions(TARGET)])
def test_inputs_that_found_bugs(name, data):
    targets.fuzz_clers(data)


def test_every_seed_decodes(monkeypatch):
    # A seed its decoder refuses would only ever fuzz the first checks: make refusals fail.
    monkeypatch.setattr(targets, "CoddyacError", type("NeverRaised", (Exception,), {}))
    for seed in seeds(TARGET):
        targets.fuzz_clers(seed)
