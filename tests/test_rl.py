"""``rip-gym train``, its checkpoints and resumption, and SB3 models as policies."""

import itertools
import json
import pickle
import tempfile
import zipfile

import gymnasium as gym
import numpy as np
import pytest

import rip_gym  # noqa: F401  (registers the env)
from rip_gym.cli.main import main
from rip_gym.policies import make_policy, observation_to_state, trained
from rip_gym.policies.base import state_to_observation
from rip_gym.training import curves, hyperparameters, train

# Tiny nets, buffer and episodes: the plumbing is under test, not the learning.
SHORT_EPISODES = ["--env", "max_episode_steps=100"]
TINY_HP = ["--hp", "learning_starts=100", "--hp", "batch_size=32", "--hp", "buffer_size=2000",
           "--hp", "policy_kwargs.net_arch=[16, 16]"]  # fmt: skip
# Multiples of the 4 envs' step, so that evaluations fall on round numbers.
WATCH = ["--eval-every", "200", "--eval-episodes", "1", "--final-episodes", "2", "--checkpoint-every", "200",
         "--no-progress"]  # fmt: skip


def _curve_steps(out):
    return [row["steps"] for row in curves.read_learning_curve(out / "learning_curve.csv")]


@pytest.fixture(scope="module")
def sac_run(tmp_path_factory):
    """A 500-step SAC run, then resumed to 1000 steps."""
    out = tmp_path_factory.mktemp("train") / "sac"
    assert main(["train", "sac", "--steps", "500", "--out", str(out), *SHORT_EPISODES, *TINY_HP, *WATCH]) == 0
    first = {
        "curve": _curve_steps(out),
        "state": json.loads((out / "checkpoint" / "state.json").read_text()),
        "files": sorted(p.name for p in out.rglob("*") if p.is_file()),
    }
    assert main(["train", "sac", "--steps", "1000", "--out", str(out), "--resume", *WATCH]) == 0
    return out, first


def test_train_writes_model_curve_and_checkpoint(sac_run):
    out, first = sac_run
    for name in ("config.json", "learning_curve.csv", "learning_curve.png", "model.zip", "final_eval.json",
                 "model_500.zip", "replay_buffer_500.pkl", "state.json"):  # fmt: skip
        assert name in first["files"]
    assert first["state"]["model"] == "model_500.zip" and first["state"]["replay_buffer"] == "replay_buffer_500.pkl"
    assert first["curve"] == [0, 200, 400, 500]  # and at the end
    assert first["state"]["steps"] == 500
    final = json.loads((out / "final_eval.json").read_text())
    assert final["aggregate"]["episodes"] == 2 and final["seed"] == train.EVAL_SEED
    with zipfile.ZipFile(out / "model.zip") as archive:
        assert "policy.pth" in archive.namelist()


def test_the_best_evaluations_model_is_kept_beside_the_last(sac_run):
    out, first = sac_run
    assert "best_model.zip" in first["files"]
    rows = curves.read_learning_curve(out / "learning_curve.csv")
    best = max(rows, key=lambda r: (r["success_rate"], r["return_mean"]))  # the first of equals
    assert trained.algorithm_class("sac").load(out / "best_model.zip", device="cpu").num_timesteps == best["steps"]


def test_resume_continues_where_the_checkpoint_left_off(sac_run):
    out, _ = sac_run
    assert _curve_steps(out) == [0, 200, 400, 500, 600, 800, 1000]
    rows = curves.read_learning_curve(out / "learning_curve.csv")
    assert all(
        a["wall_time_s"] < b["wall_time_s"] for a, b in itertools.pairwise(rows)
    )  # wall time adds up too
    assert json.loads((out / "checkpoint" / "state.json").read_text())["steps"] == 1000
    model = trained.algorithm_class("sac").load(out / "model.zip", device="cpu")
    assert model.num_timesteps == 1000
    assert model.learning_starts == 100  # the saved run's hyperparameters, not the defaults
    assert sorted(p.name for p in (out / "checkpoint").iterdir()) == [
        "model_1000.zip", "replay_buffer_1000.pkl", "state.json"
    ]  # the older checkpoints' files are gone
    with open(out / "checkpoint" / "replay_buffer_1000.pkl", "rb") as f:
        buffer = pickle.load(f)
    assert buffer.pos * buffer.n_envs == 1000  # the first run's transitions were kept


