"""Speed of the policies' batch predict against one env at a time (issue 12).

Run: ``python -m experiments.benchmark_policy_batch [--steps 200] [--sizes 1 64 1000]``.
Prints, in one run on this machine:

- per policy and batch size n, the µs per step of one batch ``predict`` of n envs of the
  native vector env (seeds 0 … n − 1, from the episode's start), against the µs of the
  n one-at-a-time ``predict`` calls of n single-env policies on the same observations
  (which compute the same actions: tests/test_policy_batch.py);
- the 1 000 NMPC + balancer episodes of 5 s: the batched policy's time over the whole
  episodes, measured, plus the simulator at ``--sim-us`` µs per env-step, against the
  one-at-a-time policy time extrapolated from ``--sizes``' largest n over the same 5 s.

Compiled code is warmed first. The env's own time is not in the per-step figures.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Sequence

import numpy as np

from experiments.machine import machine_summary
from rip_gym.envs.make import make_env, make_vector_env
from rip_gym.policies import make_policy

POLICIES = ("zero", "lqr", "energy", "nmpc", "nmpc-alone", "nmpc-alone-washout", "ppo", "sac")


def batch_run(name: str, n: int, steps: int) -> tuple[np.ndarray, float]:
    """The observations (steps, n, obs_dim) of n envs under the batched policy, and its µs per step."""
    envs = make_vector_env(n, max_episode_steps=steps + 1)
    policy = make_policy(name, make_env())
    obs, _ = envs.reset(seed=0)
    seen, seconds = [], 0.0
    for k in range(steps):
        seen.append(obs)
        t0 = time.perf_counter()
        action, _ = policy.predict(obs, episode_start=np.full(n, k == 0))
        seconds += time.perf_counter() - t0
        obs, *_ = envs.step(action)
    envs.close()
    return np.array(seen), seconds / steps * 1e6


def one_at_a_time_us(name: str, observations: np.ndarray) -> float:
    """µs per step of n single-env policies, each predicting its env's observations in turn."""
    steps, n = observations.shape[:2]
    env = make_env()
    policies = [make_policy(name, env) for _ in range(n)]
    seconds = 0.0
    for k in range(steps):
        start = np.array([k == 0])
        t0 = time.perf_counter()
        for i in range(n):
            policies[i].predict(observations[k, i], episode_start=start)
        seconds += time.perf_counter() - t0
    return seconds / steps * 1e6


def table(policies: Sequence[str], sizes: Sequence[int], steps: int) -> dict[tuple[str, int], tuple[float, float]]:
    """(batch µs, one-at-a-time µs) per step, by (policy, n); prints the table as it goes."""
    print(f"\nµs per step of {steps} steps from the episodes' start (the env's time not included)\n")
    print("| policy | n | batch predict | n × one at a time | speed-up | batch µs/env |\n|---|---:|---:|---:|---:|---:|")
    rows = {}
    for name in policies:
        batch_run(name, 2, 5)  # warm the compiled code and the caches
        for n in sizes:
            observations, batch = batch_run(name, n, steps)
            single = one_at_a_time_us(name, observations)
            rows[name, n] = batch, single
            print(f"| {name} | {n} | {batch:.1f} | {single:.1f} | {single / batch:.1f}x | {batch / n:.2f} |", flush=True)
    return rows


def projection(n_single: int, sim_us: float, episodes: int = 1000, steps: int = 1000) -> None:
    """The NMPC + balancer goal: `episodes` episodes of `steps` samples at once, and one at a time."""
    _, batch = batch_run("nmpc", episodes, steps)
    observations, _ = batch_run("nmpc", n_single, steps)
    single = one_at_a_time_us("nmpc", observations) / n_single * episodes
    sim = sim_us * episodes * steps / 1e6
    print(f"\n{episodes} NMPC + balancer episodes of {steps * 0.005:g} s:")
    print(f"  batched ({episodes} envs): policy {batch * steps / 1e6:.1f} s (measured) + simulator {sim:.1f} s "
          f"({sim_us} µs/env-step) = {batch * steps / 1e6 + sim:.1f} s")  # fmt: skip
    print(f"  one at a time: policy {single * steps / 1e6:.1f} s (from {n_single} episodes) + env, "
          "the Python loop and the recording of each step")


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=200, help="steps per size in the table (default 200)")
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 64, 1000], help="batch sizes (default 1 64 1000)")
    parser.add_argument("--policies", nargs="+", default=list(POLICIES), help=f"default {' '.join(POLICIES)}")
    parser.add_argument("--sim-us", type=float, default=0.4, help="simulator µs per env-step (default 0.4)")
    parser.add_argument("--no-projection", action="store_true", help="skip the 1 000 NMPC episodes")
    args = parser.parse_args(argv)
    print(machine_summary())
    table(args.policies, args.sizes, args.steps)
    if not args.no_projection:
        projection(min(max(args.sizes), 64), args.sim_us)


if __name__ == "__main__":
    main()
