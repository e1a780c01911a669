"""The ILC experiments (Section 5.1): plants, sweeps of learning runs, cached per run.

The scripts ``ilc_figure1``, ``ilc_convergence`` and ``ilc_bases`` build on this module.

Plants
------
All are the experiment rig of :mod:`experiments.plants` sensed as the learning expects
(:data:`ilc.trials.DEFAULT_ENV`: the paper's Euler velocity estimates of its ILC runs,
angle observations): 1024-count encoders, Coulomb friction (which the ILC model leaves
out) and RK4 substeps (against the model's Euler map), started as the env resets:
hanging, ±0.05 rad and rad/s of uniform noise, a new draw every trial. They differ in
their parameters against the ``"default"`` set that the ILC model and the balancer
use (:data:`PLANTS`):

``experiment`` (the default experiment plant)
    The experiment plant's mismatch (:func:`experiments.plants.experiment_params`):
    m2 + 5 %, Fv1 × 1.5, Fc1 × 1.5.
``nominal``
    The ``"default"`` parameters: the only mismatch is the model's (Coulomb friction,
    discretization) and the sensing.
``masses +10 %``, ``masses −10 %``
    m1 and m2 scaled (the inertias about the centres of mass kept).
``Coulomb ×2``
    The arm's Coulomb friction Fc1 doubled (the pendulum has none).

Sweeps
------
Every learning run of a sweep is cached in a file of its own,
``<out>/runs/<cell>/seed<k>.json`` (:func:`experiments.common.cached`: the run as
:meth:`ilc.runfile.LearningRun.to_dict` gives it, with the settings it was learned
with): an interrupted sweep resumes with the runs it has not done, and a finished one
is read back. A file made with other settings is recomputed. The cache is keyed on the
settings, not on the code: after changing the ILC code, delete ``<out>/runs``.
"""

from __future__ import annotations

import dataclasses
import pathlib
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np
from tqdm import tqdm

from experiments.common import Job, run_jobs
from experiments.plants import experiment_env, experiment_params, scaled
from ilc import ILCSettings, LearningOptions, LearningRun, learn
from ilc.trials import DEFAULT_ENV

__all__ = [
    "DEFAULT_OUT",
    "PLANTS",
    "TRIAL_COLUMNS",
    "Cell",
    "capture_rate",
    "error_table",
    "first_captures",
    "plant_env",
    "run_cells",
    "slug",
    "trial_rows",
]

#: Default output folder of the ILC experiments.
DEFAULT_OUT = pathlib.Path("results/ilc")

#: Plant parameter overrides of ``"default"`` by name (see the module docstring).
PLANTS: dict[str, dict[str, float]] = {
    "experiment": experiment_params(),
    "nominal": {},
    "masses +10 %": scaled(m1=1.1, m2=1.1),
    "masses -10 %": scaled(m1=0.9, m2=0.9),
    "Coulomb x2": scaled(Fc1=2.0),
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
    """Env keywords of the plant `name` of :data:`PLANTS`: the experiment rig, as the learning senses it."""
    if name not in PLANTS:
        raise ValueError(f"unknown plant {name!r}; allowed: {list(PLANTS)}")
    return experiment_env(**{**DEFAULT_ENV, "params": dict(PLANTS[name])})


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


def _job(cell: Cell, seed: int, out: pathlib.Path) -> Job:
    """The learning run of `cell` with `seed`, cached as a dict; it advances the bar by trials."""

    def compute(bar: tqdm) -> dict[str, Any]:
        def advance(_record: Any) -> None:
            bar.update(1)

        run = learn(cell.settings, cell.options, cell.env_kwargs, seed, progress=False, on_trial=advance)
        return run.to_dict()

    config = {
        "settings": cell.settings.to_dict(),
        "options": cell.options.to_dict(),
        "env": cell.env_kwargs,
        "seed": seed,
    }
    return Job(out / "runs" / cell.name / f"seed{seed}.json", config, compute, cell.options.max_trials)


def run_cells(
    cells: Sequence[Cell], seeds: Sequence[int], out: pathlib.Path, desc: str
) -> list[list[LearningRun]]:
    """Learn every cell for every seed, resumably; one progress bar over all trials.

    Returns
    -------
    list of list of LearningRun
        Per cell, the runs of the seeds in order.
    """
    results = run_jobs([_job(cell, int(seed), out) for cell in cells for seed in seeds], desc, "trial")
    runs = iter(LearningRun.from_dict(result) for result in results)
    return [[next(runs) for _ in seeds] for _ in cells]


def first_captures(runs: Iterable[LearningRun]) -> list[int | None]:
    """The iteration (trial index) of each run's first capture, None if none."""
    return [run.captured_at for run in runs]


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
