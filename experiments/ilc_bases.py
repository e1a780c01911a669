"""Laguerre against Fourier, and the sensitivity to N and a (Sections 2.1 and 5.1).

Run: ``python -m experiments.ilc_bases [--out DIR] [--seeds N] [--starts K]``
(default ``results/ilc/``, 10 seeds, 20 random starts).

For each basis configuration:

*On the model* (the open-loop solve of :func:`ilc.solve_open_loop`, default settings
otherwise): whether the solve from rest converges, its iterations, wall time, largest
input and final ‖D e‖; and of K further solves from random coefficients
(λ0 ~ N(0, 0.5²), seeded) how many converge, which shows whether the problem has
solutions the basis can reach at all, independently of the start.

*On the plant*: learning runs (default :class:`ilc.LearningOptions`, iterations
0 … 3) on every plant of :mod:`experiments.ilc_common` for seeds 0 … N−1, also when
the model solve did not converge (the learning then starts from the solver's last
iterate): the capture rate within ≤ 1 and ≤ 3 iterations and the mean iteration of the
first capture. *Replay*: the learned input of each of the first three runs on the
experiment plant (that of its first capture), played with
:class:`ilc.ILCHybridPolicy` in 30 fresh episodes (reset seeds 1000 … 1029, so new
start noise): the fraction captured and held, which tells whether a learned
feedforward can be reused.

Part A compares the bases: Laguerre N = 10, a = 0.9 (the paper's), N = 20 and N = 30
(the default) at a = 0.9, Fourier N = 10 and N = 20. Part B varies the Laguerre basis:
N ∈ {10, 15, 18, 20, 25, 30} × a ∈ {0.85, 0.9, 0.95}.

Writes ``bases.md`` (also printed), ``bases.csv``, ``bases_sensitivity.csv``,
``bases_inputs.png`` (the model solutions' inputs) and ``bases_sensitivity.png``
(capture rate within 3 iterations over N and a).
"""

from __future__ import annotations

import pathlib
from collections.abc import Sequence
from typing import Any

import numpy as np

from experiments.common import (
    count_text,
    figure,
    fmt,
    markdown_table,
    mean_or_none,
    parser,
    save_figure,
    write_csv,
    write_text,
)
from experiments.ilc_common import (
    DEFAULT_OUT,
    PLANTS,
    Cell,
    capture_rate,
    first_captures,
    plant_env,
    run_cells,
    slug,
)
from ilc import (
    Basis,
    FourierBasis,
    ILCHybridPolicy,
    ILCSettings,
    LaguerreBasis,
    LearningOptions,
    LearningRun,
    solve_open_loop,
)
from ilc.openloop import OpenLoopResult
from rip_gym.evaluation import evaluate as evaluation

#: Part A: label → basis.
BASES: dict[str, Basis] = {
    "Laguerre N=10, a=0.9 (paper)": LaguerreBasis(10, 0.9),
    "Laguerre N=20, a=0.9": LaguerreBasis(20, 0.9),
    "Laguerre N=30, a=0.9 (default)": LaguerreBasis(30, 0.9),
    "Fourier N=10": FourierBasis(10),
    "Fourier N=20": FourierBasis(20),
}
#: Part B: the Laguerre grid.
GRID_N = (10, 15, 18, 20, 25, 30)
GRID_A = (0.85, 0.9, 0.95)
#: Iterations 0 … ITERATIONS − 1 of each learning run.
ITERATIONS = 4


def model_stats(settings: ILCSettings, starts: int) -> tuple[dict[str, Any], OpenLoopResult]:
    """The solve from rest and the count of converged solves from `starts` random λ0."""
    rest = solve_open_loop(settings)
    rng = np.random.default_rng(0)
    n = settings.basis.n_functions
    converged = sum(
        solve_open_loop(settings, initial=rng.normal(0.0, 0.5, n)).converged for _ in range(starts)
    )
    stats = {
        "solve_converged": rest.converged,
        "solve_iterations": rest.iterations,
        "solve_ms": 1e3 * rest.elapsed,
        "solve_max_abs_u": float(np.max(np.abs(rest.inputs))),
        "solve_error_norm": float(rest.error_norms[-1]),
        "random_starts_converged": converged,
        "random_starts": starts,
    }
    return stats, rest


