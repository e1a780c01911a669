"""``experiments.path_delay`` (issue 18, item 5): the rig's path has a delay, measured on the
emulator's log, and the env given the rig's torques with those delays replays the rig exactly,
and without them does not. The replay holds each torque as long as the rig held it, so a deadline
a loaded host missed is replayed as it happened: the claims hold at any load. (One delay for all
the steps, their median, replayed 14 of 15 quiet runs nearer than no delay: the steps' delays
are a mix of whole ticks, and the swing is sensitive to where each falls. docs/rigs.md has its
figures; the test asserts what holds in every run.)"""

import math

import numpy as np
import pytest

from experiments import path_delay


def test_the_fitted_delay_replays_the_rig_nearer_than_no_delay(tmp_path, capsys):
    result = path_delay.main(["--out", str(tmp_path)])  # its 0.3 s
    out = capsys.readouterr().out
    assert (tmp_path / "path_delay.png").stat().st_size > 0
    assert "its torque first differs from the rig's at step" in out
    errors, delays, median = result["errors"], result["delays"], result["median"]
    found = delays[delays >= 0]
    # A torque acts at a tick after the reading it answers: the path has a delay, at any load.
    # A command the next one overtook before a tick of the rig's is never applied (-1); how many
    # is the load's, and the exact replay below, which leaves them out, shows that none acted.
    assert found.size > 0 and found.min() >= 1, (delays, out)
    assert found.min() <= median <= found.max()
    # the measurement is the path's: each step's delay replays the rig exactly, no delay does not
    assert errors["env, each step's measured delay"] == 0.0, out
    assert errors["env, delay 0 ms"] > 0.0, out


@pytest.mark.parametrize("ticks", [0, 2, 7])
def test_a_replay_at_the_rig_times_of_a_kept_period_is_the_env_with_that_action_delay(ticks):
    # the truth of the 1 ms replay: the env's own 5 ms steps, with its action_delay
    actions = np.random.default_rng(5).uniform(-1.0, 1.0, 30).astype(np.float32)
    run = {"ticks": np.arange(31) * round(path_delay.DT / path_delay.TICK), "actions": actions}
    at_ticks = path_delay.at_rig_times(run, ticks)["theta2"]
    env = path_delay.in_simulation(path_delay.replay(actions), 30, ticks * path_delay.TICK)["theta2"]
    assert np.array_equal(at_ticks, env)
    assert np.ptp(env) > 0.1  # the torques moved the pendulum


@pytest.mark.parametrize("delay", [0.0, 0.0025])
def test_a_replay_on_the_env_is_the_run_it_replays(delay):
    run = path_delay.in_simulation(path_delay.nmpc, 30, delay)
    again = path_delay.in_simulation(path_delay.replay(run["actions"]), 30, delay)
    assert path_delay.rms(again["theta2"], run["theta2"]) == 0.0
