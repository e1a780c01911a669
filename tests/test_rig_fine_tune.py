"""SAC fine-tuned on the emulated rig (issue 29, item 4): ``rip-gym train sac --device URL --init MODEL
--minutes M`` runs episodes in real time with safe resets between them, checkpoints after each,
is interrupted (SIGINT, as Ctrl-C) and resumes up to its budget of rig time, nothing lost; and
its bad input is refused in one line before the rig moves."""

import csv
import json
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from stable_baselines3.common.save_util import load_from_pkl

from rip_gym.cli.main import main
from rip_gym.rig.emulator import start_emulator
from said import said_lines
from terminal import default_sigint

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")


def rip_gym(*args):
    return [sys.executable, "-m", "rip_gym.cli.main", *args]


def fine_tune(url, out, *more):
    return rip_gym("train", "sac", "--device", url, "--minutes", "0.5", "--episode-seconds", "1", "--out", str(out),
                   "--no-progress", *more)  # fmt: skip


def state_of(out):
    path = out / "checkpoint" / "state.json"
    return json.loads(path.read_text()) if path.exists() else None


def test_a_30_s_fine_tune_checkpoints_is_interrupted_and_resumes(tmp_path):
    out = tmp_path / "ft"
    with start_emulator(reality="cable") as rig:
        first = subprocess.Popen(fine_tune(rig.url, out, "--init", "sac"), stdout=subprocess.PIPE,
                                 stderr=subprocess.PIPE, text=True, preexec_fn=default_sigint)  # fmt: skip
        deadline = time.monotonic() + 300
        while (state_of(out) or {}).get("episodes", 0) < 2 and first.poll() is None and time.monotonic() < deadline:
            time.sleep(0.2)
        first.send_signal(signal.SIGINT)
        _, err = first.communicate(timeout=60)
        assert first.returncode == 130, err
        assert "interrupted, torque 0 sent; checkpoint in" in err
        interrupted = state_of(out)
        assert interrupted["episodes"] >= 2 and 0 < interrupted["rig_time_s"] < 30
        done = subprocess.run(fine_tune(rig.url, out, "--resume"), capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    final = state_of(out)
    with open(out / "episodes.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [int(r["episode"]) for r in rows] == list(range(1, final["episodes"] + 1))
    assert final["episodes"] > interrupted["episodes"] and final["rig_time_s"] >= 30.0
    # the budget ends at the first episode's end past it: less than an episode and its reset more
    assert final["rig_time_s"] - 30.0 < max(float(r["reset_s"]) for r in rows) + 1.5
    # the buffer kept every transition: the episodes', and the interrupted episode's before them
    buffer = load_from_pkl(out / "checkpoint" / final["replay_buffer"])
    assert buffer.pos == final["steps"] >= sum(int(r["steps"]) for r in rows)
    assert any(int(r["deterministic"]) for r in rows)  # every 5th episode measures the policy
    assert (out / "model.zip").exists() and (out / "episodes.png").exists()
    assert f"fine-tuned on the rig: {final['episodes']} episodes" in done.stdout



def test_a_rig_that_dies_mid_fine_tune_is_one_line_and_keeps_the_checkpoint(tmp_path):
    out = tmp_path / "ft"
    rig = start_emulator()
    with subprocess.Popen(fine_tune(rig.url, out, "--init", "sac"), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                          text=True) as run:  # fmt: skip
        deadline = time.monotonic() + 300
        while (state_of(out) or {}).get("episodes", 0) < 1 and run.poll() is None and time.monotonic() < deadline:
            time.sleep(0.2)
        rig.process.kill()  # the rig dies: no goodbye, the link just ends
        _, err = run.communicate(timeout=60)
    rig.stop()
    assert run.returncode == 2, err
    lines = said_lines(err)
    assert len(lines) == 1 and lines[0].startswith("rip-gym train: error: ") and "--resume goes on" in lines[0], err
    state = state_of(out)
    assert state["episodes"] >= 1 and (out / "checkpoint" / state["model"]).exists()
    assert (out / "checkpoint" / state["replay_buffer"]).exists()

#: Bad input of a fine-tune; the device is never opened (nothing listens on port 1).
REFUSED = [
    (["--device", "socket://127.0.0.1:1", "--init", "sac", "--minutes", "0"], "argument --minutes: 0 is not allowed"),
    (["--device", "socket://127.0.0.1:1", "--minutes", "1"], "needs --device URL, --init MODEL and --minutes M"),
    (["--device", "socket://127.0.0.1:1", "--init", "nonesuch", "--minutes", "1"],
     "--init 'nonesuch' is neither a model file nor a shipped model; allowed: a .zip, or ["),
    (["--device", "socket://127.0.0.1:1", "--init", "ppo", "--minutes", "1"], "--init 'ppo' is not a sac model; allowed: a sac .zip"),
    (["--device", "socket://127.0.0.1:1", "--init", "sac", "--minutes", "1", "--rig-arg", "obs_mode='angles'"],
     "--init 'sac' is a model for the observation_space Box("),
    (["--device", "socket://127.0.0.1:1", "--init", "sac", "--minutes", "1", "--steps", "10"],
     "--steps: for a simulated training, not a fine-tune on a rig (--device)"),
    (["--device", "socket://127.0.0.1:1", "--minutes", "1", "--resume"], "nothing to resume: no checkpoint in"),
]


@pytest.mark.parametrize(("args", "message"), REFUSED, ids=[m.split(":")[0][:30] for _, m in REFUSED])
def test_a_fine_tunes_bad_input_is_one_line_before_the_rig_moves(tmp_path, capsys, args, message):
    assert main(["train", "sac", *args, "--out", str(tmp_path / "ft")]) == 2
    lines = said_lines(capsys.readouterr().err)
    assert len(lines) == 1 and message in lines[0], lines
    assert not (tmp_path / "ft").exists()  # nothing written


def test_ppo_is_refused_on_a_rig():
    with pytest.raises(ValueError, match=r"a rig fine-tunes an off-policy algorithm.*allowed: \['sac', 'td3'\]"):
        from rip_gym.training.rig import RigTuneConfig

        RigTuneConfig("ppo", "ppo", "socket://127.0.0.1:1", 1.0)


def test_the_simulated_trainings_buffer_seeds_the_rigs_oldest_first(tmp_path):
    """A 4-env buffer, wrapped round, becomes one env's transitions in the order they were taken."""
    from gymnasium import spaces
    from stable_baselines3.common.buffers import ReplayBuffer
    from stable_baselines3.common.save_util import save_to_pkl

    from rip_gym.training.rig import _seed_buffer

    obs, act = spaces.Box(-1, 1, (2,)), spaces.Box(-1, 1, (1,))
    saved = ReplayBuffer(20, obs, act, device="cpu", n_envs=4)  # 5 slots of 4 envs
    for t in range(7):  # 7 steps into 5 slots: steps 2-6 are kept, from slot 2 round to slot 1
        o = np.array([[t, e] for e in range(4)], dtype=np.float32)
        saved.add(o, o + 0.5, np.full((4, 1), t / 10), np.full(4, float(t)), np.zeros(4), [{}] * 4)
    save_to_pkl(tmp_path / "sim.pkl", saved)
    rig = ReplayBuffer(12, obs, act, device="cpu", n_envs=1)
    _seed_buffer(rig, str(tmp_path / "sim.pkl"))
    assert rig.full and rig.pos == 0  # the last 12 of the 20 kept
    steps_envs = [(int(t), int(e)) for t, e in rig.observations[:, 0]]
    assert steps_envs == [(t, e) for t in range(2, 7) for e in range(4)][-12:]
    np.testing.assert_array_equal(rig.rewards[:, 0], [t for t, _ in steps_envs])
    np.testing.assert_array_equal(rig.next_observations[:, 0], rig.observations[:, 0] + 0.5)
