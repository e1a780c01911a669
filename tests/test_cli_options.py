"""Options that mean the same in every subcommand: no abbreviations, one spelling, a checked
``--out``, and ``KEY=VALUE`` values that never end in a traceback."""

import argparse
import ast
import json
import pathlib
import re
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rip_gym.cli.main import commands, main, parser_of
from rip_gym.envs.make import literal, parse_overrides
from said import said_lines


def _walk(parser, path):
    """(path, parser) of `parser` and of every (sub)subcommand below it."""
    yield path, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _walk(sub, (*path, name))


def every_parser():
    """(command words, parser) of rip-gym and of every subcommand, each configured."""
    found = commands()
    for name in found:
        for path, parser in _walk(parser_of(found, name), ()):
            if path[:1] == (name,):  # the other subcommands are not configured in this tree
                yield path, parser
    yield (), parser_of(found, None)


PARSERS = dict(every_parser())


def _options(parser):
    return {option for action in parser._actions for option in action.option_strings}


@pytest.mark.parametrize("path", sorted(PARSERS), ids=lambda p: " ".join(p) or "rip-gym")
def test_no_parser_takes_an_abbreviation(path):
    assert PARSERS[path].allow_abbrev is False


def test_an_abbreviated_option_is_refused_pointing_to_the_subcommands_help(capsys):
    assert main(["robustness", "--level", "3"]) == 2  # once run silently as --levels 3
    err = capsys.readouterr().err
    assert err == "rip-gym robustness: error: unrecognized arguments: --level 3 (see rip-gym robustness --help)\n"
    assert main(["rig", "emulate", "--jitter", "1"]) == 2
    err = capsys.readouterr().err
    assert err == "rip-gym rig emulate: error: unrecognized arguments: --jitter 1 (see rip-gym rig emulate --help)\n"


def test_learn_is_described_in_words_in_the_commands_list(capsys):
    assert main(["--help"]) == 0
    line = next(line for line in capsys.readouterr().out.splitlines() if line.strip().startswith("learn "))
    assert "learn the ILC swing-up" in line and ":" not in line  # not "ilc.cli:configure_parser"


# Commands that run seeded episodes, make envs, take a policy, write a folder.
SEEDED = ["evaluate", "compare", "robustness", "record", "train"]  # each with --seed, where a count starts
MAKE_ENVS = ["simulate", "evaluate", "compare", "robustness", "record", "train", "learn"]
TAKE_A_POLICY = ["simulate", "evaluate", "record", "run"]


@pytest.mark.parametrize(
    "command, option",
    [*((c, o) for c in SEEDED for o in ("--seeds", "--seed")), *((c, "--env") for c in MAKE_ENVS), *((c, "--policy-arg") for c in TAKE_A_POLICY)],
)
def test_one_spelling_across_commands(command, option):
    assert option in _options(PARSERS[(command,)])


WITH_OUT = sorted(path for path, parser in PARSERS.items() if "--out" in _options(parser))


def test_the_commands_with_out_are_those_that_write_folders():
    assert {p[0] for p in WITH_OUT} >= {"simulate", "compare", "robustness", "train", "record", "run", "learn"}


