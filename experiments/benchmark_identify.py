"""Speed of ``rip_gym.identification.identify`` on 20 s of data, against two peers.

Run: ``python -m experiments.benchmark_identify``. On one hidden rig
(``experiments.identify.hidden_rig``), 20 s of the ``excite`` multisine at 5 ms with
1024-count encoders to fit and 10 s of another realization held out; prints the wall
time and the worst relative error of the inertial and gravity base parameters of

* ``identify`` as shipped (the convention check, both stages, the held-out fit), the
  median of 5 calls, the same without its limit of one BLAS thread (``identify.__wrapped__``:
  OpenBLAS's own thread count), and its first call in a fresh process with an empty
  numba cache (compiling);
* its linear stage alone (filtered derivatives and weighted least squares);
* a plain ``scipy.optimize.least_squares`` on the same simulation error from the same
  start: its default 2-point Jacobian, one simulation per unknown (75 here), and the
  dense ``exact`` trust-region solver, instead of 15 simulations and LSMR on the sparse
  Jacobian.

The goal is at most 10 s for the whole fit on 2 cores.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
import warnings

import numpy as np
import scipy.optimize
import threadpoolctl

from experiments.identify import INERTIAL, hidden_rig, relative_errors, simulated_runs
from experiments.machine import machine_summary
from rip_gym.identification import BASE, identify
from rip_gym.identification import fit as stages
from rip_gym.identification.base import base_of, scales
from rip_gym.model.params import PRESETS

RIG_SEED = 2024
REPEATS = 5
#: Run in a fresh process with an empty numba cache: record, then time the first identify.
_COLD = """
import time, numpy as np
from experiments.identify import hidden_rig, simulated_runs
from rip_gym.identification import identify
run, validation = simulated_runs(hidden_rig(np.random.default_rng({seed})), seed=0)
t0 = time.perf_counter()
identify([run], holdout=[validation])
print(time.perf_counter() - t0)
"""


def timed(fit, run, validation) -> tuple[list[float], object]:
    """Wall times (s) of REPEATS calls of `fit` on the run, and the last result."""
    times = []
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        result = fit([run], holdout=[validation])
        times.append(time.perf_counter() - t0)
    return times, result


def _blas_threads() -> str:
    blas = [lib for lib in threadpoolctl.threadpool_info() if lib["user_api"] == "blas"]
    return ", ".join(str(lib["num_threads"]) for lib in blas)


def worst(beta: np.ndarray, truth: np.ndarray) -> float:
    return max(abs(beta[BASE.index(n)] / truth[BASE.index(n)] - 1) for n in INERTIAL)


def linear_stage(run) -> tuple[list, np.ndarray]:
    """Stage 1 alone: the prepared run (filtered derivatives) and the weighted least
    squares on the regressor."""
    ref = PRESETS["default"]
    prepared, _ = stages._split([run], 0.0, stages.DEFAULT_CUTOFF)
    return prepared, stages._linear_stage(prepared, stages.DEFAULT_CUTOFF, base_of(ref), scales(ref))[0]


def plain_least_squares(run) -> tuple[float, int, np.ndarray]:
    """Stage 2 from the same stage-1 start with scipy's defaults (dense 2-point Jacobian, exact solver)."""
    ref = PRESETS["default"]
    prior, size = base_of(ref), scales(ref)
    started = time.perf_counter()
    prepared, beta1 = linear_stage(run)
    problem = stages.SimulationError(prepared, beta1, prior, size, stages.DEFAULT_WINDOW, 2)
    result = scipy.optimize.least_squares(
        problem.residuals,
        problem.z0,
        bounds=(problem.lower, np.inf),
        method="trf",
        x_scale=1.0,
        ftol=stages.FTOL,
    )
    return time.perf_counter() - started, result.nfev, prior + result.x[: problem.nb] * size


def main() -> int:
    print(f"machine: {machine_summary()}")
    truth = hidden_rig(np.random.default_rng(RIG_SEED))
    true = base_of(truth)
    run, validation = simulated_runs(truth, seed=0)
    print(f"data: {len(run)} samples of {run.dt * 1e3:g} ms to fit, {len(validation)} held out")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        identify([run], holdout=[validation])  # load the compiled code
        times, ident = timed(identify, run, validation)
        beta = np.array([ident.base[n] for n in BASE])
        print(
            f"identify (convention check, both stages, held-out fit): median {np.median(times):.2f} s, max {max(times):.2f} s "
            f"of {REPEATS}; worst inertial error {worst(beta, true):.2%}, "
            f"fit θ1 {ident.fit['theta1']:.1f} % θ2 {ident.fit['theta2']:.1f} %"
        )
        unlimited = timed(identify.__wrapped__, run, validation)[0]
        print(f"  without the one-BLAS-thread limit ({_blas_threads()} BLAS threads): "
              f"median {np.median(unlimited):.2f} s, max {max(unlimited):.2f} s of {REPEATS}")  # fmt: skip
        t0 = time.perf_counter()
        lin = linear_stage(run)[1]
        print(
            f"linear stage alone: {time.perf_counter() - t0:.2f} s; worst inertial error {worst(lin, true):.2%}"
        )
    seconds, nfev, plain = plain_least_squares(run)
    print(
        f"plain least_squares (2-point dense Jacobian, exact solver): {seconds:.2f} s, {nfev} evaluations; "
        f"worst inertial error {worst(plain, true):.2%}; the rel. errors of the two differ by at most "
        f"{np.max(np.abs((plain - beta) / np.where(true != 0, true, 1)))[()]:.2%}"
    )
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        out = subprocess.run([sys.executable, "-c", _COLD.format(seed=RIG_SEED)], env=env, capture_output=True,
                             text=True, check=True)  # fmt: skip
        print(f"first identify in a fresh process, empty numba cache (compiling): {float(out.stdout):.2f} s")
    errors = relative_errors(ident, truth)
    print(
        "goal: <= 10 s on 2 cores; errors: "
        + ", ".join(f"{n} {errors[n]:+.2%}" for n in INERTIAL + ("Fv1", "Fc1"))
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
