"""Fixtures shared by the test files."""

import pytest

from rip_gym.policies import registry


@pytest.fixture()
def clean_registry():
    """The policy registry, restored after the test to what it held before (entry points included)."""
    registry.policy_names()  # discover the entry points first, so that they are saved too
    saved = dict(registry._REGISTRY)
    yield registry
    registry._REGISTRY.clear()
    registry._REGISTRY.update(saved)