def test_an_interrupted_run_resumes_from_its_checkpoint(tmp_path, monkeypatch, capsys):
    evaluate, calls = train._evaluate_model, []

    def interrupted_at_the_third(*args, **kwargs):  # as Ctrl-C (or SIGTERM) at 400 steps
        calls.append(None)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return evaluate(*args, **kwargs)

    monkeypatch.setattr(train, "_evaluate_model", interrupted_at_the_third)
    out, args = tmp_path / "sac", [*SHORT_EPISODES, *TINY_HP, *WATCH]
    assert main(["train", "sac", "--steps", "1000", "--out", str(out), *args]) == 130
    assert "--resume" in capsys.readouterr().err
    assert json.loads((out / "checkpoint" / "state.json").read_text())["steps"] == 400
    assert not (out / "model.zip").exists()
    monkeypatch.undo()
    assert main(["train", "sac", "--steps", "600", "--out", str(out), "--resume", *WATCH]) == 0
    assert _curve_steps(out) == [0, 200, 600]
    assert trained.algorithm_class("sac").load(out / "model.zip").num_timesteps == 600


def test_a_run_is_not_overwritten_and_resume_needs_the_same_settings(sac_run, capsys):
    out, _ = sac_run
    assert main(["train", "sac", "--steps", "500", *TINY_HP, "--out", str(out), "--no-progress"]) == 2
    assert "--resume" in capsys.readouterr().err
    assert main(["train", "sac", "--out", str(out), "--resume", "--hp", "gamma=0.9"]) == 2
    assert "hp" in capsys.readouterr().err
    assert main(["train", "td3", "--out", str(out), "--resume"]) == 2


def test_resume_without_a_checkpoint_is_an_error(tmp_path, capsys):
    assert main(["train", "sac", "--out", str(tmp_path), "--resume"]) == 2
    assert "nothing to resume" in capsys.readouterr().err


