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


@pytest.fixture()
def start_rig(tmp_path):
    """Start emulated rigs in subprocesses (``start_rig(**settings)``, a log in tmp_path unless
    given); every one is stopped when the test ends, however it ends."""
    from rip_gym.rig.emulator import start_emulator

    running = []

    def start(**settings):
        settings.setdefault("log", str(tmp_path / f"emulator{len(running)}.csv"))
        running.append(start_emulator(**settings))
        return running[-1]

    try:
        yield start
    finally:
        for rig in running:
            rig.stop()


@pytest.fixture()
def stopped_log():
    """``stopped_log(rig)``: stop an emulator, and its log's rows, each a dict of floats by column."""
    from rip_gym.rig.emulator import read_log

    def rows(rig):
        rig.stop()
        columns = read_log(rig.log)
        return [dict(zip(columns, values)) for values in zip(*columns.values())]

    return rows