#: Runs whose learned input is replayed, and the episodes of each replay.
REPLAY_RUNS = 3
REPLAY_EPISODES = 30


def learning_stats(runs: Sequence[LearningRun]) -> dict[str, Any]:
    firsts = first_captures(runs)
    return {
        "runs": len(runs),
        "captured_within_1": capture_rate(runs, 1),
        "captured_within_3": capture_rate(runs, 3),
        "first_capture_mean": mean_or_none(firsts),
    }


def replay_rate(runs: Sequence[LearningRun]) -> float | None:
    """Fraction of fresh episodes captured by the learned inputs of the first captured runs."""
    captured = [r for r in runs[:REPLAY_RUNS] if r.captured_at is not None]
    if not captured:
        return None
    rates = []
    for run in captured:
        inputs = run.feedforward()
        env_kwargs = {**run.env_kwargs, "max_episode_steps": round(run.options.duration / run.settings.dt)}
        report = evaluation.evaluate(
            lambda env, u=inputs, p=run.settings.params: ILCHybridPolicy(env, u, params=p),
            env_kwargs=env_kwargs,
            episodes=REPLAY_EPISODES,
            seed=1000,
            progress=False,
        )
        rates.append(report["aggregate"]["swung_up_rate"])
    return float(np.mean(rates))


def cells_for(label: str, settings: ILCSettings) -> list[Cell]:
    options = LearningOptions(max_trials=ITERATIONS)
    return [
        Cell(f"bases/{slug(label)}/{slug(p)}", settings, options, plant_env(p), {"basis": label, "plant": p})
        for p in PLANTS
    ]


def evaluate_configs(
    configs: dict[str, ILCSettings], seeds: Sequence[int], starts: int, out: pathlib.Path, desc: str
) -> tuple[list[dict[str, Any]], dict[str, OpenLoopResult]]:
    """Model and plant statistics of each configuration, pooled over the plants."""
    rows, solutions = [], {}
    cells = {label: cells_for(label, s) for label, s in configs.items()}
    runs = run_cells([c for cs in cells.values() for c in cs], seeds, out, desc)
    per_label = iter(runs)
    for label, settings in configs.items():
        stats, solutions[label] = model_stats(settings, starts)
        per_plant = [next(per_label) for _ in cells[label]]
        pooled = [r for runs_of_plant in per_plant for r in runs_of_plant]
        replay = replay_rate(per_plant[list(PLANTS).index("experiment")])
        rows.append({"basis": label, **stats, **learning_stats(pooled), "replay_captured": replay})
    return rows, solutions


def bases_markdown(rows: Sequence[dict[str, Any]]) -> str:
    headers = [
        "basis",
        "solve",
        "iterations",
        "ms",
        "max \\|u\\|",
        "‖D e‖",
        "random starts",
        "capture ≤ 1",
        "capture ≤ 3",
        "mean first",
        "replay %",
    ]
    return markdown_table(headers, [_bases_row(r) for r in rows])


def _bases_row(r: dict[str, Any]) -> list[Any]:
    return [
        r["basis"],
        "converged" if r["solve_converged"] else "not converged",
        r["solve_iterations"],
        fmt(r["solve_ms"], ".1f"),
        fmt(r["solve_max_abs_u"], ".3f"),
        fmt(r["solve_error_norm"], ".1e"),
        f"{r['random_starts_converged']}/{r['random_starts']}",
        count_text(r["captured_within_1"], r["runs"]),
        count_text(r["captured_within_3"], r["runs"]),
        fmt(r["first_capture_mean"]),
        fmt(None if r["replay_captured"] is None else 100 * r["replay_captured"], ".0f"),
    ]


