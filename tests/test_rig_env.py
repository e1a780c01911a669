"""RigEnv (issue 18, item 3) on the emulated rig over a real socket: Gymnasium's check_env,
NMPC + balancer swings up and holds, the shipped SAC model runs unchanged, the watchdog
after the host is SIGKILLed (from the emulator's log), the limits, CRC errors counted and a
silent device; every failure to open, a refusal and a device that dies raise RigError in the
device's words (issue 27), the device's watchdog ends an episode, the host's model of the rig. Real time on a loaded machine: the checks have margins (held at the end, not
zero missed deadlines)."""

import contextlib
import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import rip_gym
from rip_gym.model.params import get_params
from rip_gym.policies.registry import make_policy
from rip_gym.rig.device import Device, DeviceConfig, Reading
from rip_gym.rig.env import WRAP, RigEnv
from rip_gym.rig.protocol import Flag, Message, Parser, RigError, decode_command, encode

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


def upright_offsets(rows, seconds):
    """The pendulum's true angle from upright (rad) over the last `seconds` before close's torque 0."""
    end = max(r["t"] for r in rows if r["command"] != 0.0)
    held = np.array([r["theta2"] for r in rows if end - seconds < r["t"] <= end])
    return (held - math.pi / 2 + math.pi) % (2 * math.pi) - math.pi


def test_the_shipped_sac_model_runs_on_the_rig_unchanged(rig, stopped_log):
    """The model made for the simulated env acts the same on the rig's observations, and on the
    emulated rig it swings up and holds as in simulation (upright from 0.5 s in 6 of 6 runs,
    within 0.36 rad over the last 1 s of 2 at load average 7; a fall leaves 0.5 rad in 0.3 s)."""
    env = gym.make(rip_gym.RIG_ENV_ID, device=rig.url, **QUICK)
    policy = make_policy("sac", env)
    try:
        observations, info = run(env, policy, 400)
    finally:
        env.close()
    assert np.all(np.isfinite(observations)) and all(env.observation_space.contains(o) for o in observations)
    simulated = make_policy("sac", gym.make(rip_gym.ENV_ID))
    assert np.array_equal(simulated.predict(observations)[0], policy.predict(observations)[0])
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
    off = upright_offsets(stopped_log(rig), 1.0)  # the paced run commands 0: the model's last is the end
    assert len(off) > 800 and np.all(np.abs(off) < 0.5)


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
    # rest="wait": the rest law would bring the arm back to its zero, and the last reset shows it kept
    env = gym.make(rip_gym.RIG_ENV_ID, device=rig.url, arm_limit=0.2, rest="wait", **QUICK)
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


def nearest_rows(rows, device_us):
    """The emulator's log rows of the ticks whose samples the readings at `device_us` were."""
    t = np.array([r["t"] for r in rows])
    return [rows[int(np.argmin(np.abs(t - us * 1e-6)))] for us in device_us]


def test_the_arms_and_the_pendulums_counts_per_revolution_are_each_their_own(start_rig, stopped_log):
    """Encoders of 2048 and 500 counts: the angles the env measured are the emulator's true ones
    at the ticks sampled, within two counts of each, as the arm swings the pendulum."""
    counts = (2048, 500)
    rig = start_rig(env={"encoder_counts": counts})
    env = gym.make(rip_gym.RIG_ENV_ID, device=rig.url, encoder_counts=counts, obs_mode="angles", **QUICK)
    try:
        env.reset()
        steps = [env.step([0.4 if k % 40 < 20 else -0.4])[-1] for k in range(160)]
    finally:
        env.close()
    measured = np.array([info["measured"][:2] for info in steps])
    rows = nearest_rows(stopped_log(rig), [info["device_us"] for info in steps])
    truth = np.array([[r["theta1"], r["theta2"]] for r in rows])
    assert np.ptp(truth, axis=0).min() > 0.2  # both joints moved
    assert np.all(np.abs(measured - truth) <= 2 * 2 * math.pi / np.array(counts))


class Playback(Device):
    """A device that plays a recording back: at rest at `rest` until its encoders are zeroed,
    then the readings given, one a read; the torques it is sent are kept."""

    def __init__(self, rest, readings):
        super().__init__(DeviceConfig())
        self.rest, self.readings, self.torques, self.playing = rest, iter(readings), [], False

    def _open(self):
        pass

    def read(self):
        return next(self.readings) if self.playing else self.rest

    def write(self, torque):
        self.torques.append(torque)

    def zero_encoders(self):
        self.playing = True
        return self.rest

    def _close(self):
        pass


