"""Safe resets (issue 29, item 3): the rest law brings a swinging or spinning pendulum to rest
with the arm back at its zero, on the simulated env within the goal's 3 s, and ``RigEnv.reset``
uses it on the emulated rig; a reset that cannot come to rest says the state it reached."""

import math
import time

import gymnasium as gym
import numpy as np
import pytest

import rip_gym
from rip_gym.model.angles import wrap
from rip_gym.model.params import get_params
from rip_gym.rig.emulator import read_log
from rip_gym.rig.env import RigEnv
from rip_gym.rig.protocol import RigError
from rip_gym.rig.rest import rest_law


def at_rest(state):
    """Issue 29's rest: the pendulum below 0.05 rad/s, the arm within 0.2 rad of its zero, and still."""
    return abs(state[3]) < 0.05 and abs(state[0]) < 0.2 and abs(state[2]) < 0.05


def time_to_rest(speed, seed, seconds=4.0, arm=(1.0, 2.0)):
    """Seconds until the simulated env's true state is at rest for good under the rest law fed
    the env's own measurements (1024-count encoders, washout velocities), from the bottom at
    `speed` rad/s, the arm within ±arm[0] rad at ±arm[1] rad/s."""
    env = gym.make(rip_gym.ENV_ID, obs_mode="angles", max_episode_steps=2000)
    law = rest_law(get_params("default"), env.unwrapped.dt, 0.45)
    rng = np.random.default_rng(seed)
    start = [rng.uniform(-arm[0], arm[0]), -math.pi / 2 + rng.uniform(-0.3, 0.3), rng.uniform(-arm[1], arm[1]),
             speed * rng.choice([-1, 1])]  # fmt: skip
    obs, _ = env.reset(seed=seed, options={"state": start})
    arm, rested = start[0], None  # the arm's angle unwrapped, as a rig's counts give it
    for n in range(int(seconds / env.unwrapped.dt)):
        arm += float(wrap(obs[0] - arm))
        obs, _, _, _, info = env.step(np.array([law([arm, *obs[1:4]]) / 0.45], dtype=np.float32))
        rested = (rested or (n + 1) * env.unwrapped.dt) if at_rest(info["state"]) else None
    return math.inf if rested is None else rested


@pytest.mark.parametrize("speed", [10.0, 25.0])
def test_the_rest_law_stops_a_swing_and_a_spin_within_3_s_in_simulation(speed):
    times = [time_to_rest(speed, seed) for seed in range(20)]
    assert max(times) <= 3.0, times


def test_the_rest_law_brings_back_an_arm_a_turn_away_and_turning_fast():
    """The arm within ±8 rad at ±16 rad/s, the pendulum spinning at 40 rad/s: the arm's terms
    keep half the torque, so it comes home (3.02 s at most of 20 in the run that set this bound)."""
    times = [time_to_rest(40.0, seed, seconds=6.0, arm=(8.0, 16.0)) for seed in range(20)]
    assert max(times) <= 4.0, times


def test_the_rest_laws_torque_is_saturated_zero_at_rest_and_the_same_a_turn_away():
    law = rest_law(get_params("default"), 0.005, 0.3)
    assert law(np.array([0.0, -math.pi / 2, 0.0, 0.0])) == 0.0
    assert abs(law(np.array([0.0, -math.pi / 2, 0.0, 25.0]))) == 0.15  # the energy law's half
    assert law(np.array([-3.0, -math.pi / 2, 0.0, 25.0])) == 0.3  # and the arm's
    assert law(np.array([1.0, -math.pi / 2, 0.0, 0.0])) < 0.0  # the arm pulled back to its zero
    turned = np.array([0.3, -math.pi / 2 + 2 * math.pi, 0.1, 0.2])  # hanging, a turn away: as counts unwrap it
    assert law(turned) == law(turned - [0.0, 2 * math.pi, 0.0, 0.0])


def test_a_reset_on_the_emulated_rig_brings_a_swing_to_rest(start_rig):
    """The second reset, after the pendulum was pumped over the top, ends with the arm near where the
    first reset zeroed it, and the pendulum, once the reset's torque 0 is on, swinging no more
    than the reset's still_counts (1) and a count allow: a swing of 2 counts at its natural
    frequency √(m2 g lc2 / m22) is 0.16 rad/s at most (the emulator's true state, from its log).
    Its last still window is one of torque 0: the law's last torque switched off, the arm stops
    on its friction and can hand the pendulum a count or two more (0.24 rad/s after a window
    under the law's torque, in a loaded run)."""
    rig = start_rig()
    env = RigEnv(rig.url, watchdog=1.0, still_time=0.3, still_timeout=20.0)
    try:
        env.reset()
        swinging = np.zeros(4)
        for _ in range(1000):  # pumped (full torque, the energy's way) until it went over the top
            pump = 1.0 if swinging[3] * math.sin(swinging[1]) >= 0.0 else -1.0
            swinging = env.step(np.array([pump]))[-1]["measured"]
            if abs(swinging[1] + math.pi / 2) > 1.5 * math.pi:
                break
        done = env.reset()[1]["device_us"] * 1e-6
        time.sleep(0.4)
    finally:
        env.close()
    rig.stop()
    log = read_log(rig.log)
    assert abs(swinging[1] + math.pi / 2) > 1.5 * math.pi  # it went over the top: hanging is a turn away
    assert np.abs(log["torque"][log["t"] < done]).max() > 0.0  # the rest law acted
    assert abs(log["theta1"][np.searchsorted(log["t"], done) - 1]) < 0.2  # back near the first zero
    after = (log["t"] > done + 0.1) & (log["t"] < done + 0.35)
    p = get_params("default")
    natural = math.sqrt(p.m2 * p.g * p.lc2 / (p.m2 * p.lc2**2 + p.I11_2))
    speeds = np.diff(log["theta2"][after]) / np.diff(log["t"][after])
    assert np.abs(speeds).max() < 2 * (2 * math.pi / 1024) * natural


def test_a_reset_that_cannot_come_to_rest_says_the_state_it_reached(start_rig):
    env = RigEnv(start_rig().url, still_time=0.5, still_timeout=0.2)
    with pytest.raises(RigError, match=r"did not come to rest within still_timeout = 0.2 s .*reached θ1, θ2"):
        env.reset()
    env.close()


def test_an_unknown_rest_is_refused():
    with pytest.raises(ValueError, match="unknown rest 'nope'; allowed: control, wait"):
        RigEnv("socket://127.0.0.1:1", rest="nope")
