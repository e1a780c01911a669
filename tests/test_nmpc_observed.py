"""NMPC alone as the paper ran it (issue 10, item 2): the NMPC fed the measured state far from
the top and the balancer's observer estimate near it, checked against the same NMPC fed an
estimate computed here, from the readings, by the filter's equations."""

import numpy as np
import pytest

from experiments.plants import experiment_env
from nmpc import NMPCPolicy, ObservedNMPCPolicy
from nmpc.observed import ESTIMATES, MEASURED, OBSERVER
from rip_gym.envs.make import make_env
from rip_gym.model.angles import wrap
from rip_gym.policies.balancer import LQRBalancer
from rip_gym.policies.hybrid import DEFAULT_CAPTURE, next_mode

STEPS = 1000


def closed_loop(policy, env, seed, steps=STEPS):
    """The measured states fed to the policy, its torques (N·m) and its modes, one env."""
    obs, _ = env.reset(seed=seed)
    states, torques, modes = [], [], []
    for k in range(steps):
        states.append(np.array(obs, dtype=np.float64))
        action, _ = policy.predict(obs, episode_start=np.array([k == 0]))
        torques.append(policy.nmpc.last_solve_info["torque"])
        modes.append(policy.mode)
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            break
    return np.array(states), np.array(torques), modes


@pytest.fixture(scope="module")
def experiment_run():
    """One seeded 5 s episode on the experiment plant, where NMPC alone falls and comes back."""
    env = make_env(max_episode_steps=STEPS, **experiment_env())
    policy = ObservedNMPCPolicy(env)
    return env, policy, *closed_loop(policy, env, seed=3)


def test_the_region_is_the_hand_over_s_with_its_hysteresis(experiment_run):
    _, policy, states, _, modes = experiment_run
    expected, mode = [], "swing-up"
    for s in states:
        mode = next_mode(mode, s, policy.capture, policy.release)
        expected.append(OBSERVER if mode == "balance" else MEASURED)
    assert modes == expected
    errors = np.abs(wrap(states[:, 1] - np.pi / 2))
    entered = [k for k in range(1, len(modes)) if modes[k] == OBSERVER and modes[k - 1] == MEASURED]
    left = [k for k in range(1, len(modes)) if modes[k] == MEASURED and modes[k - 1] == OBSERVER]
    assert len(entered) >= 2 and len(left) >= 2  # it falls and is swung up again
    assert all(errors[k] < DEFAULT_CAPTURE.angle and abs(states[k, 3]) < DEFAULT_CAPTURE.rate for k in entered)
    assert all(errors[k] > policy.release for k in left)
    band = [modes[k] for k in range(len(modes)) if DEFAULT_CAPTURE.angle < errors[k] < policy.release]
    assert {MEASURED, OBSERVER} <= set(band)  # inside the band the last mode stays


def test_inside_the_region_the_nmpc_is_fed_the_balancer_s_filter_estimate(experiment_run):
    env, policy, states, torques, modes = experiment_run
    # The filter's equations with LQRBalancer's gains, from the readings and the applied
    # torques, written out in scalars in the order of the kernels (so equal to the bit: the
    # NMPC's Newton step near the top turns an ulp of its state into 1e-9 N·m).
    observer = LQRBalancer(env)
    Ad, Bd, M = observer.Ad, observer.Bd[:, 0], observer.M
    plain = NMPCPolicy(env)
    fed, prior, reference = [], None, 0.0
    for k, (s, mode) in enumerate(zip(states, modes)):
        if mode == MEASURED:
            fed.append(s)
            prior = None
            continue
        if prior is None:  # entry: the filter starts at the measured state
            reference = s[0]
            prior = [0.0, wrap(s[1] - np.pi / 2), s[2], s[3]]
        n1, n2 = wrap(s[0] - reference - prior[0]), wrap(s[1] - np.pi / 2 - prior[1])
        post = [prior[i] + M[i, 0] * n1 + M[i, 1] * n2 for i in range(4)]
        post[0], post[1] = wrap(post[0]), wrap(post[1])
        fed.append(np.array([reference + post[0], np.pi / 2 + post[1], post[2], post[3]]))
        u = min(max(torques[k], -0.45), 0.45)
        prior = [sum((Ad[i, j] * post[j] for j in range(4)), Bd[i] * u) for i in range(4)]
    assert OBSERVER in modes
    assert [plain.act(x) for x in fed] == torques.tolist()
    # The observer's estimate is not the measurement: feeding the latter gives other torques.
    plain.reset()
    assert not np.allclose([plain.act(s) for s in states], torques, rtol=0, atol=1e-6)


def test_outside_the_region_it_is_the_washout_nmpc_bit_for_bit():
    env = make_env(**experiment_env())
    policy = ObservedNMPCPolicy(env)
    states, torques, modes = closed_loop(policy, env, seed=5, steps=80)
    assert set(modes) == {MEASURED}
    plain = NMPCPolicy(env)
    assert [plain.act(s) for s in states] == torques.tolist()


def test_keywords_reach_the_nmpc_and_the_observer():
    env = make_env()
    policy = ObservedNMPCPolicy(env, params={"m2": 0.05}, horizon=0.3, acceleration_noise=(5.0, 10.0),
                                capture={"angle": 0.2, "rate": 20.0}, release=0.5)  # fmt: skip
    assert policy.nmpc.steps == 60 and policy.nmpc.params.m2 == policy.observer.params.m2 == 0.05
    assert policy.capture.angle == 0.2 and policy.capture.rate == 20.0 and policy.release == 0.5
    reference = LQRBalancer(env, params={"m2": 0.05}, acceleration_noise=(5.0, 10.0))
    np.testing.assert_array_equal(policy.observer.M, reference.M)
    assert not np.array_equal(policy.observer.M, LQRBalancer(env, params={"m2": 0.05}).M)
    assert policy.mode == MEASURED and list(policy.modes) == [MEASURED] and ESTIMATES == (MEASURED, OBSERVER)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"release": 0.2}, "release must lie between"),
        ({"release": 4.0}, "release must lie between"),
        ({"capture": {"angle": -0.1}}, "capture region angle"),
        ({"acceleration_noise": (0.0, 20.0)}, "acceleration_noise"),
        ({"angle_noise": np.nan}, "angle_noise"),
        ({"horizon": -1.0}, "horizon"),
    ],
)
def test_bad_settings_raise_value_error(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ObservedNMPCPolicy(make_env(), **kwargs)


def test_an_episode_start_forgets_the_estimate_and_the_sequence(experiment_run):
    env, _, states, torques, modes = experiment_run
    policy = ObservedNMPCPolicy(env)
    k = modes.index(OBSERVER) + 5
    for s in states[:k]:
        policy.act(s)
    assert policy.mode == OBSERVER
    again = [policy.predict(states[0], episode_start=np.array([True]))[0]]
    assert policy.mode == MEASURED
    again += [policy.predict(s)[0] for s in states[1:k]]
    fresh = ObservedNMPCPolicy(env)
    np.testing.assert_array_equal(again, [fresh.predict(s)[0] for s in states[:k]])
