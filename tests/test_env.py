"""The Gymnasium environment: registration, spaces, sensing, reward, seeding, errors."""

import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import rip_gym
from rip_gym.envs.env import RotaryInvertedPendulumEnv
from rip_gym.model.dynamics import energy
from rip_gym.model.params import get_params

ID = rip_gym.ENV_ID
Q = 2 * np.pi / 1024

OPTIONS = [
    {},
    {"obs_mode": "angles"},
    {"velocity_estimator": "euler"},
    {"velocity_estimator": "exact", "encoder_counts": None},
    {"randomize": 0.1, "angle_noise": 1e-3, "velocity_noise": 0.05},
    {"params": "jung_wen_2003_printed", "dt": 0.004, "substeps": 2, "arm_limit": 3.0},
]


def run(env, actions, seed=0, options=None):
    obs, info = env.reset(seed=seed, options=options)
    out = [(obs, 0.0, info["state"])]
    for a in actions:
        obs, r, term, trunc, info = env.step(np.array([a], dtype=np.float32))
        out.append((obs, r, info["state"]))
    return out


@pytest.mark.parametrize("kwargs", OPTIONS, ids=lambda k: ",".join(k) or "default")
def test_gymnasium_and_sb3_checkers_pass_without_warnings(kwargs):
    # imported here, outside the warnings filter: at the top it made collecting any test import torch
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(gym.make(ID, **kwargs).unwrapped)
        check_env(gym.make(ID, render_mode="rgb_array", **kwargs).unwrapped)
        sb3_check_env(gym.make(ID, **kwargs), warn=True)


