"""ILC as the paper ran it (Section 5.1): the readings of a = 0.9's time scale; a score of claims (e), (f).

Run: ``python -m experiments.ilc_paper [--out DIR] [--seeds N]`` (default
``results/ilc/``, seeds 0 … 19; about 100 s on one core).

The paper prints N = 10 Laguerre functions with a = 0.9 at ts = 5 ms over M = 300, but
not the time unit of a. Every reading below keeps N = 10, T = 1.5 s, γ = 0.45,
u_max = 0.45 N·m and the paper's update (``preset="paper"`` of
:data:`ilc.learning.PRESETS`); they differ in how a = 0.9 becomes the sampled Ψ:

*a per sample* (τ = ts, ``preset="paper"``)
    Appendix A's recursion once per 5 ms sample: what the formula gives at the paper's
    sample time (a continuous pole of 21 1/s).
*a per τ = k ts, sampled every step*
    The discrete pole a^{1/k} per sample, so that the functions decay by a once per τ.
*the recursion held k samples*
    ``LaguerreBasis(10, 0.9, hold=k)``: the recursion advanced every k samples (a
    staircase input).
*continuous, p = −ln(a)/τ*
    Appendix A's continuous functions (eq. 17) sampled at ts
    (:class:`ilc.basis.ContinuousLaguerreBasis`).
*a = 0.95 per sample*, and *Fourier N = 10* (claim (f): Laguerre against Fourier),
and the default N = 30 for reference.

Normalization is not a reading of its own: the √(1−a²) lost in the print scales every
function alike, which scales λ but leaves the solved input and the updates the same.

For each reading, on the experiment plant as the paper's ILC ran
(``experiment_env(velocity_estimator="euler")``) and seeds 0 … N−1 (learning runs of
4 trials, iterations 0 … 3): the model solve (converged, iterations, max |u|), the
median ‖D e‖ of the first trial (the model's solution played on the plant), the
fraction captured within 3 learning iterations, the mean iteration of the first
capture, the swings before the swing-up (θ2's turning points before it first comes
within 0.2 rad of upright) and max |u| of the captured trial. Each learning run is
cached (``<out>/runs/paper/…``), so an interrupted sweep resumes.

Writes ``paper.csv``, ``paper.md`` (also printed) and ``paper.png`` (capture fraction
per reading).

:func:`score_ilc` is the same measurement for one configuration, uncached, for
``experiments/calibrate.py``.
"""

from __future__ import annotations

import math
import pathlib
import time
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from tqdm import tqdm

from experiments.common import (
    Job,
    count_text,
    figure,
    fmt,
    markdown_table,
    mean_or_none,
    parser,
    run_jobs,
    save_figure,
    write_csv,
    write_text,
)
from experiments.episodes import phases, swings_before, upright_error
from experiments.ilc_common import DEFAULT_OUT, slug
from experiments.plants import experiment_env
from ilc import (
    Basis,
    ContinuousLaguerreBasis,
    FourierBasis,
    ILCSettings,
    LaguerreBasis,
    learn,
)
from ilc.learning import options_for
from ilc.learning import preset as preset_fields
from ilc.trials import TrialRecord

__all__ = ["ITERATIONS", "readings", "run_one", "score_ilc", "settings_of"]

#: Learning iterations 0 … ITERATIONS counted (the paper captured after three).
ITERATIONS = 3
_A, _TS = 0.9, 0.005


def readings() -> dict[str, Basis]:
    """Label → basis of every reading of the sweep (see the module docstring)."""
    out: dict[str, Basis] = {"a per sample, τ = 5 ms (preset=paper)": LaguerreBasis(10, _A)}
    for k in (2, 2.5, 3, 3.5, 4):
        out[f"a per τ = {k * _TS * 1e3:g} ms, every sample"] = LaguerreBasis(10, _A ** (1.0 / k))
    for k in (2, 3, 4):
        out[f"recursion held {k} samples"] = LaguerreBasis(10, _A, hold=k)
    for k in (1, 2, 2.5, 3, 3.5, 4):
        pole = -math.log(_A) / (k * _TS)
        out[f"continuous, p = {pole:.1f} 1/s (τ = {k * _TS * 1e3:g} ms)"] = ContinuousLaguerreBasis(
            10, pole, _TS
        )
    out["a = 0.95 per sample"] = LaguerreBasis(10, 0.95)
    out["Fourier N = 10"] = FourierBasis(10)
    out["Laguerre N = 30, a = 0.9 (default basis)"] = LaguerreBasis(30, _A)
    return out


