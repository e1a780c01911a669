"""What an estimator costs a sample, batched and alone, and what it adds to NMPC alone's step, in one run.

Run: ``python -m experiments.benchmark_estimation [--rounds N]``.

1. Each estimator of :mod:`rip_gym.estimation` (``euler``, ``washout``, ``kalman``,
   ``ekf``, ``ekf`` with the disturbance state): µs per env-step of ``estimate`` plus
   ``applied`` on a batch of 1000 envs and on one env, from recorded measured states of
   the experiment plant (issue 19's goals: the EKF ≤ 2 µs batched at n = 1000, ≤ 10 µs alone).
   Best of ``--rounds`` rounds, each the median of 2000 calls (the machine's other jobs only
   slow a call down).
2. A single env's ``predict`` of NMPC alone without an estimator (``nmpc-alone-washout``, the
   peer) and of ``nmpc-robust`` (the same NMPC with the EKF, the horizon shortened near the
   top), over 5 s episodes of the experiment plant: p50 and p99 (µs), and the p99 as a share
   of the 5 ms period (goal: within 10 %).
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

import rip_gym
from experiments.machine import machine_summary
from experiments.plants import experiment_env
from rip_gym.estimation import make_estimator
from rip_gym.policies.base import observations_to_states
from rip_gym.policies.registry import make_policy

ESTIMATORS = {
    "euler": ("euler", {}),
    "washout": ("washout", {}),
    "kalman": ("kalman", {}),
    "ekf": ("ekf", {}),
    "ekf + disturbance": ("ekf", {"disturbance_noise": 0.1}),
}
CALLS = 2000


def measured_states(n: int, steps: int) -> np.ndarray:
    """Measured states (steps, n, 4) of n envs of the experiment plant swinging under NMPC + balancer."""
    envs = gym.make_vec(rip_gym.ENV_ID, num_envs=n, vectorization_mode="vector_entry_point", **experiment_env())
    policy = make_policy("nmpc", gym.make(rip_gym.ENV_ID, **experiment_env()))
    obs, _ = envs.reset(seed=0)
    out = []
    for k in range(steps):
        out.append(observations_to_states(obs, "angles"))
        action, _ = policy.predict(obs, episode_start=np.full(n, k == 0))
        obs, *_ = envs.step(action)
    return np.array(out)


def estimator_us(name: str, settings: dict, states: np.ndarray, rounds: int) -> float:
    """µs per env-step of `name` over the recorded states (steps, n, 4), best of `rounds` medians."""
    env = gym.make(rip_gym.ENV_ID, **experiment_env())
    estimator = make_estimator(name, env, **settings)
    steps, n, _ = states.shape
    starts, torques = np.ones(n, bool), np.full(n, 0.1)
    estimator.estimate(states[0], starts)  # compiles
    best = np.inf
    for _ in range(rounds):
        times = np.empty(CALLS)
        for k in range(CALLS):
            measured = states[k % steps]
            t0 = time.perf_counter()
            estimator.estimate(measured, starts if k == 0 else np.zeros(n, bool))
            estimator.applied(torques)
            times[k] = time.perf_counter() - t0
        best = min(best, float(np.median(times)) / n * 1e6)
    return best


def predict_us(name: str, rounds: int) -> tuple[float, float]:
    """(p50, p99) µs of a single env's predict of `name`, over `rounds` 5 s episodes of the experiment plant."""
    env = gym.make(rip_gym.ENV_ID, max_episode_steps=1000, **experiment_env())
    policy = make_policy(name, env)
    times = []
    for seed in range(rounds + 1):
        obs, _ = env.reset(seed=seed)
        for k in range(1000):
            t0 = time.perf_counter()
            action, _ = policy.predict(obs, episode_start=np.array([k == 0]))
            if seed:  # the first episode compiles
                times.append(time.perf_counter() - t0)
            obs, *_ = env.step(action)
    return float(np.percentile(times, 50)) * 1e6, float(np.percentile(times, 99)) * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=5, help="rounds (and episodes) of each figure (default 5)")
    args = parser.parse_args()
    print(machine_summary())
    batch, single = measured_states(1000, 200), measured_states(1, 1000)
    print(f"\nestimator | µs per env-step, n = 1000 | µs, one env  (best of {args.rounds} medians of {CALLS} calls)")
    print("|---|---:|---:|")
    for label, (name, settings) in ESTIMATORS.items():
        print(f"| {label} | {estimator_us(name, settings, batch, args.rounds):.3f} | "
              f"{estimator_us(name, settings, single, args.rounds):.2f} |")  # fmt: skip
    print(f"\npolicy, one env | predict p50 µs | p99 µs | p99 of the 5 ms period  ({args.rounds} episodes of 5 s)")
    print("|---|---:|---:|---:|")
    for name in ("nmpc-alone-washout", "nmpc-robust"):
        p50, p99 = predict_us(name, args.rounds)
        print(f"| {name} | {p50:.1f} | {p99:.1f} | {p99 / 5000:.1%} |")


if __name__ == "__main__":
    main()