def test_registered_without_import_in_a_fresh_interpreter():
    code = (
        "import gymnasium as gym, sys\n"
        "env = gym.make('rip_gym:RotaryInvertedPendulum-v1')\n"
        "assert 'rip_gym' in sys.modules and env.spec.max_episode_steps == 1000\n"
        "print(type(env.unwrapped).__name__)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "RotaryInvertedPendulumEnv"


def test_truncates_after_max_episode_steps_and_honours_override():
    for limit, kwargs in ((1000, {}), (7, {"max_episode_steps": 7})):
        env = gym.make(ID, **kwargs)
        env.reset(seed=0)
        steps, trunc = 0, False
        while not trunc:
            _, _, term, trunc, _ = env.step(env.action_space.sample())
            assert not term
            steps += 1
        assert steps == limit


def test_arm_limit_terminates():
    env = gym.make(ID, arm_limit=0.5)
    env.reset(seed=0)
    for step in range(400):
        _, _, term, _, info = env.step(np.ones(1, np.float32))
        if term:
            break
    assert term and abs(info["state"][0]) > 0.5
    assert step > 5


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_action_raises_and_changes_nothing(bad):
    env = gym.make(ID)
    env.reset(seed=1)
    before = env.unwrapped.sim.W.copy()
    with pytest.raises(ValueError, match=r"finite.*\[-1, 1\]"):
        env.step(np.array([bad], dtype=np.float32))
    np.testing.assert_array_equal(env.unwrapped.sim.W, before)


@pytest.mark.parametrize("bad", [np.zeros(2), np.zeros((1, 1)), [], "left", None])
def test_wrong_action_shape_raises_naming_the_shape(bad):
    env = gym.make(ID)
    env.reset(seed=1)
    with pytest.raises(ValueError, match=r"shape \(1,\).*\[-1, 1\]"):
        env.step(bad)


def test_scalar_action_accepted_and_actions_beyond_one_saturate():
    env = gym.make(ID)
    a = run(env, [1.0] * 50, seed=3)
    env.reset(seed=3)
    for _ in range(50):
        _, _, _, _, info = env.step(7.5)
    np.testing.assert_array_equal(info["state"], a[-1][2])
    assert info["torque"] == pytest.approx(0.45)
    env.step(-3.0)
    assert env.unwrapped.sim.W[0, 12] == pytest.approx(-0.45)


def test_step_before_reset_raises():
    with pytest.raises(RuntimeError, match="reset"):
        RotaryInvertedPendulumEnv().step(np.zeros(1))


def test_reset_state_option_starts_exactly_there():
    env = gym.make(ID, encoder_counts=None, velocity_estimator="exact", obs_mode="angles")
    start = (0.3, 1.2, -0.5, 2.0)
    obs, info = env.reset(seed=0, options={"state": start})
    np.testing.assert_allclose(info["state"], start, rtol=0, atol=1e-14)
    np.testing.assert_allclose(obs, start, rtol=0, atol=1e-6)
    with pytest.raises(ValueError, match="4 finite numbers"):
        env.reset(options={"state": (0.0, np.nan, 0.0, 0.0)})


def test_default_start_is_hanging_at_rest_with_small_seeded_noise():
    env = gym.make(ID)
    starts = np.array([env.reset(seed=s)[1]["state"] for s in range(20)])
    assert np.all(np.abs(starts[:, [0, 2, 3]]) <= 0.05)
    assert np.all(np.abs(starts[:, 1] + np.pi / 2) <= 0.05)
    assert len(np.unique(starts[:, 1])) == 20
    np.testing.assert_array_equal(env.reset(seed=4)[1]["state"], starts[4])


@pytest.mark.parametrize("kwargs", OPTIONS, ids=lambda k: ",".join(k) or "default")
def test_same_seed_same_trajectory_bit_for_bit(kwargs):
    actions = np.random.default_rng(0).uniform(-1, 1, 300)
    a = run(gym.make(ID, **kwargs), actions, seed=11)
    b = run(gym.make(ID, **kwargs), actions, seed=11)
    c = run(gym.make(ID, **kwargs), actions, seed=12)
    for (oa, ra, sa), (ob, rb, sb) in zip(a, b):
        np.testing.assert_array_equal(oa, ob)
        np.testing.assert_array_equal(sa, sb)
        assert ra == rb
    assert not np.array_equal(a[-1][2], c[-1][2])


def test_observation_holds_only_the_sensor_readings():
    env = gym.make(ID, obs_mode="angles", velocity_estimator="euler")
    obs, info = env.reset(seed=2)
    prev = np.round(info["state"][:2] / Q) * Q
    for a in np.linspace(-1, 1, 200):
        obs, _, _, _, info = env.step(np.array([a], np.float32))
        meas = np.round(info["state"][:2] / Q) * Q
        wrapped = (meas + np.pi) % (2 * np.pi) - np.pi
        np.testing.assert_allclose(obs[:2], wrapped, atol=1e-6)
        np.testing.assert_allclose(obs[2:], (meas - prev) / 0.005, rtol=1e-5, atol=1e-4)
        prev = meas
    trig = gym.make(ID)
    obs, info = trig.reset(seed=2)
    for _ in range(100):
        obs, _, _, _, info = trig.step(np.array([0.8], np.float32))
    meas = np.round(info["state"][:2] / Q) * Q
    expected = [np.cos(meas[0]), np.sin(meas[0]), np.cos(meas[1]), np.sin(meas[1])]
    np.testing.assert_allclose(obs[:4], expected, atol=1e-6)
    assert trig.observation_space.contains(obs)


def test_washout_velocity_tracks_the_true_velocity_with_lag():
    env = gym.make(ID, obs_mode="angles")
    env.reset(seed=0)
    est, true = [], []
    for k in range(600):
        obs, _, _, _, info = env.step(np.array([np.sign(np.sin(k / 40))], np.float32))
        est.append(obs[2:])
        true.append(info["state"][2:])
    est, true = np.array(est)[100:], np.array(true)[100:]
    err = np.abs(est - true).mean(axis=0) / np.abs(true).mean(axis=0)
    assert np.all(err < 0.25), err
    assert env.unwrapped.sim.velocity_estimator == "washout"


def test_reward_formula_from_true_state():
    weights = {"upright": 2.0, "arm_angle": 0.1, "arm_velocity": 0.01, "pendulum_velocity": 0.02, "torque": 0.3}
    env = gym.make(ID, reward_weights=weights)
    env.reset(seed=5)
    for a in (0.5, -1.0, 2.0):
        _, r, _, _, info = env.step(np.array([a], np.float32))
        th1, th2, w1, w2 = info["state"]
        sat = np.clip(a, -1, 1)
        wrapped = (th1 + np.pi) % (2 * np.pi) - np.pi
        expected = 2 * np.sin(th2) - 0.1 * wrapped**2 - 0.01 * w1**2 - 0.02 * w2**2 - 0.3 * sat**2
        assert r == pytest.approx(expected, rel=1e-12)
    upright = gym.make(ID).unwrapped
    upright.reset(options={"state": (0, np.pi / 2, 0, 0)})
    assert upright.step(np.zeros(1))[1] == pytest.approx(1.0, abs=1e-4)


def test_plant_parameters_belong_to_the_env():
    actions = np.full(200, 0.7)
    nominal = run(gym.make(ID), actions, seed=0)[-1][2]
    heavier = run(gym.make(ID, params={"m2": 0.05}), actions, seed=0)[-1][2]
    printed = run(gym.make(ID, params="jung_wen_2003_printed"), actions, seed=0)[-1][2]
    assert not np.allclose(nominal, heavier) and not np.allclose(nominal, printed)
    assert gym.make(ID, params={"m2": 0.05}).unwrapped.params.m2 == 0.05


def test_randomize_draws_each_episode_within_the_spread_from_np_random():
    env = gym.make(ID, randomize={"m2": 0.2, "Fv1": 0.5}).unwrapped
    nominal = get_params().packed()
    draws = []
    for seed in range(30):
        env.reset(seed=seed)
        draws.append(env.sim.K[0].copy())
    draws = np.array(draws)
    m22_nom = nominal[6]
    assert np.all(np.abs(draws[:, 8] / nominal[8] - 1) <= 0.5)
    assert np.all(np.abs(draws[:, 6] - m22_nom) > 0) and len(np.unique(draws[:, 8])) == 30
    np.testing.assert_array_equal(draws[:, 9], nominal[9])  # Fc1 not randomized
    env.reset(seed=3)
    np.testing.assert_array_equal(env.sim.K[0], draws[3])


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"params": "nope"}, "allowed"),
        ({"params": {"m1": -1.0}}, "m1"),
        ({"params": {"mass": 1.0}}, "allowed"),
        ({"dt": 0.0}, "dt"),
        ({"dt": float("nan")}, "dt"),
        ({"substeps": 0}, "substeps"),
        ({"substeps": 1.5}, "substeps"),
        ({"torque_limit": -0.45}, "torque_limit"),
        ({"encoder_counts": 0}, "encoder_counts"),
        ({"encoder_counts": (1024, 512, 256)}, "pair"),
        ({"velocity_estimator": "kalman"}, "allowed"),
        ({"washout_cutoff": 0}, "washout_cutoff"),
        ({"angle_noise": -1}, "angle_noise"),
        ({"randomize": 1.5}, "< 1"),
        ({"randomize": {"mass": 0.1}}, "allowed"),
        ({"obs_mode": "pixels"}, "allowed"),
        ({"reward_weights": {"speed": 1.0}}, "allowed"),
        ({"reward_weights": {"torque": float("inf")}}, "finite"),
        ({"arm_limit": 0}, "arm_limit"),
        ({"render_mode": "ascii"}, "allowed"),
    ],
)
def test_impossible_settings_raise_a_clear_error(kwargs, match):
    with pytest.raises(ValueError, match=match):
        RotaryInvertedPendulumEnv(**kwargs)


