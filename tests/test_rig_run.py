"""``rip-gym run`` (issue 18, item 4) on the emulated rig: the run logged as identify reads it,
the timing report, and Ctrl-C: torque 0 on the rig within a period, exit 130, the log kept; every
listed policy runs on the emulated rig, a rig that cannot be opened or dies is one line and exit 2,
a safety stop exit 3, a row's torque the one applied after its sample (issue 27)."""

import inspect
import math
import os
import signal
import socket
import subprocess
import sys
import time

import gymnasium as gym
import minari  # the test extra installs it
import numpy as np
import pytest

from ilc.learning import env_config
from rip_gym import ENV_ID, RIG_ENV_ID
from rip_gym.cli.main import main
from rip_gym.cli.run import SAFETY_STOP, steps_of
from rip_gym.identification.runs import read_csv
from rip_gym.policies.base import PolicyUnavailable
from rip_gym.policies.registry import make_policy, policy_names
from rip_gym.rig.emulator import start_emulator
from rip_gym.rig.env import RigEnv
from rip_gym.rig.protocol import Flag, Message, RigError, encode
from said import said_lines
from terminal import default_sigint


def rip_gym(*args, **kwargs):
    return subprocess.Popen([sys.executable, "-m", "rip_gym.cli.main", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, preexec_fn=default_sigint, **kwargs)  # fmt: skip


def minari_here(tmp_path):
    return {**os.environ, "MINARI_DATASETS_PATH": str(tmp_path / "minari")}


def test_a_run_is_logged_as_identify_reads_it_and_as_a_minari_dataset(start_rig, tmp_path, monkeypatch):
    rig = start_rig()
    process = rip_gym("run", "nmpc", "--device", rig.url, "--seconds", "1.5", "--out", str(tmp_path / "out"),
                      "--rig-arg", "still_time=0.1", "--minari", "rig/nmpc-v0", env=minari_here(tmp_path))  # fmt: skip
    out, err = process.communicate(timeout=120)
    assert process.returncode == 0, err
    run = read_csv(tmp_path / "out" / "run.csv")  # as identify reads it
    assert len(run) == 300 and run.settings["policy"] == "nmpc"
    assert (run.theta1[0], run.theta2[0]) == pytest.approx((0.0, -math.pi / 2), abs=0.02)  # from the zero
    header, first = (tmp_path / "out" / "run.csv").read_text().splitlines()[2:4]
    assert header == "t,u,theta1,theta2,device_us,flags" and float(first.split(",")[4]) > 0
    for line in ("period (ms): p50", "round trip (ms): p50", "deadline misses:", "policy compute (ms): p50"):
        assert line in out
    assert (tmp_path / "out" / "run.png").is_file() and "θ2" in err  # the status line
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    dataset = minari.load_dataset("rig/nmpc-v0")
    (episode,) = dataset.iterate_episodes()
    simulated = dataset.recover_environment(eval_env=True)  # the simulated env, not the rig
    assert episode.actions.shape == (300, 1) and episode.observations.shape == (301, 6)
    np.testing.assert_allclose(episode.actions[:, 0] * 0.45, np.clip(run.u, -0.45, 0.45), rtol=1e-6)
    assert episode.truncations[-1] and not episode.terminations.any()
    assert simulated.spec.id == ENV_ID and simulated.observation_space == dataset.observation_space
    assert dataset.recover_environment().spec.kwargs["device"] == rig.url  # the rig it ran on


def test_a_taken_minari_name_is_refused_before_the_rig_is_reached(tmp_path):
    (tmp_path / "minari" / "rig" / "taken-v0").mkdir(parents=True)
    process = rip_gym("run", "excite", "--device", "socket://127.0.0.1:9", "--minari", "rig/taken-v0",
                      env=minari_here(tmp_path))  # fmt: skip
    _, err = process.communicate(timeout=60)
    assert process.returncode == 2 and "'rig/taken-v0' exists" in err and "127.0.0.1:9" not in err, err


def test_ctrl_c_sends_torque_0_exits_130_and_keeps_the_log(start_rig, tmp_path, stopped_log, monkeypatch):
    rig = start_rig()
    process = rip_gym("run", "excite", "--device", rig.url, "--seconds", "60", "--out", str(tmp_path / "out"),
                      "--rig-arg", "still_time=0.1", "--minari", "rig/cut-v0", env=minari_here(tmp_path))  # fmt: skip
    try:
        while "t " not in process.stderr.read(8):  # the first status line: it runs
            pass
        process.send_signal(signal.SIGINT)
        sent = time.perf_counter() - rig.origin  # on the emulator's clock
        out, err = process.communicate(timeout=60)
    finally:
        process.kill()
        process.wait()
    assert process.returncode == 130 and "interrupted: torque 0 sent" in err, err
    longest = float(out.split("period (ms): ")[1].split(" max ")[1].split()[0]) * 1e-3
    kept = read_csv(tmp_path / "out" / "run.csv")
    assert len(kept) > 10
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    (episode,) = minari.load_dataset("rig/cut-v0").iterate_episodes()
    assert len(episode.actions) == len(kept) and episode.truncations[-1]  # cut short at the last sample
    rows = stopped_log(rig)
    moving = max(i for i, r in enumerate(rows) if r["command"] != 0.0)
    stop = rows[moving + 1]
    assert stop["torque"] == 0.0 and not int(stop["flags"]) & Flag.WATCHDOG  # the host's, not the watchdog's
    # within a period (and the tick that applies it): the run's longest, since the handler waits
    # for the host's process as its steps did (a loaded machine's missed deadlines)
    assert stop["t"] - sent <= max(longest, 0.005) + 0.001


# Issue 27: every listed policy runs, every failure is one line, a safety stop has its own status.


def main_of(capsys, *args):
    """``rip-gym ARGS`` in this process (its real code, against a real emulator): exit code, out, err."""
    code = main(list(args))
    out, err = capsys.readouterr()
    return code, out, err


def error_lines(err):
    """stderr's lines but the status line's updates, a learning's progress and numba's notice."""
    lines = said_lines(err.replace("\r", "\n"))
    return [line for line in lines if line.strip() and not line.startswith(("t ", "ilc:"))]


@pytest.mark.parametrize("name", policy_names())
def test_every_listed_policy_runs_on_the_emulated_rig_or_is_refused_before(name, start_rig, tmp_path, capsys):
    rig = start_rig()
    code, out, err = main_of(capsys, "run", name, "--device", rig.url, "--seconds", "1", "--out", str(tmp_path),
                             "--rig-arg", "still_time=0.1")  # fmt: skip
    try:
        make_policy(name, gym.make(ENV_ID))
    except PolicyUnavailable as why:  # refused before the run, in one line, with the reason
        assert code == 2 and error_lines(err) == [f"rip-gym run: error: {why}"], err
        assert not (tmp_path / "run.csv").exists()
        return
    assert code == 0 and "Traceback" not in err, err
    assert len(read_csv(tmp_path / "run.csv")) == 200


def test_ilc_learns_on_the_hosts_model_of_the_rig_not_its_truth(start_rig, tmp_path):
    rig = start_rig(env={"params": {"m2": 0.06}})  # hidden from the host
    env = gym.make(RIG_ENV_ID, device=rig.url, params={"m2": 0.05})
    assert env_config(env)["params"]["m2"] == 0.05
    assert make_policy("ilc", env, verbose=False).info["learning_trials"] >= 1


@pytest.mark.parametrize(
    "device, words",
    [
        ("socket://127.0.0.1:1", "Connection refused"),
        ("serial:///dev/rip-gym-no-such-port", "No such file or directory"),
    ],
)
def test_a_device_that_cannot_be_opened_is_one_line_and_exit_2(device, words, tmp_path, capsys):
    code, _, err = main_of(capsys, "run", "zero", "--device", device, "--out", str(tmp_path))
    assert code == 2 and len(error_lines(err)) == 1 and words in err, err


def test_an_emulator_serving_another_host_is_one_line_and_exit_2(start_rig, tmp_path, capsys):
    rig = start_rig()
    host = socket.create_connection(rig.url.removeprefix("socket://").split(":"))
    try:
        host.sendall(encode(Message.PING, 1))
        host.recv(64)
        code, _, err = main_of(capsys, "run", "zero", "--device", rig.url, "--out", str(tmp_path))
    finally:
        host.close()
    assert code == 2 and len(error_lines(err)) == 1 and "another host controls this rig" in err, err


def established(url):
    """Whether a connection to the emulator at `url` is established (/proc/net/tcp, Linux)."""
    port = int(url.rsplit(":", 1)[1])
    rows = [line.split() for line in open("/proc/net/tcp").read().splitlines()[1:]]
    return any(int(r[1].split(":")[1], 16) == port and r[3] == "01" for r in rows)


@pytest.mark.parametrize("when", ["mid-run", "mid-reset"])
def test_a_rig_killed_mid_run_or_mid_reset_is_one_line_and_exit_2_the_log_kept(when, start_rig, tmp_path):
    rig = start_rig()
    still = "0.1" if when == "mid-run" else "30"
    process = rip_gym("run", "excite", "--device", rig.url, "--seconds", "30", "--out", str(tmp_path),
                      "--rig-arg", f"still_time={still}")  # fmt: skip
    try:
        if when == "mid-run":
            while "t " not in process.stderr.read(2):  # the first status line: it runs
                pass
        else:
            while not established(rig.url):
                time.sleep(0.05)
            time.sleep(0.5)  # in the reset's wait for stillness
        rig.process.kill()
        _, err = process.communicate(timeout=60)
    finally:
        process.kill()
        process.wait()
    lines = error_lines(err)
    assert process.returncode == 2 and "Traceback" not in err, err
    assert lines[-1].startswith(f"rip-gym run: error: the device at {rig.url} ")
    assert len(lines) == 1 if when == "mid-reset" else len(read_csv(tmp_path / "run.csv")) > 10


@pytest.mark.parametrize(
    "rig_arg, reason",
    [("arm_limit=0.01", "arm angle 0.0"), ("watchdog=0.001", "the device's watchdog: no command for 1 ms")],
)
def test_a_safety_stop_exits_3_with_its_reason(rig_arg, reason, start_rig, tmp_path, capsys):
    rig = start_rig()
    code, _, err = main_of(capsys, "run", "excite", "--device", rig.url, "--seconds", "20", "--out", str(tmp_path),
                           "--rig-arg", "still_time=0.1", "--rig-arg", rig_arg)  # fmt: skip
    assert code == SAFETY_STOP == 3 and f"stopped: {reason}" in err, err
    assert "3 a safety stop" in " ".join(main_of(capsys, "run", "--help")[1].split())


def test_an_unknown_rig_arg_is_one_line(capsys):
    code, _, err = main_of(capsys, "run", "zero", "--device", "socket://127.0.0.1:1", "--rig-arg", "nosuch=1")
    assert code == 2 and error_lines(err) == [
        "rip-gym run: error: unknown --rig-arg 'nosuch'; allowed: " + ", ".join(
            k for k in inspect.signature(RigEnv).parameters if k not in ("device", "max_episode_steps"))
    ]  # fmt: skip


def test_an_emulator_log_that_cannot_be_written_is_refused_at_the_start(capsys):
    code, _, err = main_of(capsys, "rig", "emulate", "--log", "/proc/rip-gym/emulator.csv")
    assert code == 2 and error_lines(err) == [
        "rip-gym rig emulate: error: argument --log: /proc/rip-gym/emulator.csv: nothing can be made in /proc"
        " (No such file or directory) (see rip-gym rig emulate --help)"
    ]
    with pytest.raises(RigError, match="cannot write the log /proc/rip-gym/emulator.csv"):
        start_emulator(log="/proc/rip-gym/emulator.csv")


@pytest.mark.parametrize("dt_ms", [5, 2, 1])
def test_seconds_that_are_whole_periods_are_that_many_steps(dt_ms):
    # every multiple of 1 ms up to 20 s, as the command line parses it from its decimal
    for ms in range(1, 20_001):
        assert steps_of(float(f"{ms / 1000}"), dt_ms / 1000) == -(-ms // dt_ms), ms
    assert steps_of(0.5612, 0.005) == 113 and steps_of(0.0001, 0.005) == 1


def test_a_rows_torque_is_the_one_the_rig_applies_after_its_sample(start_rig, tmp_path, stopped_log, capsys):
    # The truth: the emulator's log of the torque it applied at each tick of its clock.
    rig = start_rig()
    code, out, err = main_of(capsys, "run", "excite", "--device", rig.url, "--seconds", "2", "--out", str(tmp_path),
                             "--rig-arg", "still_time=0.1")  # fmt: skip
    assert code == 0, err
    header, *lines = [line for line in (tmp_path / "run.csv").read_text().splitlines() if not line.startswith("#")]
    rows = dict(zip(header.split(","), np.loadtxt(lines, delimiter=",", ndmin=2).T))
    ticks = stopped_log(rig)
    t = np.array([r["t"] for r in ticks])
    applied, held = (np.array([r[column] for r in ticks]) for column in ("torque", "command"))
    sampled = rows["device_us"] * 1e-6  # the device's clock when each row's angles were sampled
    u = np.clip(rows["u"], -0.45, 0.45)  # as the rig saturates it
    # When each row's torque began to act: the first tick that applies it, on from the row
    # before's. The multisine's torques differ from row to row, so the match is the row's own.
    # The claim is an order, which holds at any load: a torque acts only after the sample it
    # answers (the log before issue 27 logged the torque applied before the sample, which began
    # before it). How late it acts is the load's, and not asserted.
    moving = np.flatnonzero((np.abs(u) > 1e-3) & ~np.isclose(u, np.roll(u, 1), atol=1e-6))
    starts, overtaken, j = {}, [], 0
    for k in moving:
        hits = np.flatnonzero(np.isclose(applied[j:], u[k], atol=1e-6))
        if hits.size:
            j += hits[0]
            starts[k] = t[j]
        else:
            overtaken.append(k)
    # A command the next one overtook before a tick of the rig's is never applied: then no tick
    # after its sample held it as the device's command either. How many are overtaken is the
    # load's (78 of 390 beside two CPU hogs), so it is not bounded.
    assert starts, out
    held_late = [int(k) for k in overtaken if np.any(np.isclose(held, u[k], atol=1e-6) & (t >= sampled[k]))]
    assert not held_late, (held_late, out)
    early = {int(k): (start, sampled[k]) for k, start in starts.items() if start < sampled[k] + 0.0005}
    assert not early, (early, out)
