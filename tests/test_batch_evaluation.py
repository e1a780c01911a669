"""Evaluation in batches on the native vector env: the same episodes as one at a time."""

import numpy as np
import pytest

from rip_gym.envs.make import make_env
from rip_gym.evaluation import compare as cmp
from rip_gym.evaluation import episodes
from rip_gym.evaluation.evaluate import evaluate
from rip_gym.policies.base import Policy

COMPUTE = ("compute_median_us", "compute_p99_us", "compute_p99_over_dt")
NOISY = {"max_episode_steps": 150, "torque_noise": 0.01, "angle_noise": 0.001, "velocity_noise": 0.01,
         "randomize": {"m2": 0.05}}  # fmt: skip


class PumpBatch:
    """Energy-like pumping on the pendulum rate, for a batch or one observation (numpy, stateless)."""

    batched = True

    def __init__(self, env):
        self.calls = 0

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        self.calls += 1
        obs = np.asarray(observation, dtype=np.float64)
        action = np.where(obs[..., -1] * obs[..., 2] > 0, 0.8, -0.8).astype(np.float32)
        return action[..., None], state


class Terminating(Policy):
    """Pushes the arm hard, so an arm limit ends some episodes early."""

    def act(self, state):
        return 0.45


def without_compute(rows):
    return [{k: v for k, v in r.items() if k not in COMPUTE} for r in rows]


@pytest.mark.parametrize("batch", [2, 5, None])
def test_batched_episodes_are_the_one_at_a_time_episodes_bit_for_bit(batch):
    env = make_env(**NOISY)
    one = [episodes.run_episode(env, PumpBatch(env), s) for s in range(3, 8)]
    groups = list(episodes.record(env, NOISY, PumpBatch(env), range(3, 8), batch))
    batched = [r for g in groups for r in g]
    assert [len(g) for g in groups] == {2: [2, 2, 1], 5: [5], None: [5]}[batch]
    for a, b in zip(one, batched):
        assert a.seed == b.seed and a.terminated == b.terminated
        for field in ("times", "states", "torques", "rewards"):
            assert np.array_equal(getattr(a, field), getattr(b, field)), field


def test_an_episode_that_ends_early_ends_alone_in_its_batch():
    kwargs = {"max_episode_steps": 300, "arm_limit": 1.0}
    env = make_env(**kwargs)
    one = [episodes.run_episode(env, Terminating(env), s) for s in (0, 1)]
    policy = Terminating(env)
    policy.batched = True  # a scalar policy's predict takes one observation: fake a batch of it
    policy.predict = lambda obs, state=None, episode_start=None, deterministic=True: (
        np.ones((len(obs), 1), np.float32), state)  # fmt: skip
    batched = episodes.run_batch(kwargs, policy, [0, 1])
    assert all(r.terminated for r in one) and [len(r.torques) for r in batched] == [len(r.torques) for r in one]
    assert all(np.array_equal(a.states, b.states) for a, b in zip(one, batched))


def test_evaluate_in_a_batch_reports_the_same_metrics_with_a_call_per_step():
    calls = {}

    def factory(env):
        calls["policy"] = PumpBatch(env)
        return calls["policy"]

    one = evaluate(factory, NOISY, episodes=6, seed=2, batch=1, progress=False)
    assert calls["policy"].calls == 6 * 150
    many = evaluate(factory, NOISY, episodes=6, seed=2, progress=False)  # automatic: one batch of 6
    assert calls["policy"].calls == 150
    assert without_compute(one["episodes"]) == without_compute(many["episodes"])


def test_compare_in_batches_gives_the_table_of_one_at_a_time(clean_registry):
    clean_registry.register_policy("pump", PumpBatch)
    runs = [cmp.compare(["pump"], {"a": NOISY}, [0, 1, 2], workers=1, out=None, progress=False, batch=b)
            for b in (1, None)]  # fmt: skip
    one, many = (r[0] for r in runs)
    assert without_compute(one["episodes"]) == without_compute(many["episodes"]) and one["trajectory"] == many["trajectory"]


def test_a_batch_for_a_policy_that_takes_none_is_refused():
    env = make_env()
    with pytest.raises(ValueError, match="does not take a batch of observations; allowed: batch=1"):
        episodes.batch_size(Terminating(env), 10, 4)
    assert episodes.batch_size(Terminating(env), 10, None) == 1
    assert episodes.batch_size(PumpBatch(env), 5000, None) == episodes.AUTO_BATCH