def test_encoder_pair_and_ideal_sensing():
    env = gym.make(ID, obs_mode="angles", encoder_counts=(4096, None), velocity_estimator="exact")
    obs, info = env.reset(seed=0, options={"state": (0.1234567, -1.0, 0.3, -0.2)})
    q = 2 * np.pi / 4096
    assert obs[0] == pytest.approx(np.round(0.1234567 / q) * q, abs=1e-7)
    assert obs[1] == pytest.approx(-1.0, abs=1e-7)
    np.testing.assert_allclose(obs[2:], (0.3, -0.2), atol=1e-6)


def test_sensor_noise_is_seeded_and_on_the_readings():
    env = gym.make(ID, obs_mode="angles", encoder_counts=None, angle_noise=0.01, velocity_estimator="exact")
    obs, info = env.reset(seed=0, options={"state": (0.0, -np.pi / 2, 0.0, 0.0)})
    errs = []
    for _ in range(400):
        obs, _, _, _, info = env.step(np.zeros(1, np.float32))
        errs.append(obs[1] - info["state"][1])
    assert 0.007 < np.std(errs) < 0.013


def test_passive_free_swing_loses_energy_only_to_friction():
    env = gym.make(ID, params={"Fv1": 0.0, "Fc1": 0.0, "Fv2": 0.0}, substeps=8).unwrapped
    _, info = env.reset(options={"state": (0.0, 0.0, 0.0, 0.0)})
    e0 = energy(info["state"], env.params)
    for _ in range(1000):
        _, _, _, _, info = env.step(np.zeros(1))
    scale = env.params.m2 * env.params.g * env.params.lc2  # e0 is 0 here: measure against m2 g lc2
    assert abs(energy(info["state"], env.params) - e0) < 1e-8 * scale


