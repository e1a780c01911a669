"""Policies that take a batch (issue 12): n envs of the native vector env stepped with one
batched predict give, bit for bit, the actions and states of n single envs run one at a
time; the single-env episodes are pinned (digests), the same on every CPU."""

import hashlib

import gymnasium as gym
import numpy as np
import pytest

import rip_gym
from experiments.plants import experiment_env
from ilc.playback import ILCHybridPolicy, ILCPolicy
from rip_gym.envs.make import make_env
from rip_gym.evaluation.episodes import run_episode
from rip_gym.policies import make_policy
from rip_gym.policies.hybrid import BALANCE, SWING_UP

M2_PLUS_10 = {"params": {"m2": 0.04474 * 1.1}}
EXPERIMENT = experiment_env()
# A balancer too weak to hold the pendulum (0.02 N·m): envs are captured, released and
# captured again, each at its own times.
FLICKER = {"balancer": {"saturation": 0.02}}
# A bang-bang playback of 0.25 s, for ILC (no learning needed to compare the two paths).
PULSES = np.where(np.arange(50) < 14, 0.45, -0.45) * np.where(np.arange(50) < 30, 1.0, -0.5)


def ilc_hybrid(env):
    return ILCHybridPolicy(env, PULSES)


def ilc_playback(env):
    return ILCPolicy(env, PULSES)


def factory(name, **kwargs):
    if callable(name):
        return name
    return lambda env: make_policy(name, env, **kwargs)


def run_vector(make, env_kwargs, n, seed, steps):
    """Actions (steps, n, 1), true states (steps + 1, n, 4) and modes (steps, n) of one batch."""
    envs = gym.make_vec(rip_gym.ENV_ID, num_envs=n, vectorization_mode="vector_entry_point",
                        max_episode_steps=steps, **env_kwargs)  # fmt: skip
    policy = make(make_env(**env_kwargs))
    assert policy.batched
    obs, info = envs.reset(seed=seed)
    actions, states, modes = [], [info["state"].copy()], []
    for k in range(steps):
        action, _ = policy.predict(obs, episode_start=np.full(n, k == 0))
        assert action.shape == (n, 1) and action.dtype == np.float32
        actions.append(action)
        modes.append(np.asarray(getattr(policy, "modes", np.zeros(n))).copy())
        obs, _, _, _, info = envs.step(action)
        states.append(info["state"].copy())
    return np.array(actions), np.array(states), np.array(modes)


def run_singles(make, env_kwargs, n, seed, steps):
    """The same, from n single envs (seeds seed … seed + n − 1), one policy each, one at a time."""
    actions, states, modes = [], [], []
    for i in range(n):
        env = make_env(max_episode_steps=steps, **env_kwargs)
        policy = make(env)
        obs, info = env.reset(seed=seed + i)
        a, s, m = [], [info["state"]], []
        for k in range(steps):
            action, _ = policy.predict(obs, episode_start=np.array([k == 0]))
            assert action.shape == (1,)
            a.append(action)
            m.append(getattr(policy, "mode", 0.0))
            obs, _, _, _, info = env.step(action)
            s.append(info["state"])
        actions.append(a), states.append(s), modes.append(m)
    return (np.array(actions).transpose(1, 0, 2), np.array(states).transpose(1, 0, 2),
            np.array(modes).T)  # fmt: skip


