"""``rip-gym run`` (issue 18, item 4) on the emulated rig: the run logged as identify reads it,
the timing report, and Ctrl-C: torque 0 on the rig within a period, exit 130, the log kept."""

import math
import os
import signal
import subprocess
import sys
import time

import minari  # the test extra installs it
import numpy as np
import pytest

from rip_gym import ENV_ID

from rip_gym.identification.runs import read_csv
from rip_gym.rig.protocol import Flag


def _default_sigint():
    # A shell's background job (`cmd &`, as CI may run the tests) ignores Ctrl-C, and a child
    # inherits that; Python raises KeyboardInterrupt only if SIGINT starts at its default.
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def rip_gym(*args, **kwargs):
    return subprocess.Popen([sys.executable, "-m", "rip_gym.cli.main", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, preexec_fn=_default_sigint, **kwargs)  # fmt: skip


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
