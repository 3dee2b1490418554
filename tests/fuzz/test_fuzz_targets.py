"""Every decoder's fuzz target (fuzz/targets.py) under Hypothesis: mutated seeds from the golden
fixtures and encoded generated meshes, then the inputs that once found bugs.

Any input must decode or raise CoddyacError, within the memory bound of fuzz.targets.memory_bound;
what decodes has the shape it was asked for. ``make fuzz TARGET=name`` runs the same targets under
atheris; the inputs they found bugs with are in regressions/<target>/.
"""

import pytest
from hypothesis import given, settings

from fuzz import targets
from fuzz.corpus import archive_seeds, regressions, seeds
from fuzz.strategies import fuzz_inputs

#: Hypothesis examples per target: fewer where one decode is slow (a patch, a whole archive).
EXAMPLES = {"connectivity": 400, "clers": 400, "vertex_order": 400, "ints": 400, "symbols": 400,
            "columns": 400, "patch_blob": 250, "archive": 120, "polygons": 300}
assert set(EXAMPLES) == set(targets.TARGETS)


def _any_input_test(target: str):
    @settings(max_examples=EXAMPLES[target])
    @given(fuzz_inputs(target))
    def test(data):
        targets.TARGETS[target](data)
    test.__name__ = f"test_any_{target}_input_decodes_or_is_refused"
    return test


for _target in EXAMPLES:
    globals()[f"test_any_{_target}_input_decodes_or_is_refused"] = _any_input_test(_target)

REGRESSIONS = [(target, name, data) for target in EXAMPLES for name, data in regressions(target)]


@pytest.mark.parametrize("target, name, data", REGRESSIONS, ids=[f"{t}/{n}" for t, n, _ in REGRESSIONS])
def test_inputs_that_found_bugs(target, name, data):
    targets.TARGETS[target](data)


@pytest.mark.parametrize("target", sorted(EXAMPLES))
def test_every_seed_decodes(target, monkeypatch):
    # A seed its decoder refuses would only ever fuzz the first checks: make refusals fail. Of a
    # golden archive, one part of each kind: the parts of a kind are written alike.
    monkeypatch.setattr(targets, "CoddyacError", type("NeverRaised", (Exception,), {}))
    for seed in archive_seeds(one_per_kind=True) if target == "archive" else seeds(target):
        targets.TARGETS[target](seed)


def test_a_v2_id_count_beyond_its_stream_is_refused_before_allocating():
    # Found in review: a context per declared id was built before the count was checked (a v2
    # blob's 'owned' count is bounded only by the header's vertex count).
    from coddyac_batch.codec.readers import v2
    from coddyac_batch.common.varint import put_varint
    from coddyac_batch.errors import CorruptArchiveError
    blob = bytearray()
    for value in (10 ** 11, 0, 2, 0, 0, 0, 0):  # owned, ghosts, then the five stream lengths
        put_varint(blob, value)
    with targets.memory_bound(len(blob)), pytest.raises(CorruptArchiveError, match="cannot hold"):
        v2.decode_patch(bytes(blob) + b"\0\0", 10 ** 12, 3, "parallelogram", "patch 0")
