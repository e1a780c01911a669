"""The paper's robustness claim (Section 5.2) as a table: horizon T × sampling time ts.

"We have observed consistent swing-up and capture for T varying between 0.3 sec. and
0.45 sec., and ts varying between 4 ms and 6 ms. The number of swings (and hence the
time to reach the swing-up position) does vary with the choice of these parameters."

Run: ``python -m experiments.nmpc_robustness [--out DIR] [--seeds N] [--estimator robust] [--model known]``.

Every cell (T, ts) runs the same seeded episodes (seeds 0 … N−1, default N = 50) of
5 s on the experiment plant of :mod:`experiments.plants` with env ``dt = ts`` and
the NMPC's horizon T (M = round(T / ts) steps, the other NMPC settings the paper's),
for NMPC + linear balancer (policy ``"nmpc"``), for NMPC alone as the paper ran it
(``"nmpc-alone"``: the linear observer's estimate near the top) and for NMPC alone fed
washout velocities everywhere (``"nmpc-alone-washout"``).
Per cell: the swing-up rate (reached |θ2 − π/2| < 0.2 rad), the capture rate (upright
from some time to the end, for ≥ 0.5 s: ``rip_gym.evaluation.evaluate.swing_up_time``), the mean
time to capture, the number of swings before the first swing-up (half-swings:
direction reversals of θ2 by more than 0.05 rad; see ``experiments.episodes``) and the mean
number of falls.

With ``--estimator robust`` every policy is fed the estimator of ``nmpc-robust``
(:data:`nmpc.robust.ESTIMATOR`: the EKF, the arm's disturbance compensated) instead of the
env's velocities, and the files' names end in ``_robust`` (issue 19's goal: NMPC + balancer
with the EKF captures ≥ 49/50 in every cell); ``robust-ukf`` and ``robust-mhe`` put the UKF
or the moving-horizon estimator in the EKF's place, with its settings. ``--model known`` gives
the controllers (and the estimator) the plant's parameters instead of the paper's, to see
what the model's error costs; the files' names then end in ``_known``.

Resumable: each (policy, T, ts) cell's per-episode results go to
``<out>/cache/robustness/*.json`` as soon as the cell is done (atomically); a rerun
with the same settings skips those cells. Writes ``robustness.md`` (also printed),
``robustness.csv`` (per cell), ``robustness_episodes.csv`` and
``robustness_capture.png`` (heat maps of the capture rate).
"""

from __future__ import annotations

import pathlib
from collections.abc import Mapping, Sequence
from typing import Any

from experiments.common import count_text, figure, fmt, markdown_table, parser, save_figure
from experiments.episodes import DURATION
from experiments.nmpc_common import DEFAULT_OUT, Cell, nmpc_policy_kwargs, run_cells, write_sweep
from experiments.plants import experiment_env, experiment_params
from nmpc.robust import ESTIMATOR as ROBUST_ESTIMATOR
from rip_gym.model.shooting import horizon_steps

HORIZONS = (0.30, 0.35, 0.40, 0.45)  # s
SAMPLING_TIMES = (0.004, 0.005, 0.006)  # s
POLICIES = {
    "nmpc": "NMPC + linear balancer",
    "nmpc-alone": "NMPC alone (observer near the top)",
    "nmpc-alone-washout": "NMPC alone (washout only)",
}
META = ("policy", "T", "ts_ms", "M")
#: ``--estimator``'s choices: the env's velocities, nmpc-robust's estimator, or its settings
#: in the UKF or the moving-horizon estimator.
ESTIMATORS = {"none": None, "robust": ROBUST_ESTIMATOR, "robust-ukf": {**ROBUST_ESTIMATOR, "name": "ukf"},
              "robust-mhe": {**ROBUST_ESTIMATOR, "name": "mhe"}}  # fmt: skip


def make_cells(
    policies: Sequence[str], horizons: Sequence[float], sampling_times: Sequence[float], estimator: str = "none",
    model: str = "nominal",
) -> list[Cell]:
    """One cell per policy, horizon T (s) and sampling time ts (s), on the experiment plant; with
    `estimator` (a key of :data:`ESTIMATORS`) each policy is fed that estimator's state, and with
    `model` ``"known"`` the policy and its estimator are given the plant's parameters."""
    known = {"params": experiment_params()} if model == "known" else {}
    fed = {} if ESTIMATORS[estimator] is None else {"estimator": {**ESTIMATORS[estimator], **known}}
    suffix = ("" if estimator == "none" else f"_{estimator}") + ("" if model == "nominal" else f"_{model}")
    return [
        Cell(
            name=f"{p}_T{T:.3f}_ts{ts * 1e3:.1f}ms{suffix}",
            policy=p,
            env_kwargs=experiment_env(dt=ts),
            policy_kwargs={**nmpc_policy_kwargs(p, horizon=T), **fed, **known},
            meta={"policy": p, "T": T, "ts_ms": round(ts * 1e3, 6), "M": horizon_steps(T, ts)},
        )
        for p in policies
        for T in horizons
        for ts in sampling_times
    ]


FULL_HEADERS = (
    "T (s)",
    "ts (ms)",
    "M",
    "swung up",
    "captured",
    "t capture mean (s)",
    "first swing-up mean (s)",
    "swings mean",
    "swings range",
    "falls mean",
)


