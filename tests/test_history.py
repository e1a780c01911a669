"""RL that copes without being told (issue 28, item 3): the observation history, the
per-episode draws of ``randomize`` (delay, lag, parameter scales), ``rip-gym train
--randomize``, and a model trained with a history run on a plain env."""

import json
import math
import pathlib
import warnings

import gymnasium as gym
import numpy as np
import pytest

import rip_gym
from rip_gym.cli.main import main
from rip_gym.envs.env import RotaryInvertedPendulumEnv
from rip_gym.envs.make import make_env, parse_randomize, randomize_from, with_randomize
from rip_gym.envs.vector import RotaryInvertedPendulumVectorEnv
from rip_gym.policies import trained
from said import said_lines

ID = rip_gym.ENV_ID
DRAWN = {"action_delay": [0.004, 0.016], "torque_lag": [0.0, 0.02]}
HISTORY = {"commands": 3, "observations": 2}


def _steps(env, actions, seed):
    obs, info = env.reset(seed=seed)
    out = [(obs, info)]
    for a in actions:
        obs, _, _, _, info = env.step(np.array([a], dtype=np.float32))
        out.append((obs, info))
    return out


def test_the_history_is_the_commands_sent_and_the_observations_seen_newest_first():
    actions = [0.5, -2.0, 0.25, 1.5]  # -2 and 1.5 saturate: the commands applied are -1 and 1
    plain = [obs for obs, _ in _steps(gym.make(ID), actions, seed=4)]
    told = [obs for obs, _ in _steps(gym.make(ID, history={"commands": 2, "observations": 1}), actions, seed=4)]
    # worked by hand: [observation, command t-1, command t-2, observation t-1]
    commands = [(0, 0), (0.5, 0), (-1, 0.5), (0.25, -1), (1, 0.25)]
    for t, obs in enumerate(told):
        previous = plain[max(t - 1, 0)]  # after the reset: the first observation
        expected = np.concatenate([plain[t], np.array(commands[t], dtype=np.float32), previous])
        np.testing.assert_array_equal(obs, expected)
    assert gym.make(ID, history=5).observation_space.shape == (11,)  # an int: commands alone


def test_the_history_leaves_the_physics_and_the_stream_alone():
    actions = np.random.default_rng(1).uniform(-1, 1, 50)
    kwargs = {"velocity_noise": 0.1, "randomize": 0.05}
    plain = _steps(gym.make(ID, **kwargs), actions, seed=2)
    told = _steps(gym.make(ID, history=HISTORY, **kwargs), actions, seed=2)
    for (a, info_a), (b, info_b) in zip(plain, told):
        np.testing.assert_array_equal(a, b[:6])
        np.testing.assert_array_equal(info_a["state"], info_b["state"])


@pytest.mark.parametrize("kwargs", [{"history": HISTORY}, {"history": 4, "randomize": {**DRAWN, "m2": [0.9, 1.1]}}])
def test_gymnasium_and_sb3_checkers_pass_without_warnings(kwargs):
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(gym.make(ID, **kwargs).unwrapped, skip_render_check=True)
        sb3_check_env(gym.make(ID, **kwargs), warn=True)


def test_each_episode_draws_its_delay_and_lag_and_runs_as_an_env_given_them():
    env = RotaryInvertedPendulumEnv(randomize=DRAWN)
    actions = np.random.default_rng(0).uniform(-1, 1, 60)
    drawn = []
    for seed in range(4):
        out = _steps(env, actions, seed)
        keywords = env.sim.episode_keywords[0]
        drawn.append(keywords)
        assert 0.004 <= keywords["action_delay"] <= 0.016 and 0.0 <= keywords["torque_lag"] <= 0.02
        twin = _steps(RotaryInvertedPendulumEnv(**keywords), actions, seed)
        for (obs, info), (obs_twin, info_twin) in zip(out, twin):
            np.testing.assert_array_equal(obs, obs_twin)
            assert info["torque"] == info_twin["torque"]
    assert len({d["action_delay"] for d in drawn}) == 4  # a new draw each episode
    env.reset(seed=2)
    assert env.sim.episode_keywords[0] == drawn[2]  # from the seeded generator: reproducible


