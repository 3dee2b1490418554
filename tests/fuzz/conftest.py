"""The fuzz tests run with tracemalloc on, so that every target checks its memory bound
(fuzz.targets.memory_bound); garbage coefficients overflow on purpose, so numpy's overflow
warnings are not reported."""

from __future__ import annotations

import tracemalloc
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent


@pytest.fixture(autouse=True, scope="module")
def _traced_memory():
    started = not tracemalloc.is_tracing()
    if started:
        tracemalloc.start()
    yield
    if started:
        tracemalloc.stop()


def pytest_collection_modifyitems(items):
    for item in items:
        if Path(item.path).resolve().is_relative_to(HERE):
            item.add_marker(pytest.mark.filterwarnings("ignore::RuntimeWarning"))