def _grid(
    rows: Sequence[Mapping[str, Any]],
) -> tuple[list[float], list[float], list[list[Mapping[str, Any]]]]:
    """(horizons, sampling times in ms, cells as grid[i][j] for T_i, ts_j) of one policy's rows."""
    Ts, tss = sorted({r["T"] for r in rows}), sorted({r["ts_ms"] for r in rows})
    by_key = {(r["T"], r["ts_ms"]): r for r in rows}
    return Ts, tss, [[by_key[T, ts] for ts in tss] for T in Ts]


def _cell_text(r: Mapping[str, Any]) -> str:
    """Compact cell of the grid table: captured k/n, mean swings, mean time to capture."""
    text = f"{count_text(r['held_rate'], r['n'])} captured"
    if r["swings_mean"] is not None:
        text += f", {r['swings_mean']:.1f} swings"
    return text + (f", {r['capture_time_mean']:.2f} s" if r["capture_time_mean"] is not None else "")


def _full_row(r: Mapping[str, Any]) -> list[Any]:
    """One row of the per-cell table (:data:`FULL_HEADERS`)."""
    swings = None if r["swings_min"] is None else f"{r['swings_min']}–{r['swings_max']}"
    return [
        f"{r['T']:.2f}",
        f"{r['ts_ms']:g}",
        r["M"],
        count_text(r["swung_up_rate"], r["n"]),
        count_text(r["held_rate"], r["n"]),
        fmt(r["capture_time_mean"]),
        fmt(r["first_swing_up_time_mean"]),
        fmt(r["swings_mean"], ".1f"),
        swings,
        fmt(r["falls_mean"], ".1f"),
    ]


def tables(results: Sequence[Mapping[str, Any]]) -> str:
    """Markdown: per policy a T × ts grid and the full per-cell table."""
    parts = []
    for policy, title in POLICIES.items():
        rows = [r for r in results if r["policy"] == policy]
        if rows:
            Ts, tss, grid = _grid(rows)
            grid_rows = [[f"{T:.2f}", *map(_cell_text, line)] for T, line in zip(Ts, grid)]
            parts += [
                f"### {title} ({rows[0]['n']} seeded episodes per cell)",
                "",
                markdown_table(["T (s)", *(f"ts = {ts:g} ms" for ts in tss)], grid_rows),
                "",
                markdown_table(FULL_HEADERS, map(_full_row, rows)),
                "",
            ]
    return "\n".join(parts)


def _heat_label(c: Mapping[str, Any]) -> str:
    """Annotation of a heat-map cell: capture rate, mean time to capture, swing-up rate."""
    t = "" if c["capture_time_mean"] is None else f"\n{c['capture_time_mean']:.2f} s"
    return f"{c['held_rate']:.0%}{t}\n(up {c['swung_up_rate']:.0%})"


def plot_capture(results: Sequence[Mapping[str, Any]], path: pathlib.Path) -> pathlib.Path:
    """Heat maps of the capture rate over T × ts, one panel per policy, annotated."""
    policies = [p for p in POLICIES if any(r["policy"] == p for r in results)]
    fig, axes = figure(1, len(policies), size=(4.2 * len(policies) + 0.8, 3.8))
    for ax, policy in zip(axes[0], policies):
        Ts, tss, grid = _grid([r for r in results if r["policy"] == policy])
        rates = [[c["held_rate"] for c in line] for line in grid]
        image = ax.imshow(rates, vmin=0, vmax=1, cmap="viridis", origin="lower", aspect="auto")
        for i, line in enumerate(grid):
            for j, c in enumerate(line):
                color = "w" if c["held_rate"] < 0.6 else "k"
                ax.text(j, i, _heat_label(c), ha="center", va="center", fontsize=8, color=color)
        ax.set_xticks(range(len(tss)), [f"{ts:g}" for ts in tss])
        ax.set_yticks(range(len(Ts)), [f"{T:.2f}" for T in Ts])
        ax.set_xlabel("sampling time ts (ms)")
        ax.set_ylabel("horizon T (s)")
        ax.set_title(f"{POLICIES[policy]}: capture rate", fontsize=10)
    fig.colorbar(image, ax=axes[0].tolist(), label="captured (held to the end)")
    return save_figure(fig, path)


def main(argv: Sequence[str] | None = None) -> int:
    """Run (or resume) the sweep, print and write the tables, the CSVs and the heat map."""
    p = parser(__doc__, DEFAULT_OUT, seeds=50, duration=DURATION)
    p.add_argument("--horizons", type=float, nargs="+", default=HORIZONS, help="horizons T (s)")
    p.add_argument("--sampling-times", type=float, nargs="+", default=SAMPLING_TIMES, help="ts (s)")
    p.add_argument("--policies", nargs="+", choices=list(POLICIES), default=list(POLICIES))
    p.add_argument("--estimator", choices=list(ESTIMATORS), default="none",
                   help="feed every policy nmpc-robust's estimator (robust), its settings in the UKF or the "
                        "moving-horizon estimator (robust-ukf, robust-mhe), or the env's velocities (none)")
    p.add_argument("--model", choices=["nominal", "known"], default="nominal",
                   help="the controllers' model: the paper's parameters (nominal) or the plant's (known)")
    args = p.parse_args(argv)
    cells = make_cells(args.policies, args.horizons, args.sampling_times, args.estimator, args.model)
    results = run_cells(
        cells, range(args.seeds), args.duration, args.out / "cache" / "robustness", "robustness"
    )
    stem = "robustness" + ("" if args.estimator == "none" else f"_{args.estimator}") + (
        "" if args.model == "nominal" else f"_{args.model}"
    )
    figure_path = args.out / f"{stem}_capture.png"
    write_sweep(results, META, tables(results), args.out / stem, plot_capture, figure_path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
