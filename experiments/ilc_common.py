"""Shared pieces of the ILC experiments (Section 5.1): plants, sweeps of learning runs, files.

The scripts ``ilc_figure1``, ``ilc_convergence`` and ``ilc_bases`` build on this module.

Plants
------
All are the env with the paper's Euler velocity estimates (``velocity_estimator="euler"``),
1024-count encoders, Coulomb friction (which the ILC model leaves out) and RK4 substeps
(against the model's Euler map), started as the env resets: hanging, ±0.05 rad and
rad/s of uniform noise, a new draw every trial. They differ in their parameters
against the ``"default"`` set that the ILC model and the balancer use
(:data:`PLANTS`):

``experiment`` (the default experiment plant)
    The stand-in for the paper's hardware shared with the NMPC experiments
    (:func:`experiments.nmpc_common.experiment_params`): m2 + 5 %, Fv1 × 1.5, Fc1 × 1.5.
``nominal``
    The ``"default"`` parameters: the only mismatch is the model's (Coulomb friction,
    discretization) and the sensing.
``masses +10 %``, ``masses −10 %``
    m1 and m2 scaled (the inertias about the centres of mass kept).
``Coulomb ×2``
    The arm's Coulomb friction Fc1 doubled (the pendulum has none).

Sweeps
------
Every learning run goes to its own run file, ``<out>/runs/<cell>/seed<k>.json``
(:mod:`ilc.learning`), after each trial: an interrupted sweep resumes where it stopped,
and a finished one is read back. A file made with other settings is recomputed. The
cache is keyed on the settings, not on the code: after changing the ILC code, delete
``<out>/runs``.
"""

from __future__ import annotations

import argparse
import dataclasses
import pathlib
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np
from tqdm import tqdm

import rip_gym
from experiments.nmpc_common import experiment_params
from ilc import ILCSettings, LearningOptions, LearningRun, learn

__all__ = [
    "DEFAULT_OUT",
    "PLANTS",
    "TRIAL_COLUMNS",
    "Cell",
    "capture_rate",
    "error_table",
    "first_captures",
    "parser",
    "plant_env",
    "run_cells",
    "slug",
    "trial_rows",
]

#: Default output folder of the ILC experiments.
DEFAULT_OUT = pathlib.Path("results/ilc")


def _scaled(**factors: float) -> dict[str, float]:
    nominal = rip_gym.get_params("default").as_dict()
    return {name: nominal[name] * factor for name, factor in factors.items()}


#: Plant parameter overrides of ``"default"`` by name (see the module docstring).
PLANTS: dict[str, dict[str, float]] = {
    "experiment": experiment_params(),
    "nominal": {},
    "masses +10 %": _scaled(m1=1.1, m2=1.1),
    "masses -10 %": _scaled(m1=0.9, m2=0.9),
    "Coulomb x2": _scaled(Fc1=2.0),
}

#: Columns of :func:`trial_rows` (after the cell's own).
TRIAL_COLUMNS = (
    "seed",
    "iteration",
    "reset_seed",
    "e_theta2",
    "e_dtheta1",
    "e_dtheta2",
    "error_norm",
    "penalty",
    "captured",
    "capture_time",
    "max_abs_torque",
    "step",
    "base",
)


def slug(text: str) -> str:
    """A file-name-safe form of a label ("masses +10 %" → "masses_p10_pct")."""
    table = str.maketrans({"+": "p", "-": "m", "%": "pct", " ": "_", "×": "x", "/": "_", "=": "", ",": "", "'": ""})
    return "_".join(filter(None, text.translate(table).split("_")))


def plant_env(name: str) -> dict[str, Any]:
    """Env keywords of the plant `name` of :data:`PLANTS` (over ``ilc.learning.DEFAULT_ENV``)."""
    if name not in PLANTS:
        raise ValueError(f"unknown plant {name!r}; allowed: {list(PLANTS)}")
    return {"params": dict(PLANTS[name])}