def test_a_parameter_scale_is_drawn_within_its_range():
    nominal = rip_gym.get_params().packed()
    env = gym.make(ID, randomize={"m2": [0.8, 1.2]}).unwrapped
    scales = []
    for seed in range(8):
        env.reset(seed=seed)
        scales.append(env.sim.K[0, 7] / nominal[7])  # m2·g·lc2: the mass's scale
    assert np.all((0.8 - 1e-12 <= np.array(scales)) & (np.array(scales) <= 1.2 + 1e-12))
    assert np.ptp(scales) > 0.15  # spread over the range, a new draw each episode
    env.reset(seed=3)
    assert env.sim.K[0, 7] / nominal[7] == scales[3]


def test_the_vector_env_is_the_single_env_across_autoresets_with_history_and_draws():
    kwargs = {"history": HISTORY, "randomize": {**DRAWN, "m2": [0.9, 1.1]}, "velocity_noise": 0.05,
              "max_episode_steps": 25}  # fmt: skip
    native = RotaryInvertedPendulumVectorEnv(3, **kwargs)
    sync = gym.vector.SyncVectorEnv([lambda: RotaryInvertedPendulumEnv(**kwargs) for _ in range(3)])
    for x, y in zip(native.reset(seed=5)[:1], sync.reset(seed=5)[:1]):
        np.testing.assert_array_equal(x, y)
    for a in np.random.default_rng(3).uniform(-1.2, 1.2, (80, 3, 1)):
        out_n, out_s = native.step(a), sync.step(a)
        for x, y in zip(out_n[:4], out_s[:4]):
            np.testing.assert_array_equal(x, y)
        np.testing.assert_array_equal(out_n[4]["torque"], out_s[4]["torque"])


def test_the_sb3_adapter_ends_an_episode_with_its_history():
    from rip_gym.envs.sb3 import SB3VecEnv

    venv = SB3VecEnv(2, history=HISTORY, randomize=DRAWN, max_episode_steps=10)
    single = RotaryInvertedPendulumEnv(history=HISTORY, randomize=DRAWN, max_episode_steps=10)
    venv.seed(8)
    venv.reset()
    single.reset(seed=8)
    for _ in range(10):
        venv.step_async(np.full((2, 1), 0.3))
        _, _, dones, infos = venv.step_wait()
        last = single.step(np.array([0.3]))[0]
    assert dones.all()
    np.testing.assert_array_equal(infos[0]["terminal_observation"], last)


@pytest.mark.parametrize(
    "kwargs, words",
    [
        ({"randomize": {"action_delay": [0.02, 0.01]}}, r"low end above its high end; allowed: low <= high"),
        ({"randomize": {"torque_lag": [0.0, math.nan]}}, r"torque_lag.*finite"),
        ({"randomize": {"action_delay": 0.01}}, r"must be a \[low, high\] pair of seconds"),
        ({"randomize": {"m2": [0.0, 1.1]}}, r"randomize\['m2'\] \(a scale \[low, high\]\) must be .* > 0"),
        ({"randomize": {"delay": [0, 1]}}, r"unknown parameter\(s\) \['delay'\]; allowed: .*'action_delay', 'torque_lag'"),
        ({"randomize": DRAWN, "action_delay": 0.01}, r"both set it; allowed: one of them"),
        ({"randomize": {"action_delay": [0.0, 6.0]}}, r"action_delay = 6 s is not shorter than the episode"),
        ({"history": -1}, r"history\['commands'\] must be an integer"),
        ({"history": {"past": 2}}, r"history has unknown keys \['past'\]; allowed: \['commands', 'observations'\]"),
    ],
)
def test_bad_history_and_draws_are_refused_naming_what_is_allowed(kwargs, words):
    with pytest.raises(ValueError, match=words):
        make_env(**kwargs)


def test_without_the_new_keywords_the_observation_and_the_work_row_are_as_before():
    sim = gym.make(ID).unwrapped.sim
    assert sim.history is None and sim._sensed is sim.obs and sim.W.shape == (1, 16)
    assert sim.drawn == {} and sim.episode_keywords == [{}]


