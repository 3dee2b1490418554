"""Fuzzing the symbol-stream decoder (``decode_symbols``) at every alphabet and context order.

Any input must decode or raise CoddyacError, within the memory bound of fuzz.targets.memory_bound;
what decodes has the length asked for and no symbol outside the alphabet. ``make fuzz
TARGET=symbols`` runs the same target (fuzz/targets.py) under atheris; the inputs it found bugs with
are in regressions/symbols/.
"""

import pytest
from hypothesis import given, settings

from fuzz import targets
from fuzz.corpus import regressions, seeds
from fuzz.strategies import fuzz_inputs

TARGET = "symbols"


@settings(max_examples=400)
@given(fuzz_inputs(TARGET))
def test_any_input_decodes_or_is_refused(data):
    targets.fuzz_symbols(data)


@pytest.mark.parametrize("name,data", regressions(TARGET), ids=[name for name, _ in regressions(TARGET)])
def test_inputs_that_found_bugs(name, data):
    targets.fuzz_symbols(data)


def test_every_seed_decodes(monkeypatch):
    # A seed its decoder refuses would only ever fuzz the first checks: make refusals fail.
    monkeypatch.setattr(targets, "CoddyacError", type("NeverRaised", (Exception,), {}))
    for seed in seeds(TARGET):
        targets.fuzz_symbols(seed)
