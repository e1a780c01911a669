"""Latency, actuator lag and pushes (rip_gym.sim.actuator): the env keywords action_delay,
sensor_delay, torque_lag and pushes, held against their definitions."""

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest

import rip_gym
from rip_gym.envs.env import RotaryInvertedPendulumEnv
from rip_gym.envs.make import make_env
from rip_gym.envs.vector import RotaryInvertedPendulumVectorEnv
from rip_gym.model.dynamics import energy
from rip_gym.model.params import get_params

DT = 0.005
REST = (0.0, -np.pi / 2, 0.0, 0.0)  # hanging at rest, exactly
ACTIONS = np.random.default_rng(3).uniform(-1, 1, 160)


def _run(actions, seed=0, start=None, **kwargs):
    """Observations, true states, applied torques and infos of one episode."""
    env = RotaryInvertedPendulumEnv(**kwargs)
    obs, info = env.reset(seed=seed, options=None if start is None else {"state": start})
    observations, states, torques, infos = [obs], [info["state"]], [info["torque"]], [info]
    for a in actions:
        obs, _, _, _, info = env.step(np.array([a]))
        observations.append(obs)
        states.append(info["state"])
        torques.append(info["torque"])
        infos.append(info)
    return np.array(observations), np.array(states), np.array(torques), infos


@pytest.mark.parametrize("periods, delay", [(2, 2 * DT), (3, 0.015), (1, DT)])  # 0.015/0.005 = 2.9999999999999996
def test_a_whole_period_action_delay_is_the_command_sequence_shifted_bit_for_bit(periods, delay):
    obs_d, states_d, torques_d, _ = _run(ACTIONS, action_delay=delay)
    shifted = np.concatenate([np.zeros(periods), ACTIONS[:-periods]])
    obs_s, states_s, torques_s, _ = _run(shifted)
    np.testing.assert_array_equal(obs_d, obs_s)
    np.testing.assert_array_equal(states_d, states_s)
    np.testing.assert_array_equal(torques_d, torques_s)
    assert np.all(torques_d[1 : periods + 1] == 0.0)  # before the first command arrives


def test_a_fractional_delay_lies_between_its_neighbours_and_switches_at_its_time():
    step = np.full(40, 0.5)  # a step command from rest
    arms = {}
    for periods in (1.0, 1.25, 1.5, 2.0):
        _, states, torques, _ = _run(step, start=REST, encoder_counts=None, action_delay=periods * DT)
        arms[periods] = states[:, 0]
        if periods == 1.25:
            # The command arrives 0.25 dt into the second period: a quarter held 0, the rest 0.5 limit.
            assert torques[1] == 0.0
            assert torques[2] == pytest.approx(0.75 * 0.5 * 0.45, rel=1e-12)
            assert np.all(torques[3:] == 0.5 * 0.45)
    moving = slice(3, None)  # the arm has moved in each
    assert np.all(arms[1.0][moving] > arms[1.25][moving])
    assert np.all(arms[1.25][moving] > arms[1.5][moving])
    assert np.all(arms[1.5][moving] > arms[2.0][moving])


def test_torque_lag_zero_is_no_lag_and_a_short_lag_converges_to_it():
    _, states_0, torques_0, _ = _run(ACTIONS[:60])
    _, states_z, torques_z, _ = _run(ACTIONS[:60], torque_lag=0.0)
    np.testing.assert_array_equal(states_z, states_0)
    np.testing.assert_array_equal(torques_z, torques_0)
    errors = [np.abs(_run(ACTIONS[:60], torque_lag=tau)[1] - states_0).max() for tau in (1e-3, 1e-4, 1e-5)]
    assert errors[0] > 5 * errors[1] > 25 * errors[2] > 0  # about linear in τ


def test_torque_lag_applies_the_first_order_response_mean_over_each_period():
    tau, u = 0.02, 0.3 * 0.45
    _, _, torques, _ = _run(np.full(30, 0.3), torque_lag=tau)
    k = np.arange(30)
    # mean of u (1 − e^(−t/τ)) over [k dt, (k+1) dt]
    exact = u * (1 - tau / DT * np.exp(-k * DT / tau) * (1 - np.exp(-DT / tau)))
    np.testing.assert_allclose(torques[1:], exact, rtol=1e-12)