def settings_of(
    model_params: Mapping[str, float] | None, plant_env: Mapping[str, Any], name: str, basis: Basis | None
) -> ILCSettings:
    """The ILC settings of preset `name` for the plant's dt, with the model `model_params` and `basis`."""
    changes: dict[str, Any] = {"dt": float(plant_env.get("dt", _TS)), "params": dict(model_params or {})}
    if basis is not None:
        changes["basis"] = basis
    return ILCSettings(**{**preset_fields(name)[0], **changes})


def run_one(settings: ILCSettings, name: str, plant_env: Mapping[str, Any], seed: int) -> dict[str, Any]:
    """One learning run of ITERATIONS + 1 trials at most, summarized (JSON-able).

    Keys: ``captured_at`` (iteration of the first capture, None if none), ``trials``,
    ``swings`` and ``max_abs_u`` (of the captured trial; of the last if none captured),
    ``error_norms`` (‖D e‖ per trial) and the model solve's ``solve_converged``,
    ``solve_iterations``, ``solve_max_abs_u``.
    """
    kept: dict[str, TrialRecord] = {}

    def keep(record: TrialRecord) -> None:
        kept["last"] = record

    options = options_for(name, max_trials=ITERATIONS + 1)
    run = learn(settings, options, plant_env, seed, progress=False, on_trial=keep)
    states = kept["last"].episode.states
    ups = phases(upright_error(states)).swing_ups
    return {
        "seed": seed,
        "captured_at": run.captured_at,
        "trials": len(run.trials),
        "swings": swings_before(states[:, 1], ups[0] if ups else None),
        "max_abs_u": run.trials[-1].max_abs_torque,
        "error_norms": [t.error_norm for t in run.trials],
        "solve_converged": run.open_loop["converged"],
        "solve_iterations": run.open_loop["iterations"],
        "solve_max_abs_u": run.open_loop["max_abs_input"],
    }


