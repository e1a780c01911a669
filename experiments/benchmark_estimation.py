"""What an estimator costs a sample, batched and alone, and what it adds to NMPC alone's step, in one run.

Run: ``python -m experiments.benchmark_estimation [--rounds N]``.

1. Each estimator of :mod:`rip_gym.estimation` (``euler``, ``washout``, ``kalman``, and
   ``ekf``, ``ukf`` and ``mhe``, each alone and with the disturbance state at nmpc-robust's
   settings, and the moving horizon with the EKF's noise in its window): µs per env-step of
   ``estimate`` plus ``applied`` on a batch of 1000 envs and on one env, from recorded measured states and torques of the experiment plant (issue 19's
   goals: the EKF ≤ 2 µs batched at n = 1000, ≤ 10 µs alone). Best of ``--rounds`` rounds,
   each the median of 2000 calls (the machine's other jobs only slow a call down). Beside the
   cost, what it buys: the RMS velocity error (rad/s) against the true state in the swing-up
   and within the capture region (0.3 rad), over 20 recorded 5 s episodes.
2. A single env's ``predict`` of NMPC alone without an estimator (``nmpc-alone-washout``, the
   peer) and of ``nmpc-robust`` (the same NMPC with the EKF, the horizon shortened near the
   top), over 5 s episodes of the experiment plant: p50 and p99 (µs), and the p99 as a share
   of the 5 ms period (goal: within 10 %).
"""

from __future__ import annotations

import argparse
import time
from typing import NamedTuple

import gymnasium as gym
import numpy as np

import rip_gym
from experiments.machine import machine_summary
from experiments.plants import experiment_env
from nmpc.robust import ESTIMATOR
from rip_gym.estimation import make_estimator
from rip_gym.evaluation.evaluate import CAPTURE_ANGLE, upright_error
from rip_gym.policies.base import observations_to_states
from rip_gym.policies.registry import make_policy

ROBUST = {key: value for key, value in ESTIMATOR.items() if key not in ("name", "compensate")}
ESTIMATORS = {
    "euler": ("euler", {}),
    "washout": ("washout", {}),
    "kalman": ("kalman", {}),
    "ekf": ("ekf", {}),
    "ekf + d (nmpc-robust's)": ("ekf", ROBUST),
    "ukf": ("ukf", {}),
    "ukf + d": ("ukf", ROBUST),
    "mhe": ("mhe", {}),
    "mhe + d": ("mhe", ROBUST),
    "mhe + d, the EKF's noise in the window": ("mhe", {**ROBUST, "window_noise": True}),
}
CALLS = 2000
#: Fewer calls a round for an estimator of over 100 µs an env-step.
CALLS_OF = {"mhe + d, the EKF's noise in the window": 200}


class Recording(NamedTuple):
    """n envs of the experiment plant swinging up under NMPC + balancer, per sample."""

    measured: np.ndarray  # (steps, n, 4): encoder angles and the env's velocity estimates
    truth: np.ndarray  # (steps, n, 4): the true state
    torques: np.ndarray  # (steps, n): the torque applied after the sample (N·m)


def record(n: int, steps: int) -> Recording:
    """A :class:`Recording` of `n` envs over `steps` samples from seeds 0 … n − 1."""
    envs = gym.make_vec(rip_gym.ENV_ID, num_envs=n, vectorization_mode="vector_entry_point", **experiment_env())
    policy = make_policy("nmpc", gym.make(rip_gym.ENV_ID, **experiment_env()))
    obs, info = envs.reset(seed=0)
    measured, truth, torques = [], [], []
    for k in range(steps):
        measured.append(observations_to_states(obs, "angles"))
        truth.append(info["state"].copy())
        action, _ = policy.predict(obs, episode_start=np.full(n, k == 0))
        obs, _, _, _, info = envs.step(action)
        torques.append(info["torque"].copy())
    return Recording(np.array(measured), np.array(truth), np.array(torques))


def estimator_us(name: str, settings: dict, run: Recording, rounds: int, calls: int = CALLS) -> float:
    """µs per env-step of `name` over the recorded run, best of `rounds` medians of `calls` calls."""
    estimator = make_estimator(name, gym.make(rip_gym.ENV_ID, **experiment_env()), **settings)
    steps, n, _ = run.measured.shape
    starts = np.ones(n, bool)
    estimator.estimate(run.measured[0], starts)  # compiles
    best = np.inf
    for _ in range(rounds):
        times = np.empty(calls)
        for k in range(calls):
            t0 = time.perf_counter()
            estimator.estimate(run.measured[k % steps], starts if k % steps == 0 else np.zeros(n, bool))
            estimator.applied(run.torques[k % steps])
            times[k] = time.perf_counter() - t0
        best = min(best, float(np.median(times)) / n * 1e6)
    return best


def estimator_errors(name: str, settings: dict, run: Recording) -> tuple[float, float]:
    """RMS velocity error (rad/s) of `name` over the recorded run: (swing-up, capture region)."""
    estimator = make_estimator(name, gym.make(rip_gym.ENV_ID, **experiment_env()), **settings)
    steps, n, _ = run.measured.shape
    errors = np.empty((steps, n, 2))
    for k in range(steps):
        errors[k] = estimator.estimate(run.measured[k], np.full(n, k == 0))[:, 2:] - run.truth[k, :, 2:]
        estimator.applied(run.torques[k])
    squared = np.sum(errors * errors, axis=2)
    inside = np.abs(upright_error(run.truth.reshape(-1, 4))).reshape(steps, n) < CAPTURE_ANGLE
    return float(np.sqrt(np.mean(squared[~inside]))), float(np.sqrt(np.mean(squared[inside])))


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
    batch, single, errors = record(1000, 200), record(1, 1000), record(20, 1000)
    print(f"\nestimator | µs per env-step, n = 1000 | µs, one env | velocity error swing-up / capture (rad/s)"
          f"  (best of {args.rounds} medians of {CALLS} calls, of {min(CALLS_OF.values())} for the slowest;"
          " errors over 20 episodes of 5 s)")  # fmt: skip
    print("|---|---:|---:|---:|")
    for label, (name, settings) in ESTIMATORS.items():
        swing, capture = estimator_errors(name, settings, errors)
        calls = CALLS_OF.get(label, CALLS)
        print(f"| {label} | {estimator_us(name, settings, batch, args.rounds, calls):.3f} | "
              f"{estimator_us(name, settings, single, args.rounds, calls):.2f} | {swing:.3f} / {capture:.3f} |")  # fmt: skip
    print(f"\npolicy, one env | predict p50 µs | p99 µs | p99 of the 5 ms period  ({args.rounds} episodes of 5 s)")
    print("|---|---:|---:|---:|")
    for name in ("nmpc-alone-washout", "nmpc-robust"):
        p50, p99 = predict_us(name, args.rounds)
        print(f"| {name} | {p50:.1f} | {p99:.1f} | {p99 / 5000:.1%} |")


if __name__ == "__main__":
    main()
