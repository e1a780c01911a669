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
        for rig in running:  # all told at once: each writes its log and exits beside the others
            if rig.process.poll() is None:
                rig.process.terminate()
        for rig in running:
            rig.stop()


def _ticked_past_now(rig):
    """Return once a running emulator has ticked after what was sent to it before: a frame it
    answers (a STATE, or its refusal while a host holds it) proves a loop of it read what came
    before, and one answered a tick later, a tick after that. A sleep promises neither on a
    loaded machine, and a rig stopped before that tick logs no effect of a host's last word."""
    import socket
    import time

    from rip_gym.rig import protocol

    host, _, port = rig.url.removeprefix("socket://").rpartition(":")
    for _ in range(2):
        with socket.create_connection((host, int(port)), timeout=5.0) as sock:
            sock.sendall(protocol.encode(protocol.Message.PING, 1))
            try:
                sock.recv(200)
            except TimeoutError:  # a rig that loses frames lost this one: the other proves it ran
                pass
        time.sleep(0.002)


@pytest.fixture()
def stopped_log():
    """``stopped_log(rig)``: stop an emulator once it has ticked past now, and its log's rows,
    each a dict of floats by column."""
    from rip_gym.rig.emulator import read_log

    def rows(rig):
        if rig.process.poll() is None:
            _ticked_past_now(rig)
        rig.stop()
        columns = read_log(rig.log)
        return [dict(zip(columns, values)) for values in zip(*columns.values())]

    return rows