def _summary(runs: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Pooled statistics of run_one's results for one configuration."""
    firsts = [r["captured_at"] for r in runs]
    hits = [c for c in firsts if c is not None and c <= ITERATIONS]
    captured = [r for r in runs if r["captured_at"] is not None]
    first = runs[0]
    return {
        "runs": len(runs),
        "captured_within_3": len(hits) / len(runs),
        "mean_iterations": mean_or_none(firsts),
        "solve_converged": bool(first["solve_converged"]),
        "solve_iterations": int(first["solve_iterations"]),
        "solve_max_abs_u": float(first["solve_max_abs_u"]),
        "swings": mean_or_none(r["swings"] for r in captured),
        "max_abs_u": max((r["max_abs_u"] for r in captured), default=None),
        "first_error": float(np.median([r["error_norms"][0] for r in runs])),
    }


def score_ilc(
    model_params: Mapping[str, float] | None,
    plant_env: Mapping[str, Any],
    seeds: Sequence[int],
    preset: str = "paper",
    basis: str | Basis = "laguerre",
) -> dict[str, Any]:
    """Claims (e) and (f) of issue 10 as numbers: ILC learning on a plant, over seeds.

    Cost: one learning run per seed of at most 4 trials of 5 s (0.1–0.4 s each on one
    core), about 0.3–1.5 s per seed, so 3–15 s for 10 seeds (plus about 30 s of
    Numba compilation once per process). Runs one after another, in this process.

    Parameters
    ----------
    model_params : mapping or None
        The controllers' model (the ILC model and the balancer): field overrides of
        the ``"default"`` parameters; None: ``"default"``.
    plant_env : mapping
        Keywords of the plant's env, e.g. ``experiment_env(velocity_estimator="euler")``
        (its ``params`` are the plant's; the learning's :data:`ilc.trials.DEFAULT_ENV`
        fills in what is missing).
    seeds : sequence of int
        The learning runs' seeds (each draws its trials' start noise).
    preset : str
        A name of :data:`ilc.learning.PRESETS` (``"paper"`` or ``"default"``).
    basis : {"laguerre", "fourier"} or Basis
        ``"laguerre"``: the preset's basis; ``"fourier"``: Fourier with the preset's N
        (claim (f)); or a basis of its own.

    Returns
    -------
    dict
        ``captured_within_3`` (fraction of seeds captured by the balancer within 3
        learning iterations), ``mean_iterations`` (mean iteration of the first capture
        over the captured runs, None if none), ``solve_converged`` (the model solve),
        ``solve_iterations``, ``solve_max_abs_u``, ``swings`` (mean swings before the
        swing-up of the captured trials), ``max_abs_u`` (N·m, largest over the
        captured trials), ``first_error`` (median ‖D e‖ of the first trial, the model's
        solution played on the plant), ``runs`` and ``elapsed`` (s).

    Raises
    ------
    ValueError
        For an unknown preset or basis name, or no seeds.
    """
    if not seeds:
        raise ValueError("score_ilc needs at least one seed")
    settings = settings_of(model_params, plant_env, preset, None)
    if basis == "fourier":
        settings = settings.replace(basis=FourierBasis(settings.basis.n_functions))
    elif isinstance(basis, Basis):
        settings = settings.replace(basis=basis)
    elif basis != "laguerre":
        raise ValueError(f"unknown basis {basis!r}; allowed: 'laguerre', 'fourier' or a Basis")
    start = time.perf_counter()
    runs = [run_one(settings, preset, dict(plant_env), int(seed)) for seed in seeds]
    return {**_summary(runs), "elapsed": time.perf_counter() - start}


def _job(
    label: str, settings: ILCSettings, plant_env: Mapping[str, Any], seed: int, out: pathlib.Path
) -> Job:
    def compute(bar: tqdm) -> dict[str, Any]:
        return run_one(settings, "paper", plant_env, seed)

    config = {"settings": settings.to_dict(), "env": plant_env, "seed": seed, "iterations": ITERATIONS}
    return Job(out / "runs" / "paper" / slug(label) / f"seed{seed}.json", config, compute, 1)


def _row(label: str, s: Mapping[str, Any]) -> list[Any]:
    return [
        label,
        "converged" if s["solve_converged"] else "not converged",
        s["solve_iterations"],
        fmt(s["solve_max_abs_u"], ".3f"),
        fmt(s["first_error"]),
        count_text(s["captured_within_3"], s["runs"]),
        fmt(s["mean_iterations"]),
        fmt(s["swings"], ".1f"),
        fmt(s["max_abs_u"], ".3f"),
    ]


def plot(rows: Sequence[Mapping[str, Any]], path: pathlib.Path) -> None:
    fig, axes = figure(1, 1, size=(8.0, 5.0))
    ax = axes[0, 0]
    y = np.arange(len(rows))
    ax.barh(y, [100 * r["captured_within_3"] for r in rows], color="tab:blue")
    ax.axvline(90, color="k", linestyle="--", linewidth=0.8, label="goal 90 %")
    ax.set_yticks(
        y, [r["reading"] + ("" if r["solve_converged"] else " (no solve)") for r in rows], fontsize="small"
    )
    ax.invert_yaxis()
    ax.set(xlabel="captured within 3 learning iterations (% of seeds)", xlim=(0, 100))
    ax.set_title("ILC, N = 10 (unless noted), experiment plant", fontsize="medium")
    ax.legend(fontsize="small")
    save_figure(fig, path)


def main(argv: Sequence[str] | None = None) -> None:
    args = parser(__doc__, DEFAULT_OUT, seeds=20).parse_args(argv)
    out: pathlib.Path = args.out
    seeds = list(range(args.seeds))
    plant = experiment_env(velocity_estimator="euler")
    configs = {label: settings_of(None, plant, "paper", b) for label, b in readings().items()}
    jobs = [_job(label, s, plant, seed, out) for label, s in configs.items() for seed in seeds]
    results = iter(run_jobs(jobs, "ILC readings", "run"))
    rows = []
    for label in configs:
        runs = [next(results) for _ in seeds]
        rows.append({"reading": label, **_summary(runs), "first_captures": [r["captured_at"] for r in runs]})
    columns = ["reading", "runs", "captured_within_3", "mean_iterations", "solve_converged",
               "solve_iterations", "solve_max_abs_u", "first_error", "swings", "max_abs_u"]  # fmt: skip
    write_csv(rows, columns, out / "paper.csv")
    plot(rows, out / "paper.png")
    headers = ["reading (N = 10, a = 0.9)", "model solve", "iterations", "max \\|u\\| solve",
               "‖D e‖ trial 0", "captured ≤ 3", "mean first", "swings", "max \\|u\\| captured"]  # fmt: skip
    intro = (
        f"Experiment plant, Euler velocities, seeds 0 … {len(seeds) - 1}; the paper's update "
        f"(preset=paper), iterations 0 … {ITERATIONS}."
    )
    text = "\n\n".join(
        ["# ILC as the paper ran it", intro, markdown_table(headers, [_row(r["reading"], r) for r in rows])]
    )
    write_text(text + "\n", out / "paper.md")
    print(text)


if __name__ == "__main__":
    main()
