"""RigEnv (issue 18, item 3) on the emulated rig over a real socket: Gymnasium's check_env,
NMPC + balancer swings up and holds, the shipped SAC model runs unchanged, the watchdog
after the host is SIGKILLed (from the emulator's log), the limits, CRC errors counted and a
silent device. Real time on a loaded machine: the checks have margins (held at the end, not
zero missed deadlines)."""

import math
import os
import signal
import subprocess
import sys
import time
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import rip_gym
from rip_gym.policies.registry import make_policy
from rip_gym.rig.protocol import RigError

# The emulator starts at rest, and check_env's steps barely move it: a short wait for stillness.
QUICK = {"still_time": 0.1, "still_counts": 4}

HOST = """
import sys, time
import gymnasium as gym
import rip_gym

env = gym.make(rip_gym.RIG_ENV_ID, device=sys.argv[1], still_time=0.1)
env.reset()
for k in range(100_000):
    env.step([0.4 if k % 40 < 20 else -0.4])
    if k == 40:
        print("ready", flush=True)
"""


@pytest.fixture()
def rig(start_rig):
    return start_rig()


def test_check_env_passes(rig):
    env = gym.make(rip_gym.RIG_ENV_ID, device=rig.url, **QUICK)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # check_env reports what is not an outright failure as a warning
            check_env(env.unwrapped)
        assert env.action_space == gym.make(rip_gym.ENV_ID).action_space
        assert env.observation_space == gym.make(rip_gym.ENV_ID).observation_space
    finally:
        env.close()


def run(env, policy, steps):
    """Steps of `policy` from a reset; the observations and the last info."""
    obs, info = env.reset()
    observations = [obs]
    for k in range(steps):
        action, _ = policy.predict(obs, episode_start=np.array([k == 0]))
        obs, _, terminated, truncated, info = env.step(action)
        observations.append(obs)
        assert not terminated, info.get("stop")
    return np.array(observations), info


def test_nmpc_swings_up_and_holds_on_the_emulated_rig(rig, stopped_log):
    env = gym.make(rip_gym.RIG_ENV_ID, device=rig.url, obs_mode="angles", **QUICK)
    policy = make_policy("nmpc", env)
    policy.predict(np.array([0.0, -math.pi / 2, 0.0, 0.0], dtype=np.float32))  # compiled before the clock
    try:
        observations, info = run(env, policy, 600)  # 3 s
    finally:
        env.close()
    assert np.all(np.abs(observations[-100:, 1] - math.pi / 2) < 0.2)  # held for the last 0.5 s
    rows = stopped_log(rig)  # the truth, from the emulator: held over the last 0.5 s before close's torque 0
    end = max(r["t"] for r in rows if r["command"] != 0.0)
    held = [r["theta2"] for r in rows if end - 0.5 < r["t"] <= end]
    off = (np.array(held) - math.pi / 2 + math.pi) % (2 * math.pi) - math.pi
    assert len(held) > 400 and np.all(np.abs(off) < 0.2)
    assert info["missed"] < 300  # a loaded machine misses some (10 to 17 % at load 4 on 2 cores); it holds


def test_the_shipped_sac_model_runs_on_the_rig_unchanged(rig):
    env = gym.make(rip_gym.RIG_ENV_ID, device=rig.url, **QUICK)
    policy = make_policy("sac", env)
    try:
        observations, info = run(env, policy, 100)
    finally:
        env.close()
    assert np.all(np.isfinite(observations)) and all(env.observation_space.contains(o) for o in observations)
    assert 0.0 < info["round_trip"] < 0.1 and info["period"] > 0.0
    paced = gym.make(rip_gym.RIG_ENV_ID, device=rig.url, hold="none", **QUICK)  # the caller paces the loop
    try:
        paced.reset()
        infos = [paced.step(np.zeros(1))[-1] for _ in range(20)]
    finally:
        paced.close()
    # a round trip each, no wait for the period: a loaded machine lengthens the round trips, not
    # the host's time between them
    assert np.median([info["period"] - info["round_trip"] for info in infos]) < 0.005 / 2


def test_the_watchdog_stops_the_torque_when_the_host_is_killed(rig, tmp_path, stopped_log):
    script = tmp_path / "host.py"
    script.write_text(HOST)
    host = subprocess.Popen([sys.executable, str(script), rig.url], stdout=subprocess.PIPE)
    try:
        assert host.stdout.readline() == b"ready\n"
        host.send_signal(signal.SIGKILL)
        killed = time.perf_counter() - rig.origin  # on the emulator's clock
        host.wait(10)
    finally:
        host.kill()
        host.wait()
    time.sleep(0.2)
    rows = stopped_log(rig)
    first_zero = next(r for r in rows if r["t"] > killed and r["torque"] == 0.0)
    assert int(first_zero["flags"]) & 1  # the watchdog's
    # within watchdog_ms + one period of the host's last command reaching the emulator, which on a
    # loaded machine comes as late as the emulator's ticks then ran
    late = max(r["lateness"] for r in rows if killed - 0.002 <= r["t"] <= first_zero["t"])
    assert first_zero["t"] - killed <= 0.05 + 0.005 + late


def test_limits_end_the_episode_with_torque_0_and_the_reason(rig):
    env = gym.make(rip_gym.RIG_ENV_ID, device=rig.url, arm_limit=0.2, **QUICK)
    try:
        env.reset()
        for _ in range(400):
            _, _, terminated, _, info = env.step(np.ones(1))
            if terminated:
                break
        assert terminated and info["stop"].startswith("arm angle") and "beyond arm_limit 0.2" in info["stop"]
        device = env.unwrapped.device
        sent = device.read()  # answered after the torque 0 the end sent: a tick after it applies it
        deadline = time.perf_counter() + 10.0
        while (applied := device.read()).device_us <= sent.device_us:
            assert time.perf_counter() < deadline, "the emulator did not tick in 10 s"
        assert applied.torque == 0.0
        obs, _ = env.reset(options={"zero": False})  # the arm stays where it stopped: not zeroed
        assert abs(math.atan2(obs[1], obs[0])) > 0.1
    finally:
        env.close()


def test_crc_errors_are_counted_and_a_silent_device_raises(start_rig):
    rig = start_rig(corrupt=0.05, seed=2)
    env = gym.make(rip_gym.RIG_ENV_ID, device=rig.url, **QUICK)
    try:
        env.reset()
        for _ in range(200):
            *_, info = env.step(np.zeros(1))
        assert info["bad_crc"] > 0
        os.kill(rig.process.pid, signal.SIGSTOP)
        start = time.perf_counter()
        with pytest.raises(RigError, match="did not answer for 50 ms: torque 0 sent"):
            env.step(np.zeros(1))
        assert time.perf_counter() - start < 0.5
    finally:
        os.kill(rig.process.pid, signal.SIGCONT)
        env.close()


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match="velocity_estimator 'exact' for a rig; allowed: washout, euler"):
        gym.make(rip_gym.RIG_ENV_ID, device="socket://127.0.0.1:9", velocity_estimator="exact")
    with pytest.raises(ValueError, match="unknown hold 'sleep'; allowed: spin, none"):
        gym.make(rip_gym.RIG_ENV_ID, device="socket://127.0.0.1:9", hold="sleep")
    with pytest.raises(ValueError, match="no device for 'tcp://x:1'"):
        gym.make(rip_gym.RIG_ENV_ID, device="tcp://x:1")