@pytest.mark.parametrize("obs_mode", ["trig", "angles"])
def test_sensor_delay_reports_the_observation_of_whole_periods_ago(obs_mode):
    obs_d, states_d, _, _ = _run(ACTIONS[:50], sensor_delay=3 * DT, obs_mode=obs_mode, velocity_noise=0.1)
    obs_0, states_0, _, _ = _run(ACTIONS[:50], obs_mode=obs_mode, velocity_noise=0.1)
    np.testing.assert_array_equal(states_d, states_0)  # the plant does not see the delay
    np.testing.assert_array_equal(obs_d[3:], obs_0[:-3])
    np.testing.assert_array_equal(obs_d[:4], np.repeat(obs_0[:1], 4, axis=0))  # the reset's reading until then


def _push_env(**pushes):
    return {"pushes": {"rate": 4.0, "peak": (0.01, 0.02), "width": (0.01, 0.02), **pushes}}


def test_pushes_are_gaussian_pulses_on_the_joint_asked_for_after_the_time_asked_for():
    for joint, other in (("arm", 1), ("pendulum", 0)):
        _, _, _, infos = _run(np.zeros(1000), **_push_env(joint=joint, after=1.0))
        push = np.array([i["push"] for i in infos[1:]])
        assert np.all(push[:, other] == 0.0)
        assert np.all(push[:199] == 0.0)  # none begins before 1 s
        on = np.abs(push[:, 1 - other])
        assert 0.01 * 0.95 < on.max() <= 0.02  # the peak of a drawn push, sampled at the substeps
        assert np.count_nonzero(on) > 50
    _, _, _, infos = _run(np.zeros(1000), **_push_env())
    push = np.array([i["push"] for i in infos[1:]])
    assert np.count_nonzero(push[:, 0]) and np.count_nonzero(push[:, 1])  # "either" draws the joint


def test_a_push_of_zero_peak_leaves_the_episode_as_it_was():
    zero = _run(ACTIONS, pushes={"rate": 50.0, "peak": 0.0, "width": 0.01})
    plain = _run(ACTIONS)
    for a, b in zip(zero[:3], plain[:3]):
        np.testing.assert_array_equal(a, b)


def test_a_pendulum_push_does_the_work_of_its_torque_on_a_frictionless_pendulum():
    params = get_params({"Fv1": 0.0, "Fc1": 0.0, "Fv2": 0.0, "Fc2": 0.0})
    dt = 0.0005  # short, so that the sum below is ∫ τ2 θ̇2 dt to 1e-6
    kwargs = {"params": params.as_dict(), "dt": dt, "substeps": 1, "encoder_counts": None}
    _, states, _, infos = _run(np.zeros(4000), start=REST, **kwargs, **_push_env(joint="pendulum", rate=5.0))
    push = np.array([i["push"][1] for i in infos[1:]])
    assert np.count_nonzero(push) > 500
    work = np.sum(push * 0.5 * (states[:-1, 3] + states[1:, 3]) * dt)
    gained = energy(states[-1], params) - energy(states[0], params)
    assert work > 1e-3
    assert gained == pytest.approx(work, rel=1e-5)


