"""Shared test configuration: Hypothesis profiles and the sample animation."""

from __future__ import annotations

import os

import pytest
from hypothesis import HealthCheck, settings

settings.register_profile("ci", derandomize=True, deadline=None, max_examples=40,
                          suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("dev", deadline=None, max_examples=40,
                          suppress_health_check=[HealthCheck.too_slow])
settings.load_profile("ci" if os.environ.get("CI") else "dev")



@pytest.fixture
def sample():
    from coddyac_batch.testing.sample import sample_animation
    return sample_animation(24)