def test_unknown_algorithm_lists_the_allowed(tmp_path, capsys):
    assert main(["train", "a2c", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "a2c" in err and "['ppo', 'sac', 'td3']" in err
    with pytest.raises(ValueError, match="allowed"):
        trained.algorithm_class("dqn")


def test_ppo_trains_without_a_replay_buffer_and_leaves_no_temp_folder(tmp_path, monkeypatch):
    temp = tmp_path / "temp"
    temp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(temp))  # SB3's default logger makes SB3-<time> there
    out = tmp_path / "ppo"
    hp = ["--num-envs", "2", "--hp", "n_steps=64", "--hp", "batch_size=64", "--hp", "n_epochs=1"]
    watch = ["--eval-every", "128", "--eval-episodes", "1", "--final-episodes", "1", "--no-progress"]
    assert main(["train", "ppo", "--steps", "256", "--out", str(out), *hp, *SHORT_EPISODES, *watch]) == 0
    assert (out / "model.zip").exists() and not list((out / "checkpoint").glob("replay_buffer*"))
    assert _curve_steps(out) == [0, 128, 256]
    assert not list(temp.glob("SB3-*"))


def test_parse_hyperparameters_nests_dotted_keys():
    hp = hyperparameters.parse_hyperparameters(["gamma=0.995", "ent_coef=auto_0.1", "policy_kwargs.net_arch=[64, 64]"])
    assert hp == {"gamma": 0.995, "ent_coef": "auto_0.1", "policy_kwargs": {"net_arch": [64, 64]}}
    merged = hyperparameters.hyperparameters("sac", hp)
    assert merged["gamma"] == 0.995 and merged["batch_size"] == hyperparameters.HYPERPARAMETERS["sac"]["batch_size"]
    assert merged["policy_kwargs"] == {"net_arch": [64, 64]}
    assert hyperparameters.HYPERPARAMETERS["sac"]["gamma"] == 0.99  # the defaults are not touched


@pytest.mark.parametrize("items", [["gamma"], ["=1"], ["gamma=1", "gamma.x=2"]])
def test_bad_hyperparameter_items_raise(items):
    with pytest.raises(ValueError, match="--hp"):
        hyperparameters.parse_hyperparameters(items)


def test_unknown_hyperparameter_lists_the_allowed():
    with pytest.raises(ValueError, match=r"unknown sac hyperparameter\(s\) \['n_epochs'\]; allowed: .*gamma"):
        hyperparameters.hyperparameters("sac", {"n_epochs": 3})


def test_help_documents_the_hyperparameters(capsys):
    assert main(["train", "--help"]) == 0
    text = capsys.readouterr().out
    assert "gradient_steps=2" in text and "--hp" in text and "ppo: 32 envs" in text


def test_a_trained_model_is_a_policy(sac_run):
    out, _ = sac_run
    env = gym.make("RotaryInvertedPendulum-v1")
    policy = make_policy("sac", env, path=out / "model.zip")
    obs, _ = env.reset(seed=3)
    action, _ = policy.predict(obs)
    expected, _ = policy.model.predict(obs, deterministic=True)
    np.testing.assert_array_equal(action, expected)
    assert policy.act(observation_to_state(obs, "trig")) == pytest.approx(float(action[0]) * 0.45, abs=1e-6)
    assert isinstance(
        trained.load_sb3_policy(out / "model.zip", env), trained.SB3Policy
    )  # algorithm read from the file


def _models(env):
    from stable_baselines3 import PPO, TD3

    yield trained.load_sac(env).model
    yield trained.load_ppo(env).model
    yield TD3("MlpPolicy", env, seed=0, device="cpu")
    yield PPO("MlpPolicy", env, seed=0, device="cpu", use_sde=True)  # gSDE: SB3's own predict


def test_predict_gives_the_bits_of_the_models_predict():
    """The fast deterministic path against stable-baselines3's ``predict``, one observation
    and batches, with the model left in training mode as ``learn`` leaves it."""
    env = gym.make("RotaryInvertedPendulum-v1")
    observations = np.random.default_rng(0).uniform(-1, 1, (257, 6)).astype(np.float32)
    observations[:, 4:] *= 30.0
    for model in _models(env.unwrapped):
        model.policy.set_training_mode(True)
        policy = trained.SB3Policy(model, env.unwrapped)
        for batch in (observations[0], observations[:1], observations[:3], observations):
            ours, state = policy.predict(batch)
            theirs, _ = model.predict(batch, deterministic=True)
            assert state is None and ours.shape == theirs.shape and ours.dtype == theirs.dtype
            np.testing.assert_array_equal(ours, theirs, err_msg=type(model).__name__)
        assert (policy._mean_action is None) == model.use_sde
    import torch

    torch.set_num_threads(2)
    policy.predict(observations)  # on one thread (see SB3Policy.predict), and torch's setting kept
    assert torch.get_num_threads() == 2


def test_a_model_needs_its_observation_layout(sac_run):
    out, _ = sac_run
    with pytest.raises(ValueError, match="observation_space"):
        trained.load_sb3_policy(out / "model.zip", gym.make("RotaryInvertedPendulum-v1", obs_mode="angles"))


def test_a_missing_model_says_how_to_get_one(tmp_path):
    with pytest.raises(ValueError, match="rip-gym train"):
        make_policy("td3", gym.make("RotaryInvertedPendulum-v1"), path=tmp_path / "none.zip")


@pytest.mark.parametrize("mode", ["trig", "angles"])
def test_state_to_observation_inverts_observation_to_state(mode):
    state = np.array([2.0, -1.0, 3.5, -7.0])
    np.testing.assert_allclose(
        observation_to_state(state_to_observation(state, mode), mode), state, rtol=1e-6
    )


def test_the_shipped_sac_model_swings_up():
    from rip_gym.evaluation.evaluate import evaluate

    report = evaluate("sac", episodes=2, seed=train.EVAL_SEED, progress=False)
    assert report["aggregate"]["swung_up"] == 2


@pytest.mark.parametrize("killed_before", ["model", "state"])
def test_a_kill_during_a_checkpoint_leaves_a_model_and_buffer_of_one_step(tmp_path, monkeypatch, killed_before):
    out = tmp_path / "sac"
    write_json, atomic_open = train.write_json, train.atomic_open

    def kill_at_400(path, *data):
        state_at_400 = bool(data) and path.name == "state.json" and data[0]["steps"] == 400
        if (state_at_400 and killed_before == "state") or (path.name == "model_400.zip" and killed_before == "model"):
            raise SystemExit("killed")  # as a kill -9 in the middle of the checkpoint at step 400
        return (write_json if data else atomic_open)(path, *data)

    monkeypatch.setattr(train, "write_json", kill_at_400)
    monkeypatch.setattr(train, "atomic_open", kill_at_400)
    with pytest.raises(SystemExit):
        main(["train", "sac", "--steps", "600", "--out", str(out), *SHORT_EPISODES, *TINY_HP, *WATCH])
    state = json.loads((out / "checkpoint" / "state.json").read_text())
    model = trained.algorithm_class("sac").load(out / "checkpoint" / state["model"], device="cpu")
    with open(out / "checkpoint" / state["replay_buffer"], "rb") as f:
        buffer = pickle.load(f)
    assert state["steps"] == model.num_timesteps == buffer.pos * buffer.n_envs == 200
    monkeypatch.undo()
    assert main(["train", "sac", "--steps", "600", "--out", str(out), "--resume", *WATCH]) == 0
    assert json.loads((out / "checkpoint" / "state.json").read_text())["steps"] == 600


def test_warm_up_predicts_once_and_forgets_it():
    from rip_gym.policies.base import warm_up

    env = gym.make(rip_gym.ENV_ID)
    warmed, fresh = make_policy("nmpc-alone-washout", env), make_policy("nmpc-alone-washout", env)
    warm_up(warmed, "trig")
    assert not warmed.input_sequence.any()  # the zero initial guess again
    obs, _ = env.reset(seed=2)
    np.testing.assert_array_equal(warmed.predict(obs)[0], fresh.predict(obs)[0])