def test_the_velocity_is_taken_over_the_device_clock_across_its_wrap():
    """The device's µs clock wraps at 2³² (every 71.6 minutes): the arm's counts 0, 10, 30, 60, 100
    at 5 ms apart, the clock wrapping between the second and third, are 10, 20, 30, 40 counts a
    period, each step's Euler estimate."""
    start = WRAP - 7_000
    stamps = [(start + 5_000 * k) % WRAP for k in range(5)]
    arm = [0, 10, 30, 60, 100]
    readings = [Reading(us, (c, 0), 0.0, Flag(0), 0.0) for us, c in zip(stamps, arm)]
    device = Playback(readings[0], readings[1:])
    env = RigEnv(device, velocity_estimator="euler", hold="none", still_time=0.001)
    env.reset()
    speeds = [env.step(np.zeros(1))[-1]["measured"][2] for _ in range(4)]
    env.close()
    assert stamps[2] < stamps[1]  # the wrap
    assert speeds == pytest.approx(np.diff(arm) * (2 * math.pi / 1024) / 0.005)


def test_a_still_time_shorter_than_a_period_is_a_rest_of_two_readings():
    rest = Reading(0, (0, 0), 0.0, Flag(0), 0.0)
    env = RigEnv(Playback(rest, []), still_time=0.001, still_timeout=1.0)
    try:
        env.reset()  # readings 5 ms apart: the window holds two
    finally:
        env.close()
    assert env.device.playing and env.device.torques == [0.0] * len(env.device.torques) != []


def test_a_missed_deadline_is_counted_and_the_periods_start_anew_from_it(rig):
    """The caller stalls 4 periods before a step, three times: that step counts a miss, reads at
    once, and the next periods are laid from it: the k-th step after returns no sooner than k
    periods after the late step was called (the grid kept, they would come back to back to catch
    up). Lower bounds only: a loaded machine can miss more, never less."""
    dt = 0.005
    env = gym.make(rip_gym.RIG_ENV_ID, device=rig.url, watchdog=1.0, **QUICK)
    try:
        env.reset()
        for _ in range(3):
            before = env.step(np.zeros(1))[-1]["missed"]
            time.sleep(4 * dt)
            called = time.perf_counter()
            assert env.step(np.zeros(1))[-1]["missed"] >= before + 1
            for k in (1, 2):
                env.step(np.zeros(1))
                assert time.perf_counter() >= called + k * dt
        assert env.reset()[1]["missed"] == 0  # counted per episode
    finally:
        env.close()
# Issue 27, item 1: every way in that fails raises RigError with the device's own words.


def listener(answer):
    """A peer on loopback that is not a rig: it answers the host's first bytes with `answer`
    (as a web server does; pyserial throws away what comes before it has opened the port) and
    keeps what the host sends."""
    server = socket.create_server(("127.0.0.1", 0))
    received = bytearray()

    def serve():
        conn, _ = server.accept()
        conn.settimeout(5.0)
        with contextlib.suppress(OSError):
            while data := conn.recv(4096):
                if not received:
                    conn.sendall(answer)
                received.extend(data)
        conn.close()

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    return f"socket://127.0.0.1:{server.getsockname()[1]}", received, thread


@pytest.mark.parametrize(
    "device, words",
    [
        ("socket://127.0.0.1:1", "Connection refused"),
        ("serial:///dev/rip-gym-no-such-port", "No such file or directory"),
    ],
)
def test_a_device_that_cannot_be_opened_raises_rig_error(device, words):
    env = gym.make(rip_gym.RIG_ENV_ID, device=device)
    with pytest.raises(RigError, match=words):
        env.reset()
    env.close()


def test_a_peer_that_is_not_a_rig_is_quoted_and_sent_torque_0():
    url, received, thread = listener(b"HTTP/1.1 400 Bad Request\r\n")
    env = gym.make(rip_gym.RIG_ENV_ID, device=url)
    with pytest.raises(RigError, match="did not answer for 2000 ms.*it said: 'HTTP/1.1 400 Bad Request'"):
        env.reset()
    env.close()
    thread.join(10)
    kinds = [f.kind for f in Parser().feed(bytes(received))]
    pings = kinds.index(Message.COMMAND)
    assert pings > 10 and set(kinds[:pings]) == {Message.PING}  # asked again each period, then torque 0:
    assert [decode_command(f) for f in Parser().feed(bytes(received))[pings:]] == [0.0] * (len(kinds) - pings)