@pytest.mark.skipif(not pathlib.Path("/proc/self").is_dir(), reason="needs Linux's /proc, where nothing can be made")
@pytest.mark.parametrize("path", WITH_OUT, ids=" ".join)
def test_an_out_that_cannot_be_made_is_refused_before_the_work(path, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main([*path, "--out", "/proc/nope/run"]) == 2
    err = capsys.readouterr().err
    assert len(said_lines(err)) == 1 and "--out: /proc/nope/run: nothing can be made in /proc" in err, err
    assert list(tmp_path.iterdir()) == []


def test_a_learn_out_that_is_a_file_is_refused(tmp_path, capsys):
    (tmp_path / "learned.json").write_text("{}")
    assert main(["learn", "--out", str(tmp_path / "learned.json")]) == 2
    assert "is a file, not a folder" in capsys.readouterr().err


@pytest.mark.parametrize("text", ["{[]}", "{{}}", "{[]: 1}", "[" * 100_000, "(" * 500 + ")" * 500, "1" * 5000])
def test_what_only_looks_like_a_literal_is_the_string_itself(text):
    assert literal(text) == text


@settings(max_examples=300, deadline=None)
@given(st.text(alphabet=st.characters(codec="utf-8"), max_size=60) | st.text(alphabet="[]{}()',:0123456789.e-+ ", max_size=60))
def test_any_value_parses_to_a_literal_or_itself(text):
    value = parse_overrides([f"key={text}"], "--env")["key"]  # never raises: the env's check refuses
    if isinstance(value, str) and value != text:
        assert ast.literal_eval(text) == value  # a quoted string


@pytest.mark.parametrize("value", ["{[]}", "[" * 10_000, "{{}: 1}"])
def test_a_value_that_only_looks_like_a_literal_is_one_line_and_exit_2(value, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["evaluate", "zero", "--env", f"x={value}"]) == 2
    err = capsys.readouterr().err
    assert len(said_lines(err)) == 1 and "unknown env keyword(s) ['x']" in err and "Traceback" not in err


def _evaluated(tmp_path, capsys, *argv):
    path = tmp_path / f"{len(list(tmp_path.iterdir()))}.json"
    assert main(["evaluate", "zero", "--env", "max_episode_steps=20", "--batch", "1", "--json", str(path), *argv]) == 0
    return [e["seed"] for e in json.loads(path.read_text())["episodes"]], capsys.readouterr()


def test_evaluate_takes_seeds_as_compare_does_and_episodes_still_with_a_note(tmp_path, capsys):
    assert _evaluated(tmp_path, capsys, "--seeds", "3,7")[0] == [3, 7]
    assert _evaluated(tmp_path, capsys, "--seeds", "2", "--seed", "4")[0] == [4, 5]
    seeds, captured = _evaluated(tmp_path, capsys, "--episodes", "2", "--seed", "4")
    assert seeds == [4, 5] and "policy zero, 2 episode(s), seeds 4-5" in captured.out
    assert captured.err == "rip-gym evaluate: warning: --episodes is deprecated: give --seeds 2\n"
    assert _evaluated(tmp_path, capsys)[0] == list(range(10))  # the default, as before
    assert main(["evaluate", "zero", "--episodes", "2", "--seeds", "3"]) == 2
    assert "--episodes 2 and --seeds 3: give --seeds alone" in capsys.readouterr().err


def test_record_takes_seeds(tmp_path):
    assert main(["record", "zero", "--seeds", "2,5", "--env", "max_episode_steps=20", "--out", str(tmp_path)]) == 0
    assert [(tmp_path / f"run_00{j}.csv").read_text().count(f"# seed: {s}\n") for j, s in enumerate((2, 5))] == [1, 1]


def test_compare_puts_env_on_top_of_every_scenario(tmp_path, capsys):
    (tmp_path / "two.toml").write_text("[a]\nmax_episode_steps = 20\n[b]\nparams = { m2 = 0.05 }\n")
    argv = ["compare", "--policies", "zero", "--scenarios", str(tmp_path / "two.toml"), "--seeds", "1",
            "--env", "max_episode_steps=30", "--env", "params.Fc1=0", "--workers", "1", "--out", str(tmp_path / "out"),
            "--no-progress"]  # fmt: skip
    assert main(argv) == 0
    results = json.loads((tmp_path / "out" / "results.json").read_text())["results"]
    assert {r["scenario"]: r["env"] for r in results} == {
        "a": {"max_episode_steps": 30, "params": {"Fc1": 0}},
        "b": {"params": {"m2": 0.05, "Fc1": 0}, "max_episode_steps": 30},
    }
    assert [r["episodes"][0]["steps"] for r in results] == [30, 30]
    assert main([*argv[:-5], "--env", "nope=1"]) == 2
    assert "unknown env keyword(s) ['nope']" in capsys.readouterr().err


def test_robustness_puts_env_under_every_level():
    from rip_gym.evaluation.robustness import robustness

    board = robustness(["zero"], ["time-delay"], 2, [0], workers=1, out=None, progress=False,
                       env={"max_episode_steps": 20, "encoder_counts": 512})  # fmt: skip
    envs = sorted((r["env"] for r in board["results"]), key=len)
    assert envs == [{"max_episode_steps": 20, "encoder_counts": 512},  # the nominal level sets nothing
                    {"max_episode_steps": 20, "encoder_counts": 512, "action_delay": 0.04}]  # fmt: skip
    assert board["settings"]["env"] == {"max_episode_steps": 20, "encoder_counts": 512}


def test_simulate_takes_policy_arguments(tmp_path, capsys):
    argv = ["simulate", "energy", "--no-gif", "--out", str(tmp_path), "--env", "max_episode_steps=20"]
    assert main([*argv, "--policy-arg", "nope=1"]) == 2
    assert "does not take these arguments" in capsys.readouterr().err
    assert main(["simulate", "constant", "--policy-arg", "x=1", "--out", str(tmp_path)]) == 2
    assert "--policy-arg is for a registered policy" in capsys.readouterr().err


def _torques(policy, env):
    from rip_gym.evaluation.episodes import run_episode

    return run_episode(env, policy, seed=0).torques


def test_an_estimator_argument_merges_into_nmpc_robusts_own():
    pytest.importorskip("nmpc.robust")
    import gymnasium as gym

    import rip_gym
    from nmpc.policy import NMPCPolicy
    from nmpc.robust import ESTIMATOR, HORIZON_NEAR, NEAR_THRESHOLD
    from rip_gym.policies.estimated import with_estimator
    from rip_gym.policies.registry import make_policy

    env = gym.make(rip_gym.ENV_ID, max_episode_steps=300)
    try:
        own = _torques(make_policy("nmpc-robust", env), env)
        for given in ("ekf", {"name": "ekf"}, {"disturbance_noise": ESTIMATOR["disturbance_noise"]}):
            np.testing.assert_array_equal(_torques(make_policy("nmpc-robust", env, estimator=given), env), own)
        # what estimator=ekf gave before: the EKF's defaults, no disturbance state, no compensation
        dropped = with_estimator(NMPCPolicy(env, horizon_near=HORIZON_NEAR, near_threshold=NEAR_THRESHOLD), env, "ekf")
        assert np.abs(_torques(dropped, env) - own).max() > 0.01
        merged = make_policy("nmpc-robust", env, estimator={"disturbance_noise": 0.0, "compensate": False})
        assert not merged.compensate and not merged.estimator.carries_disturbance
        ukf = make_policy("nmpc-robust", env, estimator="ukf")  # takes the same settings: merged
        assert type(ukf.estimator).__name__ == "UnscentedKalman" and ukf.compensate
        with pytest.raises(ValueError, match=r"'euler' does not take its acceleration_noise, disturbance_noise; "
                                             r"allowed: an estimator that takes them \(ekf, ukf, mhe\)"):  # fmt: skip
            make_policy("nmpc-robust", env, estimator="euler")
    finally:
        env.close()


def test_a_merge_that_cannot_be_meant_is_one_line_before_the_work(tmp_path, capsys):
    pytest.importorskip("nmpc.robust")
    assert main(["compare", "--policies", "nmpc-robust:estimator='washout'", "--out", str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err
    assert len(said_lines(err)) == 1 and "'washout' does not take its acceleration_noise" in err
    assert not (tmp_path / "c").exists()


ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_an_extra_is_named_the_one_way_everywhere():
    from rip_gym.extras import install_hint

    hints = [(path, line) for package in ("rip_gym", "nmpc", "ilc") for path in sorted((ROOT / package).rglob("*.py"))
             for line in path.read_text(encoding="utf-8").splitlines() if re.search(r"pip install\S* .*\[", line)]  # fmt: skip
    assert {path.name for path, _ in hints} == {"extras.py"}, hints
    assert f"`{install_hint('rig')}`" in (ROOT / "docs" / "rigs.md").read_text(encoding="utf-8")  # as the pages say


@pytest.mark.parametrize("module, make, extra", [("ray", "rip_gym.jobs:_ray", "ray"),
                                                 ("serial", "rip_gym.rig.device:_serial", "rig")])  # fmt: skip
def test_a_missing_extra_names_its_install_command(module, make, extra, monkeypatch):
    from rip_gym.extras import install_hint
    from rip_gym.policies.registry import load_entry_point

    monkeypatch.setitem(sys.modules, module, None)  # what an absent package imports as
    with pytest.raises(ImportError, match=re.escape(f"the {extra} extra: {install_hint(extra)}")):
        load_entry_point(make)()


@pytest.mark.skipif(not pathlib.Path("/proc/self").is_dir(), reason="needs Linux's /proc, where nothing can be made")
@pytest.mark.parametrize("argv", [["evaluate", "zero", "--json", "/proc/nope/m.json"],
                                  ["identify", "runs", "--json", "/proc/nope/id.json"],
                                  ["identify", "runs", "--params-out", "/proc/rig.json"],
                                  ["identify", "runs", "--plot", "/proc/nope/fit.png"]], ids=" ".join)  # fmt: skip
def test_an_output_file_where_nothing_can_be_made_is_refused_before_the_work(argv, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert len(said_lines(err)) == 1 and f"{argv[-2]}: {argv[-1]}: nothing can be made in /proc" in err, err


def test_an_error_after_parsing_names_the_subsubcommand(capsys):
    assert main(["rig", "emulate", "--env", "x={[]}"]) == 2
    assert capsys.readouterr().err.startswith("rip-gym rig emulate: error: unknown env keyword(s) ['x']")
