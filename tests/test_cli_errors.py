"""Every subcommand refuses bad input with one line on stderr and exit status 2, before any work."""

import os
import subprocess
import sys

import pytest

from rip_gym.cli.main import main
from said import said_lines

A_FILE = "a_file.txt"
CASES = [
    (["simulate", "--seed", "-1"], "--seed: -1 is below 0; allowed: integers >= 0"),
    (["evaluate", "zero", "--seed", "-1"], "--seed: -1 is below 0"),
    (["evaluate", "zero", "--seeds", "0"], "--seeds: 0 is below 1"),
    (["evaluate", "zero", "--seeds", "3-1"], "--seeds: seeds '3-1'"),
    (["record", "zero", "--seeds", "1,1"], "--seeds: seeds '1,1': give at least one seed, each once"),
    (["evaluate", "zero", "--env", "x={[]}"], "unknown env keyword(s) ['x']"),
    (["simulate", "--env", "params={{}}"], "params"),
    (["compare", "--env", "nope=1"], "unknown env keyword(s) ['nope']"),
    (["robustness", "--level", "3"], "unrecognized arguments: --level 3 (see rip-gym robustness --help)"),
    (["robustness", "--seed", "1", "--seeds", "0-2"], "--seed 1 with --seeds naming the seeds"),
    (["evaluate", "zero", "--tolerance", "-1"], "--tolerance: -1 is not allowed; allowed: finite numbers > 0"),
    (["evaluate", "zero", "--min-hold", "-1"], "--min-hold: -1 is not allowed; allowed: finite numbers >= 0"),
    (["evaluate", "zero", "--tolerance", "nan"], "--tolerance: nan is not allowed"),
    (["compare", "--seed", "-1"], "--seed: -1 is below 0"),
    (["compare", "--seeds", "abc"], "--seeds: seeds 'abc': allowed: A-B, A,B,C or a mix of them"),
    (["compare", "--seeds", "0"], "--seeds: 0 is below 1"),
    (["compare", "--seed", "1", "--seeds", "0-2"], "--seed 1 with --seeds naming the seeds"),
    (["train", "sac", "--seeds", "0-2,1"], "--seeds: seeds '0-2,1': give at least one seed, each once"),
    (["train", "sac", "--seed", "1", "--seeds", "3,5"], "--seed 1 with --seeds naming the seeds"),
    (["evaluate", "--seeds", "1"], "no policy given; name one (POLICY or --policy POLICY)"),
    (["evaluate", "zero", "--policy", "lqr"], "two policies given, 'zero' and --policy 'lqr'"),
    (["record", "--policy", "nope"], "unknown policy 'nope'"),
    (["compare", "--scenarios", "missing.toml"], "--scenarios: no such file: missing.toml"),
    (["compare", "--scenarios", "."], "--scenarios: . is not a file"),
    (["compare", "--policies", ","], "no policy names"),
    (["compare", "--policies", "lqr:gain=2"], "policy 'lqr' (rip_gym.policies.balancer:LQRBalancer) does not take"),
    (["compare", "--policies", "lqr:gain"], "--policies: policy spec 'lqr:gain' takes KEY=VALUE"),
    (["evaluate", "energy", "--policy-arg", "actuator={'action_delay': -1}"],
     "actuator action_delay (s) must be a real number"),
    (["evaluate", "nmpc", "--policy-arg", "actuator={'action_delay': 0.5}"],
     "actuator action_delay + sensor_delay = 0.5 s reaches beyond the NMPC's horizon of 0.4 s"),
    (["robustness", "--criteria", "bogus"], "--criteria: unknown criteria ['bogus']; allowed: model, velocity-noise"),
    (["robustness", "--policies", "nmpc:horizon=0.3"], "unexpected keyword argument 'horizon'; allowed: params"),
    (["robustness", "--policies", "nope"], "unknown policies ['nope']; allowed: ["),
    (["robustness", "--levels", "1"], "--levels: 1 is below 2; allowed: integers >= 2"),
    (["robustness", "--seeds", "0"], "--seeds: 0 is below 1"),
    (["robustness", "--success", "all"], "--success: invalid choice: 'all'"),
    (["robustness", "--out", A_FILE], f"--out: {A_FILE} is a file, not a folder"),
    (["compare", "--out", f"{A_FILE}/sub"], f"--out: {A_FILE}/sub: {A_FILE} is a file, not a folder"),
    (["simulate", "--out", A_FILE], f"--out: {A_FILE} is a file, not a folder"),
    (["evaluate", "zero", "--json", "."], "--json: . is a folder, not a file"),
    (["train", "sac", "--seed", "-1"], "--seed: -1 is below 0"),
    (["train", "sac", "--steps", "0"], "--steps: 0 is below 1"),
    (["train", "sac", "--steps", "3000"], "--steps 3000 trains nothing: sac updates only after learning_"),
    (["train", "td3", "--steps", "4000", "--hp", "learning_starts=4000"], "learning_starts=4000"),
    (["train", "sac", "--hp", "learning_rate=abc", "--out", "tr"], "learning_rate='abc': allowed: a number"),
    (["train", "sac", "--hp", "gradient_steps=True", "--out", "tr"], "gradient_steps=True: allowed: a number"),
    (["evaluate", "zero", "--env", "dt=oops"], "dt"),
    (["learn", "--seed", "-1"], "--seed: -1 is below 0"),
    (["learn", "--max-trials", "0"], "--max-trials: 0 is below 1"),
    (["learn", "--out", A_FILE], f"--out: {A_FILE} is a file, not a folder"),
    (["evaluate", "zero", "--batch", "0"], "--batch: 0 is below 1"),
    (["compare", "--batch", "x"], "--batch: 'x' is not an integer"),
    (["bogus"], "invalid choice: 'bogus'"),
    (["record", "zero", "--seed", "-1"], "--seed: -1 is below 0"),
    (["record", "zero", "--seeds", "0"], "--seeds: 0 is below 1"),
    (["record", "zero", "--out", A_FILE], f"--out: {A_FILE} is a file, not a folder"),
    (["identify", "runs", "--plot", f"{A_FILE}/fit.png"], f"--plot: {A_FILE}/fit.png: {A_FILE} is a file"),
    (["identify", "runs", "--plot", "fit.pdf"], "--plot: 'fit.pdf' must end in .png"),
    (["identify", "runs", "--json", "."], "--json: '.' must end in .json"),
    (["identify", "runs", "--json", f"{A_FILE}/id.json"], f"--json: {A_FILE}/id.json: {A_FILE} is a file"),
    (["identify", "runs", "--params-out", "rig.txt"], "--params-out: 'rig.txt' must end in .json"),
    (["identify", "runs", "--json", "rig.json", "--params-out", "./rig.json"], "name the same file"),
    (["identify", "runs", "--plot", "fit.png", "--holdout", "0"], "--plot shows the held-out data, and"),
    (["identify", "runs", "--cutoff", "0"], "--cutoff: 0 is not allowed; allowed: finite numbers > 0"),
    (["rig", "emulate", "--listen", "tcp://x:1"], "--listen: the emulator listens on socket://HOST:PORT"),
    (["rig", "emulate", "--drop", "1"], "--drop: 1 is not allowed; allowed: a rate in [0, 1)"),
    (["rig", "emulate", "--env", "encoder_counts=None"], "encoder_counts must be integers, not None"),
    (["rig", "emulate", "--env", "nope=1"], "unknown env keyword(s) ['nope']"),
    (["rig"], "the following arguments are required: RIG_COMMAND"),
    (["run", "zero", "--device", "tcp://x:1"], "no device for 'tcp://x:1'; allowed: serial://"),
    (["run", "zero", "--device", "socket://127.0.0.1:9", "--seconds", "0"], "--seconds: 0 is not allowed"),
    (["run", "zero"], "the following arguments are required: --device"),
]


