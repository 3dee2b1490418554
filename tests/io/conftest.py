"""Fixtures of the io tests."""

from __future__ import annotations

import pytest

from coddyac_batch.io import Animation
from tests.io._io_helpers import messy_animation


@pytest.fixture
def messy() -> Animation:
    """See :func:`_io_helpers.messy_animation`."""
    return messy_animation()