CASES = {
    "zero": ("zero", {}, {}, 3, 100),
    "lqr": ("lqr", {}, {}, 3, 300),
    "energy": ("energy", {}, {}, 5, 400),
    "energy mismatch": ("energy", M2_PLUS_10, {}, 4, 400),
    "energy captured and released": ("energy", {}, FLICKER, 6, 600),
    "nmpc-alone-washout": ("nmpc-alone-washout", {}, {}, 2, 250),
    "nmpc-alone": ("nmpc-alone", {}, {}, 2, 250),
    # On the experiment plant it falls and is swung up again: the estimate changes at each env's own times.
    "nmpc-alone observer entered and left": ("nmpc-alone", EXPERIMENT, {}, 5, 450),
    "nmpc-alone two threads": ("nmpc-alone", EXPERIMENT, {}, 17, 300),
    "nmpc one env": ("nmpc", {}, {}, 1, 300),
    "nmpc serial": ("nmpc", {}, {}, 3, 400),
    "nmpc two threads": ("nmpc", {}, {}, 17, 300),
    "nmpc mismatch": ("nmpc", M2_PLUS_10, {}, 4, 400),
    "nmpc captured and released": ("nmpc", {}, FLICKER, 6, 600),
    "nmpc weighted merit": ("nmpc", {}, {"swing_up": {"merit": "weighted"}}, 3, 400),
    "nmpc short horizon near the top": ("nmpc", {"obs_mode": "angles"}, {"swing_up": {"horizon_near": 0.1}}, 4, 400),
    "nmpc + ekf on the experiment plant": ("nmpc", EXPERIMENT, {"estimator": "ekf"}, 4, 400),
    "nmpc-alone-washout + ekf two threads": ("nmpc-alone-washout", {}, {"estimator": "ekf"}, 17, 200),
    "energy + euler": ("energy", {}, {"estimator": "euler"}, 3, 300),
    "ilc hybrid": (ilc_hybrid, {}, {}, 4, 300),
    "ilc playback": (ilc_playback, {"obs_mode": "angles"}, {}, 3, 80),
}


@pytest.mark.parametrize("case", list(CASES))
def test_a_batch_is_n_single_envs_bit_for_bit(case):
    name, env_kwargs, policy_kwargs, n, steps = CASES[case]
    make = factory(name, **policy_kwargs)
    if "two threads" in case:
        assert n >= make(make_env()).parallel_from  # the batch is split across the two threads
    batch = run_vector(make, env_kwargs, n, 11, steps)
    single = run_singles(make, env_kwargs, n, 11, steps)
    for what, a, b in zip(("actions", "states", "modes"), batch, single):
        assert a.shape == b.shape and np.array_equal(a, b), what
    if "released" in case or "left" in case:
        modes = batch[2]
        handovers = (modes[1:] != modes[:-1]).sum(axis=0)
        assert handovers.max() >= 3, handovers  # captured, released and captured again
        assert any(len(set(row)) == 2 for row in modes), "the envs' modes differ at some step"


def test_the_batch_size_changes_only_where_every_env_starts():
    env = make_env()
    policy = make_policy("nmpc", env)
    obs = np.tile(env.reset(seed=0)[0], (4, 1))
    policy.predict(obs)  # a fresh policy takes any size
    assert policy.num_envs == 4 and policy.modes.shape == (4,)
    policy.predict(obs[:2], episode_start=np.ones(2, bool))
    assert policy.num_envs == 2
    with pytest.raises(ValueError, match="only where every env starts"):
        policy.predict(obs[:3], episode_start=np.array([True, False, True]))
    with pytest.raises(ValueError, match="one entry per observation"):
        policy.predict(obs[:2], episode_start=np.ones(3, bool))
    policy.reset()
    assert policy.num_envs == 1 and policy.mode == SWING_UP


def test_a_swing_up_that_is_not_batched_keeps_the_hybrid_to_one_env():
    from rip_gym.policies import HybridPolicy, LQRBalancer, Policy

    class Constant(Policy):
        def act(self, state):
            return 0.1

    env = make_env()
    hybrid = HybridPolicy(Constant(env), LQRBalancer(env))
    assert not hybrid.batched
    with pytest.raises(ValueError):
        hybrid.predict(np.zeros((2, 6), np.float32))


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_sb3_models_take_a_batch_equal_to_one_at_a_time_up_to_float32_rounding(algo):
    # Measured: not bit for bit. torch's matrix products round differently for one row
    # and for a batch (and for batches of 2 or 3 rows and of more): 70-75 % of the actions
    # of a 1000-env batch differ from one at a time, by at most 1.2e-7 (PPO) and 1.8e-6
    # (SAC) of the normalized action, on the same observations.
    env = make_env()
    policy = make_policy(algo, env)
    assert policy.batched
    envs = gym.make_vec(rip_gym.ENV_ID, num_envs=16, vectorization_mode="vector_entry_point")
    obs, _ = envs.reset(seed=5)
    for _ in range(20):
        action, _ = policy.predict(obs)
        single = np.stack([policy.predict(o)[0] for o in obs])
        assert action.shape == (16, 1)
        np.testing.assert_allclose(action, single, rtol=0, atol=1e-5)
        obs, *_ = envs.step(action)


