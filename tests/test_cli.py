"""The command line, and the compiled-code cache."""

import json
import shlex
import subprocess
import sys

import pytest
from PIL import Image

from rip_gym.cli.main import COMMANDS, commands, main
from rip_gym.envs.make import parse_env_overrides


def test_simulate_prints_a_summary_and_saves_plot_and_gif(tmp_path, capsys):
    code = main(["simulate", "--policy", "constant", "--torque", "0.3", "--out", str(tmp_path),
                 "--env", "max_episode_steps=200", "--env", "params.m2=0.05"])  # fmt: skip
    out = capsys.readouterr().out
    assert code == 0
    assert "200 steps" in out and "max |u| 0.300" in out
    assert Image.open(tmp_path / "simulate.png").size == (700, 900)
    gif = Image.open(tmp_path / "simulate.gif")
    assert gif.n_frames > 10


def test_simulate_runs_a_registered_controller_by_default(tmp_path, capsys):
    assert main(["simulate", "--no-gif", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "policy nmpc" in out and "swung up and held: yes" in out


def test_simulate_unknown_policy_exits_2(tmp_path, capsys):
    assert main(["simulate", "--policy", "bogus", "--no-gif", "--out", str(tmp_path)]) == 2
    assert "allowed" in capsys.readouterr().err


def test_simulate_random_is_seeded(tmp_path, capsys):
    runs = []
    for _ in range(2):
        main(["simulate", "--policy", "random", "--seed", "3", "--no-gif", "--out", str(tmp_path),
              "--env", "max_episode_steps=100"])  # fmt: skip
        runs.append([line for line in capsys.readouterr().out.splitlines() if "final state" in line])
    assert runs[0] == runs[1] and runs[0]


@pytest.mark.parametrize("item", ["dt=-1", "params.mass=1", "colour=red", "nonsense"])
def test_bad_env_settings_exit_2_with_a_message(item, tmp_path, capsys):
    assert main(["simulate", "--no-gif", "--out", str(tmp_path), "--env", item]) == 2
    err = capsys.readouterr().err
    assert "error" in err and ("allowed" in err or "dt" in err or "KEY=VALUE" in err)


def test_parse_env_overrides():
    kwargs = parse_env_overrides(["dt=0.004", "encoder_counts=None", "params.m2=0.05", "obs_mode=angles",
                                  "encoder_counts=(1024, 512)"])  # fmt: skip
    assert kwargs == {"dt": 0.004, "encoder_counts": (1024, 512), "params": {"m2": 0.05}, "obs_mode": "angles"}


def test_compiled_code_is_cached_after_the_first_run():
    code = (
        "import numpy as np, gymnasium as gym, rip_gym\n"
        "from rip_gym.sim import simulator\nfrom rip_gym.model import discrete\n"
        "env = gym.make(rip_gym.ENV_ID); env.reset(seed=0); env.step(np.zeros(1))\n"
        "discrete.rollout(np.zeros(4), np.zeros(5), rip_gym.get_params().packed(), 0.005)\n"
        "kernels = [simulator.step_serial_k, simulator.reset_k, discrete.rollout_k]\n"
        "print(sum(sum(k.stats.cache_misses.values()) for k in kernels),"
        " sum(sum(k.stats.cache_hits.values()) for k in kernels))\n"
    )
    # The first run may compile (a fresh install); the one after a run that compiled must not.
    # A first run that compiled nothing already found all three in the cache: no second is needed.
    for _ in range(2):
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
        misses, hits = map(int, out.stdout.split())
        if misses == 0:
            break
    assert misses == 0 and hits == 3


def test_learn_command_runs_the_ilc_learning(tmp_path, capsys):
    out = tmp_path / "learned.json"
    assert main(["learn", "--out", str(tmp_path), "--no-progress", "--max-trials", "4"]) == 0
    text = capsys.readouterr().out
    assert "trial 0" in text and "ilc: learned in" in text and out.exists()


def test_dotted_keys_set_entries_of_a_mapping_and_a_clash_is_an_error():
    from rip_gym.envs.make import parse_overrides

    assert parse_overrides(["reward_weights.upright=2", "reward_weights.torque=0"], "--env") == {
        "reward_weights": {"upright": 2, "torque": 0}
    }
    with pytest.raises(ValueError, match="--env sets 'params' both as a value and as a mapping"):
        parse_overrides(["params=default", "params.m2=0.05"], "--env")
    with pytest.raises(ValueError, match=r"--hp takes KEY=VALUE \(e.g. gamma"):
        parse_overrides(["gamma"], "--hp", "gamma=0.995")


@pytest.mark.parametrize("command", sorted(commands()))
def test_every_help_ends_with_two_examples_that_parse(command, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)  # where a user would run them: nothing needs to exist
    assert main([command, "--help"]) == 0
    lines = capsys.readouterr().out.rstrip("\n").splitlines()
    assert lines[-3] == "examples:" and all(line.startswith(f"  rip-gym {command} ") for line in lines[-2:])
    for line in lines[-2:]:
        # --help at the end: every value before it is parsed and checked, nothing runs
        assert main([*shlex.split(line)[1:], "--help"]) == 0, (line, capsys.readouterr().err)


def test_the_plugin_command_learn_is_among_the_commands_whose_help_is_checked():
    assert "learn" in commands() and set(COMMANDS) < set(commands())


def test_the_policy_is_the_first_word_or_the_policy_option(tmp_path, capsys):
    assert main(["evaluate", "--policy", "zero", "--seeds", "1", "--env", "max_episode_steps=20"]) == 0
    assert main(["simulate", "constant", "--torque", "0.3", "--no-gif", "--out", str(tmp_path),
                 "--env", "max_episode_steps=20"]) == 0  # fmt: skip
    out = capsys.readouterr().out
    assert "policy zero, 1 episode(s)" in out and "policy constant" in out and "max |u| 0.300" in out


@pytest.mark.parametrize(
    "given, seed, seeds", [("3", None, [0, 1, 2]), ("3", 5, [5, 6, 7]), ("0-2,7", None, [0, 1, 2, 7])]
)
def test_seeds_are_a_count_from_seed_or_the_seeds_themselves(given, seed, seeds, tmp_path, capsys):
    (tmp_path / "tiny.toml").write_text("[nominal]\nmax_episode_steps = 20\n")
    argv = ["compare", "--policies", "zero", "--scenarios", str(tmp_path / "tiny.toml"), "--seeds", given,
            "--workers", "1", "--out", str(tmp_path / "out"), "--no-progress"]  # fmt: skip
    assert main([*argv, *([] if seed is None else ["--seed", str(seed)])]) == 0
    assert json.loads((tmp_path / "out" / "results.json").read_text())["results"][0]["seeds"] == seeds
    assert f"{len(seeds)} episodes per row" in capsys.readouterr().out
