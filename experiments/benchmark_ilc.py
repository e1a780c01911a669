"""Speed of the ILC: the open-loop solve on the model, a trial, an update, a learning run.

Run: ``python -m experiments.benchmark_ilc``. Prints, after a warm-up that loads the
compiled code:

* the wall time of the open-loop solve from rest (:func:`ilc.solve_open_loop`, default
  settings and the Fourier basis): median and worst of 20 solves, with the iterations
  and the time per iteration (target: ≤ 1 s);
* the median wall time of one trial on the plant (5 s = 1000 samples through
  ``gym.make``, playback then balancer) and of one update (linearization along the
  measured trajectory, gradient, minimum-norm solve);
* the wall time of a whole learning run (solve, trials until capture) on the
  experiment plant, seeds 0 … 4.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from experiments.ilc_common import plant_env
from experiments.machine import machine_summary
from ilc import FourierBasis, ILCSettings, LearningOptions, learn, solve_open_loop
from ilc.trials import run_trial, trial_env, trial_seed
from ilc.update import learning_direction
from rip_gym.policies.balancer import LQRBalancer


def timed(fn: Callable[[], object], repeats: int) -> np.ndarray:
    """Wall times (s) of `repeats` calls."""
    out = np.empty(repeats)
    for i in range(repeats):
        t0 = time.perf_counter()
        fn()
        out[i] = time.perf_counter() - t0
    return out


def solve_report(label: str, settings: ILCSettings, repeats: int = 20) -> str:
    result = solve_open_loop(settings)  # warm-up
    times = timed(lambda: solve_open_loop(settings), repeats)
    per = np.median(times) / max(result.iterations, 1)
    return (
        f"open-loop solve, {label}: median {1e3 * np.median(times):.1f} ms, worst {1e3 * times.max():.1f} ms, "
        f"{result.iterations} iterations ({1e6 * per:.0f} µs each), converged={result.converged}"
    )


def main() -> None:
    print(machine_summary())
    settings = ILCSettings()
    print(solve_report(f"default ({settings.basis}, {settings.method})", settings))
    print(solve_report("default with RK4", settings.replace(method="rk4")))
    print(solve_report("Fourier N=10", settings.replace(basis=FourierBasis(10))))

    options = LearningOptions()
    env = trial_env(settings, options, plant_env("experiment"))
    balancer = LQRBalancer(env, params=settings.params)
    lam = solve_open_loop(settings).coefficients
    record = run_trial(env, lam, settings, trial_seed(0, 0), balancer)
    trial_times = timed(lambda: run_trial(env, lam, settings, trial_seed(0, 0), balancer), 10)
    update_times = timed(
        lambda: learning_direction(lam, record.measured, record.episode.torques, settings), 50
    )
    env.close()
    print(f"one trial (1000 samples, 5 s simulated): median {1e3 * np.median(trial_times):.1f} ms")
    print(f"one update: median {1e3 * np.median(update_times):.2f} ms")

    runs = []
    t0 = time.perf_counter()
    for seed in range(5):
        runs.append(learn(settings, options, plant_env("experiment"), seed, progress=False))
    elapsed = time.perf_counter() - t0
    trials = sum(len(r.trials) for r in runs)
    print(
        f"learning runs on the experiment plant, seeds 0-4: {elapsed:.2f} s for {trials} trials, "
        f"first captures at iterations {[r.captured_at for r in runs]}"
    )


if __name__ == "__main__":
    main()