@dataclasses.dataclass(frozen=True)
class Cell:
    """One configuration of a sweep, learned over the same seeds as the others.

    Attributes
    ----------
    name : str
        Folder of its run files.
    settings : ILCSettings
    options : LearningOptions
    env_kwargs : mapping
    meta : mapping
        Its coordinates (e.g. the plant, the basis), the first columns of its rows.
    """

    name: str
    settings: ILCSettings
    options: LearningOptions
    env_kwargs: Mapping[str, Any]
    meta: Mapping[str, Any]


def _learn(cell: Cell, seed: int, path: pathlib.Path, bar: tqdm) -> LearningRun:
    def advance(_record: Any) -> None:
        bar.update(1)

    try:
        run = learn(
            cell.settings, cell.options, cell.env_kwargs, seed, path, progress=False, on_trial=advance
        )
    except ValueError:  # a run file of other settings: recompute
        run = learn(
            cell.settings,
            cell.options,
            cell.env_kwargs,
            seed,
            path,
            resume=False,
            progress=False,
            on_trial=advance,
        )
    return run


def run_cells(
    cells: Sequence[Cell], seeds: Sequence[int], out: pathlib.Path, desc: str
) -> list[list[LearningRun]]:
    """Learn every cell for every seed, resumably; one progress bar over all trials.

    Returns
    -------
    list of list of LearningRun
        Per cell, the runs of the seeds in order.
    """
    total = sum(c.options.max_trials for c in cells) * len(seeds)
    results = []
    with tqdm(total=total, desc=desc, unit="trial") as bar:
        for cell in cells:
            runs = []
            for seed in seeds:
                before = bar.n
                run = _learn(cell, int(seed), out / "runs" / cell.name / f"seed{seed}.json", bar)
                # Trials read back from a file, and those a capture made unnecessary.
                bar.update(before + cell.options.max_trials - bar.n)
                runs.append(run)
            results.append(runs)
    return results


def first_captures(runs: Iterable[LearningRun]) -> list[int | None]:
    """The iteration (trial index) of each run's first capture, None if none."""
    return [run.captured_at for run in runs]


def count_text(rate: float, n: int) -> str:
    """A rate over n runs as ``"k/n"``, for the tables."""
    return f"{round(rate * n)}/{n}"


def capture_rate(runs: Sequence[LearningRun], within: int) -> float:
    """Fraction of runs first captured at an iteration ≤ `within`."""
    hits = [c for c in first_captures(runs) if c is not None and c <= within]
    return len(hits) / len(runs) if runs else float("nan")


def trial_rows(runs: Iterable[LearningRun], meta: Mapping[str, Any]) -> Iterable[dict[str, Any]]:
    """One row per trial of the runs (:data:`TRIAL_COLUMNS`), after the cell's `meta`."""
    for run in runs:
        for t in run.trials:
            yield {
                **meta,
                "seed": run.seed,
                "iteration": t.index,
                "reset_seed": t.seed,
                "e_theta2": t.end_error[1],
                "e_dtheta1": t.end_error[2],
                "e_dtheta2": t.end_error[3],
                "error_norm": t.error_norm,
                "penalty": t.penalty,
                "captured": t.captured,
                "capture_time": t.capture_time,
                "max_abs_torque": t.max_abs_torque,
                "step": t.step,
                "base": t.base,
            }


def error_table(runs: Sequence[LearningRun], iterations: int) -> np.ndarray:
    """‖D e‖ (runs, iterations), NaN where a run stopped earlier."""
    out = np.full((len(runs), iterations), np.nan)
    for i, run in enumerate(runs):
        for t in run.trials[:iterations]:
            out[i, t.index] = t.error_norm
    return out


def parser(description: str | None, seeds: int) -> argparse.ArgumentParser:
    """Command line of the scripts: ``--out`` and ``--seeds``."""
    p = argparse.ArgumentParser(description=(description or "").strip().splitlines()[0])
    p.add_argument(
        "--out", type=pathlib.Path, default=DEFAULT_OUT, help=f"output folder (default {DEFAULT_OUT})"
    )
    p.add_argument(
        "--seeds", type=int, default=seeds, help=f"learning runs per cell, seeds 0 … N−1 (default {seeds})"
    )
    return p
