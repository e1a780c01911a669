"""Layer 6: learning curves of a training run, as CSV (written atomically) and as a plot.

One row per evaluation: env steps, wall time, returns and success rate.
"""

from __future__ import annotations

import csv
import io
import math
import os
import pathlib
from collections.abc import Mapping, Sequence

import numpy as np

from rip_gym.files import atomic_open

__all__ = [
    "CURVE_FIELDS",
    "plot_learning_curve",
    "plot_seed_curves",
    "read_learning_curve",
    "seed_spread",
    "write_learning_curve",
]

CURVE_FIELDS = (
    "steps",
    "wall_time_s",
    "eval_episodes",
    "return_mean",
    "return_std",
    "success_rate",
    "swing_up_time_mean",
    "train_return_mean",
)


def read_learning_curve(path: str | os.PathLike[str]) -> list[dict[str, float]]:
    """Rows of a ``learning_curve.csv`` as dicts of floats (NaN for empty cells)."""
    with open(path, newline="", encoding="utf-8") as f:
        return [{k: float(v) if v else math.nan for k, v in row.items()} for row in csv.DictReader(f)]


def write_learning_curve(path: pathlib.Path, rows: Sequence[Mapping[str, float]]) -> None:
    """Write the learning curve `rows` to `path` as CSV, atomically (a kill leaves the old file).

    Parameters
    ----------
    path : pathlib.Path
        The CSV file, replaced whole.
    rows : sequence of mapping
        One row per evaluation, a value for each of `CURVE_FIELDS`; NaN is written as
        an empty cell (which [`read_learning_curve`][rip_gym.training.curves.read_learning_curve] reads back as NaN), whole numbers
        without decimals, others to 6 significant digits.
    """
    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=CURVE_FIELDS, lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: _cell(row[k]) for k in CURVE_FIELDS})
    with atomic_open(path) as f:
        f.write(text.getvalue().encode("utf-8"))


def _cell(value: float) -> str:
    if math.isnan(value):
        return ""
    return str(int(value)) if value.is_integer() else f"{value:.6g}"  # steps exact, past 1e6 too


def plot_learning_curve(
    csv_path: str | os.PathLike[str], png_path: str | os.PathLike[str], title: str = "learning curve"
) -> pathlib.Path:
    """Plot success rate and mean return against env steps; written atomically.

    Returns
    -------
    pathlib.Path
        `png_path`.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = read_learning_curve(csv_path)
    steps = np.array([r["steps"] for r in rows])
    fig, (ax1, ax2) = plt.subplots(2, 1, sharex=True, figsize=(6.4, 5.2))
    ax1.plot(steps, [r["success_rate"] for r in rows], "o-")
    ax1.set(ylabel="success rate (eval)", ylim=(-0.05, 1.05), title=title)
    ax2.plot(steps, [r["return_mean"] for r in rows], "o-", label="eval (deterministic)")
    ax2.plot(steps, [r["train_return_mean"] for r in rows], ".--", label="training episodes")
    ax2.set(xlabel="env steps", ylabel="mean return")
    ax2.legend()
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    with atomic_open(png_path) as f:
        f.write(buf.getvalue())
    return pathlib.Path(png_path)


def seed_spread(curves: Sequence[Sequence[Mapping[str, float]]], key: str) -> dict[str, np.ndarray]:
    """``{"steps", "mean", "min", "max"}`` of `key` across the runs' curves, at the steps all share.

    Runs of one configuration evaluate at the same steps; a run cut short (interrupted)
    shortens the aggregate to the steps it reached.
    """
    shared = sorted(set.intersection(*(set(r["steps"] for r in rows) for rows in curves))) if curves else []
    values = np.array([[next(r[key] for r in rows if r["steps"] == s) for s in shared] for rows in curves])
    if not shared:
        return {"steps": np.zeros(0), "mean": np.zeros(0), "min": np.zeros(0), "max": np.zeros(0)}
    return {"steps": np.array(shared), "mean": values.mean(0), "min": values.min(0), "max": values.max(0)}


def plot_seed_curves(
    csv_paths: Sequence[str | os.PathLike[str]], png_path: str | os.PathLike[str], title: str = "learning curves"
) -> pathlib.Path:
    """Success rate and mean return of several seeds' runs: each run thin, their mean bold,
    the band from the lowest to the highest run shaded; written atomically."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    curves = [read_learning_curve(p) for p in csv_paths]
    fig = Figure(figsize=(6.4, 5.2), dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, 1, sharex=True)
    for ax, key, label in zip(axes, ("success_rate", "return_mean"), ("success rate (eval)", "mean return (eval)")):
        for rows in curves:
            ax.plot([r["steps"] for r in rows], [r[key] for r in rows], color="0.6", linewidth=0.7)
        spread = seed_spread(curves, key)
        ax.fill_between(spread["steps"], spread["min"], spread["max"], alpha=0.25, label="range over seeds")
        ax.plot(spread["steps"], spread["mean"], linewidth=2.0, label=f"mean of {len(curves)} seeds")
        ax.set(ylabel=label)
        ax.grid(alpha=0.3)
    axes[0].set(ylim=(-0.05, 1.05), title=title)
    axes[1].set(xlabel="env steps")
    axes[1].legend(fontsize="small")
    with atomic_open(png_path) as f:
        fig.savefig(f, format="png")
    return pathlib.Path(png_path)