def digest(result):
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(result.states).tobytes())
    h.update(np.ascontiguousarray(result.torques).tobytes())
    if result.modes is not None:
        h.update("".join(m[0] for m in result.modes).encode())
    return h.hexdigest()[:16]


# Pinned episodes of the single env (states, torques and modes) on RotaryInvertedPendulum-v0
# (washout cutoff 100 rad/s), one or more for every shipped controller. They are the same
# bits on every CPU (tests/test_portability.py; .ci/run runs them again as on another CPU),
# and they move only with a deliberate change of a controller or of the plant: they were
# pinned anew when the model's sines and the gains' Riccati solutions became machine-
# independent (issue 16); before, they were the code's before batching, on AVX-512 only.
PINNED = [
    ("nmpc", {}, 0, "a77e4a48dd41fd55", 812, 0.3647606045007706),
    ("nmpc", {}, 7, "d9b7778b8d70d903", 924, -0.020714869536459447),
    ("nmpc", M2_PLUS_10, 1, "e2ef7b02a82855dd", 875, -0.24534774720668792),
    ("nmpc", {"obs_mode": "angles", "encoder_counts": None, "velocity_estimator": "exact"}, 2,
     "5e6a669b9b605175", 912, 0.003835076931864023),
    ("energy", {}, 0, "9ff89a98df1fe621", 951, -0.024657705053687095),
    ("energy", {"randomize": 0.1}, 4, "a995fe2596c55c79", 950, 0.006773341773077846),
    ("energy", {"obs_mode": "angles", "torque_noise": 0.01}, 5,
     "a4ac28d5011e51c6", 950, -0.02690324038267136),
    ("lqr", {}, 0, "9b0388eb1440b40a", None, 0.45),
    ("nmpc-alone", {}, 0, "fa30c55ac47808b4", None, 0.3647606045007706),
    ("nmpc-alone-washout", {}, 1, "663c6f3a26e5752a", None, 0.1877964198589325),
    ("ilc", {}, 0, "6aaa4e94d81fc801", 700, -0.026793001592159273),
    ("excite", {}, 0, "4390faabfe23aa6c", None, -0.024087980389595032),
]  # fmt: skip
# SB3 models run torch's float32 kernels, which round per CPU: their first 0.25 s (before
# the swing-up's chaos) is pinned to 1e-5 N·m, torch's float32 rounding with room.
SB3_PINNED = {
    "sac": [-0.438652, -0.441315, 0.134607, -0.132583, 0.0404627, -0.159262],
    "ppo": [-0.103328, -0.393074, -0.270983, -0.0914258, 0.0792361, 0.0964735],
}


@pytest.mark.pins
@pytest.mark.parametrize("name, env_kwargs, seed, expected, balancing, torque", PINNED)
def test_single_env_episodes_are_the_pinned_ones(name, env_kwargs, seed, expected, balancing, torque):
    env = make_env(**{**rip_gym.ENV_VERSIONS["RotaryInvertedPendulum-v0"], **env_kwargs})
    result = run_episode(env, make_policy(name, env), seed=seed)
    assert len(result.torques) == 1000 and result.torques[100] == torque
    if balancing is not None:
        assert result.modes.count(BALANCE) == balancing
    assert digest(result) == expected


@pytest.mark.pins
@pytest.mark.parametrize("algo", sorted(SB3_PINNED))
def test_sb3_episodes_begin_as_pinned_to_float32_rounding(algo):
    env = make_env()
    result = run_episode(env, make_policy(algo, env), seed=0)
    np.testing.assert_allclose(result.torques[:60:10], SB3_PINNED[algo], rtol=0, atol=1e-5)