def test_an_emulator_serving_another_host_says_so(rig):
    host = socket.create_connection(rig.url.removeprefix("socket://").split(":"))
    try:
        host.sendall(encode(Message.PING, 1))
        host.recv(64)  # it answers: this host has control
        env = gym.make(rip_gym.RIG_ENV_ID, device=rig.url)
        with pytest.raises(RigError, match="it said: 'rip-gym emulator: refused: another host controls this rig'"):
            env.reset()
        env.close()
    finally:
        host.close()


def test_a_refused_configuration_raises_and_a_retry_reopens(rig):
    env = gym.make(rip_gym.RIG_ENV_ID, device=rig.url, encoder_counts=(1024, 2048), **QUICK)
    with pytest.raises(RigError, match=r"refused the configuration .*counts_per_rev=\(1024, 2048\)"):
        env.reset()
    env.close()
    env = gym.make(rip_gym.RIG_ENV_ID, device=rig.url, **QUICK)  # the emulator serves the next host
    try:
        assert env.reset()[1]["measured"][:2] == pytest.approx([0.0, -math.pi / 2])
    finally:
        env.close()


@pytest.mark.parametrize("when", ["before the reset", "in the reset", "in a step"])
def test_a_device_that_dies_raises_rig_error(start_rig, when):
    rig = start_rig()
    env = gym.make(rip_gym.RIG_ENV_ID, device=rig.url, still_time=1.0 if when == "in the reset" else 0.1)
    try:
        if when == "before the reset":
            rig.stop()
            with pytest.raises(RigError, match="Connection refused"):
                env.reset()
            return
        if when == "in the reset":
            threading.Timer(0.3, rig.process.kill).start()
            with pytest.raises(RigError, match="is gone|did not answer"):
                env.reset()
            return
        env.reset()
        rig.process.kill()
        rig.process.wait()
        with pytest.raises(RigError, match="is gone|did not answer|cannot write"):
            for _ in range(50):
                env.step(np.zeros(1))
    finally:
        env.close()  # a dead device's close raises nothing


def test_unknown_reset_options_are_refused_as_the_simulated_env_refuses_them():
    rig = gym.make(rip_gym.RIG_ENV_ID, device="socket://127.0.0.1:1")
    with pytest.raises(ValueError, match=r"unknown reset option 'zer0'; allowed: \['zero'\]"):
        rig.reset(options={"zer0": False})  # refused before the device is opened
    with pytest.raises(ValueError, match=r"unknown reset option 'zero'; allowed: \['state'\]"):
        gym.make(rip_gym.ENV_ID).reset(options={"zero": False})


def test_the_devices_watchdog_ends_the_episode_with_its_reason(rig):
    # a watchdog shorter than the period: the device stops the torque before every reading
    env = gym.make(rip_gym.RIG_ENV_ID, device=rig.url, watchdog=0.001, **QUICK)
    try:
        env.reset()
        for _ in range(200):  # a loaded emulator may answer before its tick sees the watchdog
            _, _, terminated, _, info = env.step(np.full(1, 0.2))
            if terminated:
                break
    finally:
        env.close()
    assert terminated and info["flags"] & Flag.WATCHDOG
    assert info["stop"] == "the device's watchdog: no command for 1 ms, torque 0"


def test_the_simulated_kwargs_are_the_hosts_model_not_the_rigs_truth(start_rig):
    rig = start_rig(env={"params": {"m2": 0.06}})  # the emulator's truth, hidden from the host
    env = gym.make(rip_gym.RIG_ENV_ID, device=rig.url, params={"m2": 0.05}, encoder_counts=(2048, 1024),
                   obs_mode="angles", **QUICK)  # fmt: skip
    twin = gym.make(rip_gym.ENV_ID, **env.unwrapped.simulated_kwargs())
    assert twin.unwrapped.params.m2 == 0.05 == env.unwrapped.params.m2
    assert twin.unwrapped.sim.encoder_counts == (2048, 1024) and twin.observation_space == env.observation_space
    assert gym.make(rip_gym.RIG_ENV_ID, device=rig.url).unwrapped.params == get_params("default")
