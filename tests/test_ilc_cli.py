"""``rip-gym learn`` (:mod:`ilc.cli`) and ``rip-gym evaluate ilc`` (the registry's ``ilc``):
learning on the evaluated env, seeded, saved and played back from the run file."""

import json
import pathlib

import gymnasium as gym
import numpy as np
import pytest

import rip_gym
from ilc import load_run
from ilc.cli import DEFAULT_OUT, RUN_FILE, configure_parser, run
from rip_gym.cli.main import main
from rip_gym.cli.options import OneLineParser
from rip_gym.evaluation.episodes import run_episode
from rip_gym.evaluation.evaluate import evaluate, swing_up_time
from rip_gym.model.params import get_params
from rip_gym.policies.registry import make_policy
from said import said_lines

M2_PLUS_10 = "params.m2=0.049214"


def _args(*argv):
    parser = OneLineParser(prog="rip-gym learn")
    configure_parser(parser)
    return parser.parse_args(argv)


def test_parser_defaults_and_action():
    args = _args()
    assert args.out == pathlib.Path(DEFAULT_OUT) and args.seed == 0 and not args.resume and args.env == []
    assert args.preset == "default" and args.basis is None and args.basis_size is None
    assert args.run is run


def test_learn_with_the_paper_preset_and_evaluate_with_it(tmp_path, capsys):
    assert run(_args("--preset", "paper", "--max-trials", "1", "--out", str(tmp_path / "paper"), "--no-progress")) == 0
    learned = load_run(tmp_path / "paper" / RUN_FILE)
    paper = {"kind": "laguerre", "n_functions": 10, "pole": 0.9, "hold": 1}
    assert learned.settings.basis.settings() == paper
    assert learned.options.max_input_step is None and learned.settings.gamma == 0.45
    argv = ["--preset", "paper", "--pole", "0.95", "--max-trials", "1", "--out", str(tmp_path / "pole"), "--no-progress"]
    assert run(_args(*argv)) == 0
    assert load_run(tmp_path / "pole" / RUN_FILE).settings.basis.settings() == {**paper, "pole": 0.95}
    with pytest.raises(SystemExit, match="2"):
        _args("--preset", "papers")
    assert "invalid choice: 'papers'" in capsys.readouterr().err
    env = gym.make(rip_gym.ENV_ID)
    try:
        policy = make_policy("ilc", env, preset="paper", max_trials=1, verbose=False)
        assert policy.info["learning_trials"] == 1 and len(policy.playback.inputs) == 300
    finally:
        env.close()


def test_run_prints_each_trial_and_saves_a_resumable_run(tmp_path, capsys):
    out = tmp_path / "ilc" / "learned.json"
    argv = ["--env", M2_PLUS_10, "--seed", "3", "--out", str(out.parent), "--no-progress"]
    assert run(_args(*argv, "--max-trials", "1")) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("trial 0: ‖D e‖ = ") and "captured: no" in lines[0]
    assert lines[-2].startswith("not captured within 1 trials") and lines[-1] == f"run file: {out}"
    saved = json.loads(out.read_text())
    assert (
        saved["env"]["params"]["m2"] == pytest.approx(0.049214)
        and saved["env"]["velocity_estimator"] == "euler"
    )
    assert len(saved["learned"]["inputs"]) == 300 and saved["seed"] == 3
    assert run(_args(*argv, "--max-trials", "3", "--resume")) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("trial 1: ") and "(captured at iteration" in lines[-2]
    assert load_run(out).trials[0].to_dict() == saved["trials"][0]  # the resumption kept trial 0


def test_run_with_a_fourier_basis_and_bad_options(tmp_path, capsys):
    assert run(_args("--basis", "fourier", "--basis-size", "10", "--out", str(tmp_path), "--no-progress")) == 0
    assert load_run(tmp_path / RUN_FILE).settings.basis.settings() == {"kind": "fourier", "n_functions": 10}
    with pytest.raises(SystemExit, match="2"):
        _args("--max-trials", "0", "--out", str(tmp_path / "g"))
    assert "--max-trials: 0 is below 1" in capsys.readouterr().err


def test_an_existing_run_file_is_continued_with_resume_never_overwritten(tmp_path, capsys):
    out = tmp_path / RUN_FILE
    out.write_text("an earlier run\n")
    with pytest.raises(ValueError, match="holds a run already: pass --resume to continue it, or another --out"):
        run(_args("--out", str(tmp_path), "--no-progress"))
    assert out.read_text() == "an earlier run\n"


