"""Speed of evaluation: one episode at a time against batches, the local pool against Ray.

Run: ``python -m experiments.benchmark_eval [--quick]``. Prints, in one run on this
machine:

- episodes per second of each policy one at a time (``batch=1``) and, for a policy that
  takes a batch, n at once on the native vector env (the same episodes, bit for bit);
- the wall time of 1 000 NMPC + balancer episodes of 5 s (the issue's goal: ≤ 20 s);
- the wall time of the full comparison (every controller × the shipped scenarios × 20
  seeds) on the local pool and on Ray: on an instance the run starts, and on one running
  before (goals: ≤ 15 s; Ray within 20 % of the pool);
- the wall time of a 10⁴-episode sweep of NMPC + balancer over T × ts × plant (goal ≤ 3 min).

Caches are not used (each comparison runs fresh) and compiled code is warmed first.
``--quick`` scales the episode counts down by 10 for a smoke run.
"""

from __future__ import annotations

import argparse
import itertools
import tempfile
import time
from collections.abc import Sequence
from typing import Any

from experiments.machine import machine_summary
from rip_gym.envs.make import make_env
from rip_gym.evaluation.compare import OK, compare, load_scenarios
from rip_gym.evaluation.evaluate import evaluate
from rip_gym.jobs import run_jobs
from rip_gym.policies.registry import make_policy, policy_names

POLICIES = ("zero", "lqr", "energy", "nmpc", "nmpc-alone", "nmpc-alone-washout", "sac", "ppo")
# The paper's ranges (Section 5.2) and two plants: nominal and the experiment-like mismatch.
HORIZONS = (0.30, 0.35, 0.40, 0.45)
PERIODS = (0.004, 0.005, 0.006)
PLANTS = {"nominal": {}, "mismatch": {"params": {"m2": 0.04474 * 1.05, "Fv1": 0.015, "Fc1": 0.0120}}}


def episodes_per_second(policy: str, episodes: int, batch: int | None) -> float:
    start = time.perf_counter()
    evaluate(policy, {}, episodes=episodes, seed=0, batch=batch, progress=False)
    return episodes / (time.perf_counter() - start)


def is_batched(policy: str) -> bool:
    env = make_env()
    try:
        return bool(getattr(make_policy(policy, env), "batched", False))
    finally:
        env.close()


def per_policy(scale: float) -> list[tuple[str, float, float | None]]:
    """(policy, episodes/s one at a time, episodes/s batched or None)."""
    rows = []
    for policy in POLICIES:
        if policy not in policy_names():
            continue
        one = episodes_per_second(policy, max(2, round(20 * scale)), batch=1)
        many = episodes_per_second(policy, max(10, round(200 * scale)), batch=None) if is_batched(policy) else None
        rows.append((policy, one, many))
    return rows


def timed_compare(backend: str, seeds: int) -> tuple[float, int]:
    """Wall time (s) of a full comparison, and how many policies it ran (those not skipped)."""
    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        results = compare(policy_names(controllers=True), load_scenarios(), range(seeds), workers=2, out=out,
                          progress=False, backend=backend)  # fmt: skip
        return time.perf_counter() - start, len({r["policy"] for r in results if r["status"] == OK})


def _on_running_ray(seeds: int) -> tuple[float, float]:
    """Two comparisons on a Ray instance started beforehand (as a cluster is): the first
    starts Ray's workers, the second reuses them with their imports done."""
    import ray

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        return timed_compare("ray", seeds)[0], timed_compare("ray", seeds)[0]
    finally:
        ray.shutdown()


def _sweep_cell(horizon: float, dt: float, plant: dict[str, Any], episodes: int) -> float:
    report = evaluate("nmpc", {"dt": dt, **plant}, episodes=episodes, seed=0, progress=False,
                      policy_kwargs={"swing_up": {"horizon": horizon}})  # fmt: skip
    return report["aggregate"]["swung_up_rate"]


def timed_sweep(episodes: int) -> tuple[float, int]:
    cells = list(itertools.product(HORIZONS, PERIODS, PLANTS.values()))
    per_cell = max(1, episodes // len(cells))
    start = time.perf_counter()
    list(run_jobs(_sweep_cell, [(*cell, per_cell) for cell in cells], workers=2))
    return time.perf_counter() - start, per_cell * len(cells)


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a tenth of the episodes (a smoke run)")
    scale = 0.1 if parser.parse_args(argv).quick else 1.0
    print(machine_summary())
    evaluate("nmpc", {"max_episode_steps": 20}, episodes=2, progress=False)  # compile/load the kernels
    print("\n| policy | episodes/s one at a time | episodes/s batched | speed-up |\n|---|---:|---:|---:|")
    for policy, one, many in per_policy(scale):
        batched = f"{many:.1f} | {many / one:.1f}x" if many else "- | -"
        print(f"| {policy} | {one:.1f} | {batched} |")
    n = round(1000 * scale)
    start = time.perf_counter()
    evaluate("nmpc", {}, episodes=n, seed=0, progress=False)
    print(f"\n{n} NMPC + balancer episodes of 5 s: {time.perf_counter() - start:.1f} s (batch automatic)")
    seeds = max(2, round(20 * scale))
    (local, ran), (cold, _) = timed_compare("local", seeds), timed_compare("ray", seeds)
    warm = _on_running_ray(seeds)
    registered = len(policy_names(controllers=True))
    print(f"full comparison ({ran} policies run of {registered} registered x 5 scenarios x {seeds} seeds): "
          f"local pool {local:.1f} s; Ray starting its own instance {cold:.1f} s ({100 * (cold / local - 1):+.0f} %); "
          f"Ray on a running instance {warm[0]:.1f} s ({100 * (warm[0] / local - 1):+.0f} %), "
          f"again with its workers warm {warm[1]:.1f} s")  # fmt: skip
    wall, done = timed_sweep(round(10_000 * scale))
    print(f"sweep of NMPC + balancer over T x ts x plant: {done} episodes in {wall:.1f} s")


if __name__ == "__main__":
    main()