@pytest.mark.parametrize(
    "items, words",
    [
        (["foo=0-1"], r"unknown key 'foo'; allowed: \['action_delay', 'torque_lag', 'params.NAME'\]"),
        (["params.mass=0.8-1.2"], r"unknown key 'params.mass'"),
        (["action_delay=0.03-0.01"], r"LOW <= HIGH, got '0.03-0.01'"),
        (["action_delay=nan-0.01"], r"must be finite"),
        (["action_delay=0.01"], r"takes KEY=LOW-HIGH"),
        (["torque_lag=0-0.01", "torque_lag=0-0.02"], r"'torque_lag' twice"),
    ],
)
def test_bad_randomize_items_are_one_line_naming_what_is_allowed(items, words, capsys):
    with pytest.raises(ValueError, match=words):
        parse_randomize(items)
    assert main(["train", "sac", "--steps", "10", "--randomize", *items, "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert len(said_lines(err)) == 1 and "rip-gym train: error:" in err


def test_randomize_items_parse_to_the_env_keyword():
    parsed = parse_randomize(["action_delay=0-0.03", "torque_lag=1e-3-4e-2", "params.m2=0.8-1.2"])
    assert parsed == {"action_delay": [0.0, 0.03], "torque_lag": [0.001, 0.04], "m2": [0.8, 1.2]}
    assert with_randomize({"randomize": {"Fv1": 0.5}}, parsed)["randomize"] == {"Fv1": 0.5, **parsed}
    with pytest.raises(ValueError, match=r"--env randomize=0.1 and --randomize both set randomize"):
        with_randomize({"randomize": 0.1}, parsed)



#: An identification's file as ``rip-gym identify --actuator --params-out`` writes it (values of a run).
IDENTIFIED = {
    "params": {"m2": 0.0447, "lc2": 0.0511, "I13_2": 1.5e-7, "Fc2": 4e-11, "l2": 0.162},
    "std": {"m2": 2.1e-5, "lc2": 6.2e-6, "I13_2": 1.1e-7, "Fc2": 1.5e-6, "l2": None},
    "actuator": {"action_delay": 0.00495, "torque_lag": 3.8e-5, "sensor_delay": 0.0},
    "actuator_std": {"action_delay": 5.2e-5, "torque_lag": 5.2e-5, "sensor_delay": None},
}


def test_randomize_from_spans_sigmas_standard_errors_of_what_was_determined(tmp_path):
    path = tmp_path / "rig.json"
    path.write_text(json.dumps(IDENTIFIED))
    ranges = randomize_from(path, sigmas=2.0)
    # a scale of each parameter determined (2 std below its size); I13_2, Fc2 (above) and l2 (kept) are not drawn
    assert set(ranges) == {"m2", "lc2", "action_delay", "torque_lag"}
    assert ranges["m2"] == pytest.approx([1 - 2 * 2.1e-5 / 0.0447, 1 + 2 * 2.1e-5 / 0.0447], rel=1e-12)
    assert ranges["action_delay"] == pytest.approx([0.00495 - 1.04e-4, 0.00495 + 1.04e-4], rel=1e-12)
    assert ranges["torque_lag"] == pytest.approx([0.0, 3.8e-5 + 1.04e-4], rel=1e-12)  # not below 0
    env = make_env(params=str(path), randomize=ranges)
    env.reset(seed=0)
    drawn = env.unwrapped.sim.drawn
    assert 0.0447 * ranges["m2"][0] <= env.unwrapped.sim.params.m2 <= 0.0447 * ranges["m2"][1], drawn


def test_randomize_from_on_the_command_line_trains_around_the_file(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    pathlib.Path("rig.json").write_text(json.dumps(IDENTIFIED))
    argv = ["train", "sac", "--steps", "200", "--hp", "learning_starts=100", "--num-envs", "1", "--eval-every",
            "1000", "--eval-episodes", "1", "--final-episodes", "1", "--no-progress", "--out", "t"]
    assert main([*argv, "--randomize-from", "rig.json", "--randomize", "params.m2=0.5-2"]) == 0
    env = json.loads(pathlib.Path("t/config.json").read_text())["env"]
    assert env["params"] == "rig.json" and env["randomize"]["m2"] == [0.5, 2.0]  # --randomize replaces a key
    assert env["randomize"]["lc2"] == pytest.approx(randomize_from("rig.json")["lc2"])
    capsys.readouterr()
    for more, words in [
        (["--randomize-from", "rig.json", "--env", "params='other.json'"], "trains on its params, --env gives"),
        (["--sigmas", "2"], "--sigmas spans the standard errors of --randomize-from ID.json"),
        (["--randomize-from", "nonesuch.json"], "no such file: nonesuch.json"),
    ]:
        assert main([*argv[:-1], "t2", *more]) == 2
        lines = said_lines(capsys.readouterr().err)
        assert len(lines) == 1 and words in lines[0], lines
    pathlib.Path("bare.json").write_text(json.dumps({"params": IDENTIFIED["params"]}))
    with pytest.raises(ValueError, match=r"'bare.json' has no 'params' with their 'std'"):
        randomize_from("bare.json")

def _sac(env):
    from stable_baselines3 import SAC

    return SAC("MlpPolicy", env, seed=0, device="cpu", policy_kwargs={"net_arch": [16, 16]})


def test_a_model_trained_with_a_history_keeps_it_itself_on_a_plain_env():
    """Its actions on a plain env are the model's on the env with the history, bit for bit,
    one env and a batch across autoresets."""
    told = gym.make(ID, history=HISTORY, randomize=DRAWN)
    model = _sac(told)
    plain = gym.make(ID, randomize=DRAWN)
    policy = trained.SB3Policy(model, plain.unwrapped, HISTORY)
    assert policy.history is not None
    for seed in (0, 1):
        obs_t, _ = told.reset(seed=seed)
        obs_p, _ = plain.reset(seed=seed)
        for step in range(40):
            ours, _ = policy.predict(obs_p, episode_start=np.array([step == 0]))
            theirs, _ = model.predict(obs_t, deterministic=True)
            np.testing.assert_array_equal(ours, theirs)
            obs_t = told.step(theirs)[0]
            obs_p = plain.step(ours)[0]
    kwargs = {"randomize": DRAWN, "max_episode_steps": 15}
    told = RotaryInvertedPendulumVectorEnv(3, history=HISTORY, **kwargs)
    plain = RotaryInvertedPendulumVectorEnv(3, **kwargs)
    obs_t, obs_p = told.reset(seed=9)[0], plain.reset(seed=9)[0]
    starts, ended = np.ones(3, bool), np.zeros(3, bool)
    for _ in range(50):
        ours, _ = policy.predict(obs_p, episode_start=starts)
        theirs, _ = model.predict(obs_t, deterministic=True)
        np.testing.assert_array_equal(ours, theirs)
        obs_t = told.step(theirs)[0]
        obs_p, _, term, trunc, _ = plain.step(ours)
        # NextStep: the step after an episode's last observation returns the next one's first
        starts, ended = ended, term | trunc
    with pytest.raises(ValueError, match=r"(?s)observation_space .* history 2\)$"):
        trained.SB3Policy(model, gym.make(ID).unwrapped, 2)


def test_train_records_the_draws_and_its_model_keeps_the_history(tmp_path):
    out = tmp_path / "robust"
    argv = ["train", "sac", "--steps", "200", "--out", str(out), "--env", "max_episode_steps=50",
            "--env", "history.commands=4", "--randomize", "action_delay=0-0.01", "params.m2=0.9-1.1",
            "--hp", "learning_starts=100", "--hp", "batch_size=16", "--hp", "buffer_size=500",
            "--hp", "policy_kwargs.net_arch=[8, 8]", "--eval-every", "200", "--eval-episodes", "1",
            "--final-episodes", "1", "--no-progress"]  # fmt: skip
    assert main(argv) == 0
    env = json.loads((out / "config.json").read_text())["env"]
    assert env == {"max_episode_steps": 50, "history": {"commands": 4},
                   "randomize": {"action_delay": [0.0, 0.01], "m2": [0.9, 1.1]}}  # fmt: skip
    policy = trained.load_sb3_policy(out / "model.zip", gym.make(ID).unwrapped)
    assert policy.history.commands == 4 and policy.history.observations == 0


def test_the_shipped_robust_sac_reads_its_history_from_its_run_settings():
    from rip_gym.policies import make_policy

    settings = json.loads((trained.MODELS_DIR / "sac-robust.json").read_text())
    assert settings["env"]["randomize"] == {"action_delay": [0, 0.03], "torque_lag": [0, 0.04],
                                            "Fc1": [0.01, 10], "Fc2": [0.01, 10]}  # fmt: skip
    policy = make_policy("sac-robust", gym.make(ID))
    assert (policy.history.commands, policy.history.observations) == (10, 3)
    assert policy.model.observation_space.shape == (6 + 10 + 3 * 6,)
    assert trained.load_sac_robust.data_files == (trained.MODELS_DIR / "sac-robust.zip",
                                                  trained.MODELS_DIR / "sac-robust.json")  # fmt: skip


@pytest.mark.parametrize("kwargs", [{}, {"action_delay": 0.02}, {"torque_lag": 0.03}])
def test_the_shipped_robust_sac_swings_up_told_nothing_of_the_delay_or_the_lag(kwargs):
    from rip_gym.evaluation.evaluate import evaluate

    report = evaluate("sac-robust", kwargs, episodes=2, seed=10_000, progress=False)
    assert report["aggregate"]["swung_up"] == 2