@pytest.fixture(scope="module")
def learned_policy():
    env = gym.make(rip_gym.ENV_ID)
    yield env, make_policy("ilc", env, seed=1)
    env.close()


def test_ilc_policy_learns_on_the_env_then_swings_up(learned_policy, capsys):
    env, policy = learned_policy
    assert policy.info["learning_trials"] >= 1 and policy.info["captured_at"] is not None
    assert policy.info["source"] == "learned" and policy.info["seed"] == 1
    result = run_episode(env, policy, seed=0)
    assert swing_up_time(result.times, result.states) is not None


def test_learning_is_seeded_and_runs_on_the_envs_configuration(learned_policy, capsys):
    env, policy = learned_policy
    again = make_policy("ilc", env, seed=1, verbose=False)
    np.testing.assert_array_equal(again.playback.inputs, policy.playback.inputs)
    other = gym.make(rip_gym.ENV_ID, dt=0.004, torque_limit=0.4, velocity_estimator="washout")
    try:
        from ilc.learning import env_config, settings_for

        config, settings = env_config(other), settings_for(other)
        assert (
            config["dt"] == 0.004
            and config["torque_limit"] == 0.4
            and config["velocity_estimator"] == "washout"
        )
        assert settings.dt == 0.004 and settings.u_max == 0.4 and settings.steps == 375
    finally:
        other.close()


def test_a_saved_run_round_trips_and_other_plants_are_refused(tmp_path, capsys):
    out = tmp_path / RUN_FILE
    assert run(_args("--out", str(tmp_path), "--seed", "1", "--no-progress")) == 0
    env = gym.make(rip_gym.ENV_ID)
    try:
        policy = make_policy("ilc", env, path=out)
        np.testing.assert_allclose(policy.playback.inputs, load_run(out).feedforward())
        assert policy.info["source"] == str(out) and policy.info["learning_trials"] == len(
            load_run(out).trials
        )
        assert "[" + str(out) + "]" in capsys.readouterr().out
    finally:
        env.close()
    for kwargs, match in [
        ({"dt": 0.004}, "dt"),
        ({"torque_limit": 0.4}, "torque_limit"),
        ({"params": {"m2": 0.05}}, "params.m2"),
    ]:
        other = gym.make(rip_gym.ENV_ID, **kwargs)
        try:
            with pytest.raises(ValueError, match=f"another plant: {match}"):
                make_policy("ilc", other, path=out)
        finally:
            other.close()


def test_evaluate_ilc_reports_the_learning_trials(capsys):
    report = evaluate(
        "ilc", {"max_episode_steps": 400}, episodes=1, policy_kwargs={"seed": 2}, progress=False
    )
    assert report["policy_info"]["learning_trials"] >= 1 and report["aggregate"]["swung_up_rate"] == 1.0
    assert capsys.readouterr().out.startswith("ilc: learned in ")


def test_a_params_file_is_the_model_of_the_learning_and_of_the_balancer(tmp_path):
    rig = tmp_path / "rig.json"
    rig.write_text(json.dumps({"params": {"m2": 0.049214}}))  # as rip-gym identify --params-out writes it
    env = gym.make(rip_gym.ENV_ID)
    try:
        policy = make_policy("ilc", env, params=str(rig), max_trials=1, verbose=False)
        assert policy.balancer.params == get_params(str(rig)) and policy.balancer.params.m2 == 0.049214
        with pytest.raises(ValueError, match="the run file .* has its own"):
            make_policy("ilc", env, params=str(rig), path=tmp_path / "learned.json")
    finally:
        env.close()


def test_evaluate_ilc_takes_params_file_and_a_refusal_lists_what_it_takes(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    # read as the model before any learning (it was refused: ilc took no params)
    assert main(["evaluate", "ilc", "--policy-arg", "params=missing.json"]) == 2
    assert "cannot read the params file 'missing.json'" in capsys.readouterr().err
    assert main(["evaluate", "ilc", "--policy-arg", "bogus=1"]) == 2
    err = capsys.readouterr().err
    assert len(said_lines(err)) == 1
    assert "allowed: path, seed, max_trials, capture, release, verbose, preset, params" in err