@pytest.mark.parametrize("argv, message", CASES, ids=[" ".join(a) for a, _ in CASES])
def test_bad_input_is_one_line_and_exit_2(argv, message, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / A_FILE).write_text("not a folder\n")
    before = sorted(p.name for p in tmp_path.iterdir())
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert len(said_lines(err)) == 1 and message in err and "Traceback" not in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # no work started, nothing written


def test_an_unwritable_place_is_refused(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(os, "access", lambda path, mode: False)  # as a read-only folder is (root ignores modes)
    assert main(["simulate", "--out", "somewhere"]) == 2
    assert "no permission to write in ." in capsys.readouterr().err


def test_a_missing_file_named_by_a_policy_argument_is_one_line(tmp_path):
    out = subprocess.run([sys.executable, "-m", "rip_gym.cli.main", "evaluate", "sac", "--policy-arg",
                          "path=missing.zip", "--seeds", "1"], capture_output=True, text=True, cwd=tmp_path)  # fmt: skip
    assert out.returncode == 2 and len(said_lines(out.stderr)) == 1 and "missing.zip" in out.stderr


@pytest.mark.parametrize("flag", ["--version", "-V"])
def test_version(flag, capsys):
    assert main([flag]) == 0
    assert capsys.readouterr().out.startswith("rip-gym 0.")


def test_the_module_run_as_a_script_prints_the_version_and_exits_0():
    # one interpreter, for the exit status that ``python -m`` gives; the flags are checked in-process
    out = subprocess.run([sys.executable, "-m", "rip_gym.cli.main", "-V"], capture_output=True, text=True)
    assert out.returncode == 0 and out.stdout.startswith("rip-gym 0.")


def test_identify_checks_every_output_before_it_fits(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["record", "excite", "--env", "max_episode_steps=2000", "--out", "runs"]) == 0
    (tmp_path / A_FILE).write_text("not a folder\n")
    assert main(["identify", "runs", "--params-out", "rig.json", "--plot", f"{A_FILE}/fit.png"]) == 2
    err = capsys.readouterr().err
    assert len(said_lines(err)) == 1 and f"--plot: {A_FILE}/fit.png: {A_FILE} is a file, not a folder" in err
    assert not (tmp_path / "rig.json").exists()
