"""Shortening the NMPC horizon near the top (Section 5.2: "some success", ref. [20]).

"It appears that the 80-step horizon is too long at the balanced position for the
controller to react effectively to the destabilizing effect of the gravity. We have
recently tried to adjust the length of the prediction horizon near the balancing
position and had some success."

Run: ``python -m experiments.nmpc_horizon [--out DIR] [--seeds N]``.

NMPC alone fed the env's velocity estimates everywhere (``"nmpc-alone-washout"``: no
observer, no balancer; T = 0.4 s, ts = 5 ms, the paper's settings otherwise) on the
experiment plant of :mod:`experiments.plants`, with ``horizon_near`` ∈ {None
(the paper's fixed horizon), 0.2, 0.1, 0.05} s used while |wrap(θ2 − π/2)| < 0.3 rad
(``NMPCPolicy``'s ``near_threshold``), over seeded 5 s episodes (seeds 0 … N−1,
default 50). Four sensing variants of the same (mismatched) plant, to tell the
horizon's effect from the sensing's: ``washout`` (the default and the paper's:
1024-count encoders, washout velocities), ``exact`` (the same encoders, exact
velocities), ``ideal`` (exact angles and velocities) and ``euler`` (exact angles,
velocities by their Euler difference).

Per configuration: the rate of episodes swung up and held (to the end, ≥ 0.5 s), the
mean number of falls (below horizontal after a swing-up), the mean time of the first
swing-up and of the capture. Cached per configuration in ``<out>/cache/horizon/``
(resumable); writes ``horizon.md`` (also printed), ``horizon.csv``,
``horizon_episodes.csv`` and ``horizon.png``.
"""

from __future__ import annotations

import pathlib
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from experiments.common import count_text, figure, fmt, markdown_table, parser, save_figure
from experiments.episodes import DURATION
from experiments.nmpc_common import DEFAULT_OUT, Cell, run_cells, write_sweep
from experiments.plants import experiment_env

HORIZONS_NEAR = (None, 0.2, 0.1, 0.05)  # s; None: the full T everywhere
SENSING = {
    "washout": {},
    "exact": {"velocity_estimator": "exact"},
    "ideal": {"encoder_counts": None, "velocity_estimator": "exact"},
    "euler": {"encoder_counts": None, "velocity_estimator": "euler"},
}
HORIZON = 0.4  # s, the paper's T
META = ("sensing", "horizon_near")


def _near(text: str) -> float | None:
    """``--horizons-near`` values: seconds, or "none" for the fixed horizon."""
    return None if text.lower() == "none" else float(text)


def _label(horizon_near: float | None) -> str:
    return f"{HORIZON:g} s (fixed)" if horizon_near is None else f"{horizon_near:g} s"


def make_cells(sensing: Sequence[str], horizons_near: Sequence[float | None]) -> list[Cell]:
    """One NMPC-alone cell per sensing variant and near-top horizon."""
    return [
        Cell(
            name=f"{s}_near{'none' if h is None else f'{h:.3f}'}",
            policy="nmpc-alone-washout",
            env_kwargs=experiment_env(**SENSING[s]),
            policy_kwargs={"horizon": HORIZON, "horizon_near": h},
            meta={"sensing": s, "horizon_near": h},
        )
        for s in sensing
        for h in horizons_near
    ]


def table(results: Sequence[Mapping[str, Any]]) -> str:
    """Markdown table, one row per sensing variant and near-top horizon."""
    rows = [
        [
            r["sensing"],
            _label(r["horizon_near"]),
            count_text(r["held_rate"], r["n"]),
            fmt(r["falls_mean"], ".1f"),
            count_text(r["swung_up_rate"], r["n"]),
            fmt(r["first_swing_up_time_mean"]),
            fmt(r["capture_time_mean"]),
        ]
        for r in results
    ]
    headers = [
        "sensing",
        "horizon near top",
        "swung up and held",
        "falls mean",
        "swung up at all",
        "first swing-up mean (s)",
        "capture mean (s)",
    ]
    n = results[0]["n"] if results else 0
    return (
        f"### NMPC alone, horizon near the top ({n} seeded episodes each)\n\n"
        + markdown_table(headers, rows)
        + "\n"
    )


def plot(results: Sequence[Mapping[str, Any]], path: pathlib.Path) -> pathlib.Path:
    """Grouped bars: held rate, mean falls and mean first swing-up time per near-top horizon."""
    sensing = list(dict.fromkeys(r["sensing"] for r in results))
    near = list(dict.fromkeys(r["horizon_near"] for r in results))
    panels = (
        ("held_rate", "swung up and held"),
        ("falls_mean", "falls (mean)"),
        ("first_swing_up_time_mean", "first swing-up (s, mean)"),
    )
    fig, axes = figure(1, len(panels), size=(11.0, 4.0))
    width = 0.8 / len(sensing)
    for ax, (key, title) in zip(axes[0], panels):
        for i, s in enumerate(sensing):
            values = [
                next(r[key] for r in results if r["sensing"] == s and r["horizon_near"] == h) for h in near
            ]
            ax.bar(
                np.arange(len(near)) + (i - (len(sensing) - 1) / 2) * width,
                [np.nan if v is None else v for v in values],
                width,
                label=f"sensing: {s}",
            )
        ax.set_xticks(range(len(near)), [_label(h) for h in near], fontsize=8)
        ax.set_xlabel("horizon near the top")
        ax.set_title(title, fontsize=10)
        ax.grid(True, axis="y", linewidth=0.4, alpha=0.5)
    axes[0, 0].set_ylim(0, 1)
    fig.legend(*axes[0, 0].get_legend_handles_labels(), loc="outside lower center", ncols=len(sensing))
    fig.suptitle("NMPC alone on the experiment plant: horizon shortened within 0.3 rad of upright")
    return save_figure(fig, path)


def main(argv: Sequence[str] | None = None) -> int:
    """Run (or resume) the comparison, print and write the table, the CSVs and the plot."""
    p = parser(__doc__, DEFAULT_OUT, seeds=50, duration=DURATION)
    p.add_argument(
        "--horizons-near",
        type=_near,
        nargs="+",
        default=HORIZONS_NEAR,
        help="near-top horizons in s, 'none' for the fixed one",
    )
    p.add_argument("--sensing", nargs="+", choices=list(SENSING), default=list(SENSING))
    args = p.parse_args(argv)
    cells = make_cells(args.sensing, args.horizons_near)
    results = run_cells(cells, range(args.seeds), args.duration, args.out / "cache" / "horizon", "horizon")
    write_sweep(results, META, table(results), args.out / "horizon", plot, args.out / "horizon.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