def test_render_rgb_array_frame_and_fps():
    env = gym.make(ID, render_mode="rgb_array")
    env.reset(seed=0)
    env.step(np.ones(1, np.float32))
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.std() > 5
    assert env.metadata["render_fps"] == 200
    assert gym.make(ID, dt=0.01).metadata["render_fps"] == 100
    env.close()


def test_no_nan_over_a_million_steps_of_random_torque():
    envs = gym.make_vec(ID, num_envs=500, max_episode_steps=2000)
    envs.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(2000):
        obs, *_, info = envs.step(rng.uniform(-1, 1, (500, 1)))
    assert np.all(np.isfinite(envs.unwrapped.sim.W))
    assert np.all(np.isfinite(obs))


def test_unknown_keyword_names_the_allowed_ones():
    with pytest.raises(ValueError, match=r"unknown env keyword.*'colour'.*allowed.*encoder_counts.*max_episode_steps"):
        gym.make(ID, colour="red")
    with pytest.raises(ValueError, match=r"unknown env keyword.*allowed.*autoreset_mode"):
        gym.make_vec(ID, num_envs=2, colour="red")


def test_input_disturbance_acts_beside_the_amplifier_and_is_seeded():
    kwargs = {"encoder_counts": None, "velocity_estimator": "exact"}
    biased = run(gym.make(ID, torque_bias=0.45 / 4, **kwargs), [0.0] * 100, seed=0)[-1][2]
    commanded = run(gym.make(ID, **kwargs), [0.25] * 100, seed=0)[-1][2]  # the same torque, exactly
    np.testing.assert_array_equal(biased, commanded)
    env = gym.make(ID, torque_bias=0.5, **kwargs)
    env.reset(seed=0)
    assert env.step(np.ones(1, np.float32))[4]["torque"] == pytest.approx(0.45)  # not in info, not saturated
    noisy = [run(gym.make(ID, torque_noise=0.05), [0.0] * 100, seed=s)[-1][2] for s in (3, 3, 4)]
    np.testing.assert_array_equal(noisy[0], noisy[1])
    assert not np.array_equal(noisy[0], noisy[2])
    quiet = run(gym.make(ID), [0.0] * 100, seed=3)[-1][2]
    assert not np.allclose(noisy[0], quiet)
    for bad in ({"torque_bias": float("nan")}, {"torque_noise": -1.0}):
        with pytest.raises(ValueError, match="torque_"):
            RotaryInvertedPendulumEnv(**bad)


def test_v0_is_v1_with_the_washout_cutoff_before_the_calibration():
    old, new = gym.make("RotaryInvertedPendulum-v0"), gym.make("RotaryInvertedPendulum-v1")
    assert (old.unwrapped.sim.washout_cutoff, new.unwrapped.sim.washout_cutoff) == (100.0, 200.0)
    same = gym.make("RotaryInvertedPendulum-v1", washout_cutoff=100.0)
    for env in (old, same):
        env.reset(seed=3)
    trajectories = [[env.step(np.array([0.3]))[0] for _ in range(50)] for env in (old, same)]
    np.testing.assert_array_equal(*trajectories)
    vec = gym.make_vec("RotaryInvertedPendulum-v0", num_envs=2, vectorization_mode="vector_entry_point")
    assert vec.unwrapped.sim.washout_cutoff == 100.0
