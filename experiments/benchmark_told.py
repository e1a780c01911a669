"""Controllers told their actuator (issue 28, item 1): how often they hold, and what a step costs.

Run: ``python -m experiments.benchmark_told [--episodes N]``. Prints

* for NMPC + balancer (``nmpc``) and energy + balancer (``energy``) on the v1 env, each
  with ``action_delay`` = 20 ms, ``torque_lag`` = 30 ms, and both at 15 ms: the share of
  N seeds (default 20) of 5 s swung up and held (`rip_gym.evaluation.evaluate`'s
  definition), told the env's actuator (``actuator="env"``) and blind beside it;
* the median µs of one ``predict`` in a 1000-step closed loop of ``nmpc-alone-washout``
  (the NMPC, swinging up and balancing alone), of ``energy`` and of ``lqr`` (started 0.1 rad
  from upright): blind on the env without delay (the policy as it was) and told a 20 ms
  delay on the env with it, in the same run, and their ratio. Each median is the best of
  `ROUNDS` runs, taking turns: the machine's other jobs only ever slow a run down.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from experiments.machine import machine_summary
from rip_gym.envs.make import make_env
from rip_gym.evaluation.evaluate import evaluate
from rip_gym.policies import make_policy

#: The actuators of the goals (s).
ACTUATORS = {
    "action_delay = 20 ms": {"action_delay": 0.02},
    "torque_lag = 30 ms": {"torque_lag": 0.03},
    "both at 15 ms": {"action_delay": 0.015, "torque_lag": 0.015},
}
#: The delay whose step cost is measured (s).
COST_DELAY = 0.02
#: Runs of each cost measurement; the best median is shown.
ROUNDS = 3
#: A start near the top, for the balancer alone.
NEAR_TOP = (0.0, np.pi / 2 - 0.1, 0.0, 0.0)


def held(name: str, env_kwargs: Mapping[str, Any], told: bool, episodes: int) -> float:
    """The share of `episodes` seeds of 5 s swung up and held."""
    report = evaluate(name, {**env_kwargs, "max_episode_steps": 1000}, episodes=episodes,
                      policy_kwargs={"actuator": "env"} if told else {}, progress=False)  # fmt: skip
    return report["aggregate"]["swung_up_rate"]


def step_median_us(name: str, env_kwargs: Mapping[str, Any], told: bool, start: Sequence[float] | None) -> float:
    """Median µs of one ``predict`` of policy `name` in a 1000-step closed loop (after a warm-up)."""
    env = make_env(**env_kwargs)
    policy = make_policy(name, env, **({"actuator": "env"} if told else {}))
    options = None if start is None else {"state": start}
    obs, _ = env.reset(seed=0, options=options)
    for k in range(20):  # load the compiled code and warm the caches
        policy.predict(obs, episode_start=np.array([k == 0]))
    obs, _ = env.reset(seed=0, options=options)
    times = np.empty(1000)
    for k in range(1000):
        t0 = time.perf_counter_ns()
        action, _ = policy.predict(obs, episode_start=np.array([k == 0]))
        times[k] = time.perf_counter_ns() - t0
        obs, _, terminated, _, _ = env.step(action)
        if terminated:
            obs, _ = env.reset(seed=k, options=options)
    return float(np.median(times)) / 1e3


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=20, help="seeds of 5 s per row (default 20)")
    episodes = parser.parse_args(argv).episodes
    print(f"machine: {machine_summary()}")
    print(f"\nswung up and held, {episodes} seeds of 5 s on v1 | told | blind")
    print("|---|---:|---:|")
    for name in ("nmpc", "energy"):
        for label, actuator in ACTUATORS.items():
            told, blind = (held(name, actuator, t, episodes) for t in (True, False))
            print(f"| {name}, {label} | {told:.0%} | {blind:.0%} |", flush=True)
    cases = {"nmpc-alone-washout": None, "energy": None, "lqr": NEAR_TOP}
    best: dict[tuple[str, bool], float] = {}
    for _ in range(ROUNDS):
        for name, start in cases.items():
            for told in (False, True):
                env_kwargs = {"action_delay": COST_DELAY} if told else {}
                us = step_median_us(name, env_kwargs, told, start)
                best[name, told] = min(best.get((name, told), np.inf), us)
    print(f"\none predict, median µs in a 1000-step closed loop (best of {ROUNDS}) | blind, no delay "
          f"| told {COST_DELAY * 1e3:g} ms | ratio")  # fmt: skip
    print("|---|---:|---:|---:|")
    for name in cases:
        blind, told = best[name, False], best[name, True]
        print(f"| {name} | {blind:.1f} | {told:.1f} | {told / blind:.2f} |")


if __name__ == "__main__":
    main()