def plot_inputs(solutions: dict[str, OpenLoopResult], dt: float, path: pathlib.Path) -> None:
    fig, axes = figure(1, 1, size=(7.0, 3.5))
    ax = axes[0, 0]
    for label, sol in solutions.items():
        ax.plot(
            np.arange(len(sol.inputs)) * dt,
            sol.inputs,
            label=label + ("" if sol.converged else " (not converged)"),
        )
    ax.set(xlabel="time (sec)", ylabel="u (N-m)", title="open-loop swing-up on the model")
    ax.grid(True, linewidth=0.4, alpha=0.5)
    ax.legend(fontsize="small")
    save_figure(fig, path)


def plot_grid(rows: Sequence[dict[str, Any]], path: pathlib.Path) -> None:
    rate = np.array(
        [
            [next(r for r in rows if r["N"] == n and r["a"] == a)["captured_within_3"] for a in GRID_A]
            for n in GRID_N
        ]
    )
    fig, axes = figure(1, 1, size=(5.5, 4.5))
    ax = axes[0, 0]
    image = ax.imshow(rate, vmin=0.0, vmax=1.0, cmap="viridis", aspect="auto", origin="lower")
    for i, n in enumerate(GRID_N):
        for j, a in enumerate(GRID_A):
            r = next(r for r in rows if r["N"] == n and r["a"] == a)
            mark = "" if r["solve_converged"] else "\n(no solve)"
            ax.text(
                j,
                i,
                f"{rate[i, j]:.0%}{mark}",
                ha="center",
                va="center",
                color="w" if rate[i, j] < 0.6 else "k",
                fontsize="small",
            )
    ax.set_xticks(range(len(GRID_A)), [str(a) for a in GRID_A])
    ax.set_yticks(range(len(GRID_N)), [str(n) for n in GRID_N])
    ax.set(xlabel="Laguerre pole a", ylabel="N", title="captured within 3 iterations")
    fig.colorbar(image, ax=ax)
    save_figure(fig, path)


def main(argv: Sequence[str] | None = None) -> None:
    p = parser(__doc__, DEFAULT_OUT, seeds=10)
    p.add_argument("--starts", type=int, default=20, help="random starts of the model solve (default 20)")
    args = p.parse_args(argv)
    out: pathlib.Path = args.out
    seeds = list(range(args.seeds))
    base = ILCSettings()

    rows, solutions = evaluate_configs(
        {k: base.replace(basis=b) for k, b in BASES.items()}, seeds, args.starts, out, "bases"
    )
    write_csv(rows, list(rows[0]), out / "bases.csv")
    plot_inputs(solutions, base.dt, out / "bases_inputs.png")

    grid = {f"Laguerre N={n}, a={a}": base.replace(basis=LaguerreBasis(n, a)) for n in GRID_N for a in GRID_A}
    grid_rows, _ = evaluate_configs(grid, seeds, args.starts, out, "Laguerre N × a")
    for row, settings in zip(grid_rows, grid.values()):
        row["N"], row["a"] = settings.basis.n_functions, settings.basis.pole
    write_csv(grid_rows, ["N", "a", *list(grid_rows[0])[:-2]], out / "bases_sensitivity.csv")
    plot_grid(grid_rows, out / "bases_sensitivity.png")

    n_runs = len(seeds) * len(PLANTS)
    intro = (
        f"Model solve from rest and from {args.starts} random starts; learning on the {len(PLANTS)} plants × "
        f"{len(seeds)} seeds ({n_runs} runs, iterations 0 … {ITERATIONS - 1})."
    )
    parts = ["# ILC bases", intro, "## Laguerre against Fourier", bases_markdown(rows)]
    text = "\n\n".join([*parts, "## Laguerre: N and a", bases_markdown(grid_rows)])
    write_text(text + "\n", out / "bases.md")
    print(text)


if __name__ == "__main__":
    main()
