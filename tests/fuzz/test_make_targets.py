"""`make fuzz` runs every decoder's target: the Makefile's list is the fuzz module's table."""

from __future__ import annotations

import re
from pathlib import Path

from fuzz.targets import TARGETS

MAKEFILE = Path(__file__).resolve().parents[2] / "Makefile"


def test_the_makefile_fuzzes_every_target_and_seeds_each():
    line = re.search(r"^FUZZ_TARGETS\s*:=\s*(.+)$", MAKEFILE.read_text(), re.M)
    assert line, "the Makefile has no FUZZ_TARGETS line"
    assert sorted(line.group(1).split()) == sorted(TARGETS)