def test_every_effect_composes_and_the_native_vector_env_is_sync_vector_env_across_autoresets():
    kwargs = {
        "action_delay": 0.0123, "sensor_delay": 2 * DT, "torque_lag": 0.01, "torque_noise": 0.01,
        "angle_noise": 1e-3, "velocity_noise": 0.05, "randomize": 0.05, "max_episode_steps": 60,
        **_push_env(rate=10.0),
    }  # fmt: skip
    native = RotaryInvertedPendulumVectorEnv(3, **kwargs)
    sync = gym.vector.SyncVectorEnv([lambda: RotaryInvertedPendulumEnv(**kwargs) for _ in range(3)])
    obs_n, _ = native.reset(seed=7)
    obs_s, _ = sync.reset(seed=7)
    np.testing.assert_array_equal(obs_n, obs_s)
    pushes = 0
    for a in np.random.default_rng(0).uniform(-1, 1, (200, 3, 1)):
        out_n, out_s = native.step(a), sync.step(a)
        for x, y in zip(out_n[:4], out_s[:4]):
            np.testing.assert_array_equal(x, y)
        np.testing.assert_array_equal(out_n[4]["push"], out_s[4]["push"])
        np.testing.assert_array_equal(out_n[4]["torque"], out_s[4]["torque"])
        pushes += np.count_nonzero(out_n[4]["push"])
    assert pushes > 20


def test_the_sb3_adapter_reports_the_pushes_of_the_single_env():
    from rip_gym.envs.sb3 import SB3VecEnv

    kwargs = {"max_episode_steps": 40, **_push_env(rate=20.0)}
    venv = SB3VecEnv(2, **kwargs)
    venv.seed(3)
    venv.reset()
    singles = [RotaryInvertedPendulumEnv(**kwargs) for _ in range(2)]
    for i, env in enumerate(singles):
        env.reset(seed=3 + i)
    for _ in range(40):  # to the end of the episode, whose last info SB3 keeps
        venv.step_async(np.zeros((2, 1)))
        _, _, dones, infos = venv.step_wait()
        for env, info in zip(singles, infos):
            np.testing.assert_array_equal(info["push"], env.step(np.zeros(1))[4]["push"])
    assert dones.all()


def test_the_new_keywords_pass_gymnasiums_check_env():
    from gymnasium.utils.env_checker import check_env

    keywords = {"action_delay": 0.007, "sensor_delay": DT, "torque_lag": 0.01}
    env = gym.make(rip_gym.ENV_ID, **keywords, **_push_env())
    sim = env.unwrapped.sim
    assert {key: getattr(sim, key) for key in keywords} == keywords and sim.pushes["rate"] == (4.0, 4.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # check_env reports what is not an outright failure as a warning
        check_env(env.unwrapped, skip_render_check=True)


@pytest.mark.parametrize(
    "kwargs, words",
    [
        ({"action_delay": -0.001}, "action_delay"),
        ({"action_delay": math.nan}, "action_delay"),
        ({"torque_lag": math.inf}, "torque_lag"),
        ({"torque_lag": -1.0}, "torque_lag"),
        ({"sensor_delay": 0.0075}, "whole number of periods"),
        ({"sensor_delay": -DT}, "sensor_delay"),
        ({"pushes": {"rate": 1.0, "peak": (0.2, 0.1), "width": 0.01}}, "low end above its high end"),
        ({"pushes": {"rate": 1.0, "peak": 0.1, "width": 0.0}}, "width"),
        ({"pushes": {"rate": 1.0, "peak": 0.1}}, "lacks ['width']"),
        ({"pushes": {"rate": 1.0, "peak": 0.1, "width": 0.01, "force": 2}}, "unknown keys ['force']"),
        ({"pushes": {"rate": 1.0, "peak": 0.1, "width": 0.01, "joint": "base"}}, "allowed: ['arm'"),
        ({"pushes": {"rate": -1.0, "peak": 0.1, "width": 0.01}}, "rate"),
        ({"pushes": 0.1}, "mapping"),
        ({"action_delay": 6.0}, "not shorter than the episode"),
        ({"sensor_delay": 5.0}, "not shorter than the episode"),
    ],
)
def test_bad_delays_lags_and_pushes_raise_value_errors_that_say_what_is_allowed(kwargs, words):
    with pytest.raises(ValueError) as err:
        make_env(**kwargs)  # the registered 1000 steps: a 5 s episode
    assert words in str(err.value)
    for make in (lambda: RotaryInvertedPendulumVectorEnv(2, **kwargs), lambda: RotaryInvertedPendulumEnv(1000, **kwargs)):
        with pytest.raises(ValueError):
            make()
