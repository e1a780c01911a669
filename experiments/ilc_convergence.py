"""Convergence of the learning on the plant (Section 5.1): end-point error and capture per iteration.

Run: ``python -m experiments.ilc_convergence [--out DIR] [--seeds N]`` (default
``results/ilc/``, 20 seeds).

For every plant of :mod:`experiments.ilc_common` (the experiment plant, nominal,
masses ±10 %, Coulomb ×2) and every seed, a learning run with the default
:class:`ilc.ILCSettings` and :class:`ilc.LearningOptions`, except that it does not
stop at the first capture but runs iterations 0 … 5 (trial i follows i updates), so
that the error after the capture shows too; the first capture is the same as with
stopping. Per plant: the capture rate within ≤ 0, 1, 2, 3 iterations, the mean
iteration of the first capture, and the median (and 90th percentile) of the measured
end-point error ‖D e‖ (rad; rates weighted by τ = 0.1 s) per iteration.

Then the variants of the update on the plant, each from the defaults, over the same
plants and the first ``max(10, N/2)`` seeds, stopping at the first capture: without
the input-step cap, without the backtracking across trials, with the env's Euler
rates instead of central differences, and with none of the three (the paper's update
as printed: a full Newton step from the Euler-rate measurement every trial); with the
default basis and with Laguerre N = 20, a = 0.9, whose open-loop solution lies where
the plant's response to the input is far more nonlinear.

Writes ``convergence.md`` (also printed), ``convergence.csv`` (per plant),
``convergence_trials.csv`` (per trial), ``convergence_variants.csv`` and
``convergence.png`` (median error and capture rate against the iteration).
"""

from __future__ import annotations

import dataclasses
import pathlib
from collections.abc import Sequence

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
    TRIAL_COLUMNS,
    Cell,
    capture_rate,
    error_table,
    first_captures,
    plant_env,
    run_cells,
    slug,
    trial_rows,
)
from ilc import Basis, ILCSettings, LaguerreBasis, LearningOptions, LearningRun
from ilc.openloop import DEFAULT_BASIS

#: Iterations 0 … ITERATIONS − 1 of the convergence runs.
ITERATIONS = 6
#: Capture within this many iterations is the target (the paper: three).
TARGET = 3
#: The variants of the update: name → changes of LearningOptions.
VARIANTS: dict[str, dict[str, object]] = {
    "default": {},
    "no input-step cap": {"max_input_step": None},
    "no backtracking": {"backtrack": False},
    "Euler rates": {"rates": "measured"},
    "paper's update (none of the three)": {"max_input_step": None, "backtrack": False, "rates": "measured"},
}
#: Bases of the variants: the default, and one with which the safeguards matter.
VARIANT_BASES: dict[str, Basis] = {
    "default basis": DEFAULT_BASIS,
    "Laguerre N=20, a=0.9": LaguerreBasis(20, 0.9),
}


def convergence_cells(settings: ILCSettings) -> list[Cell]:
    """One cell per plant, learning ITERATIONS trials without stopping at a capture."""
    options = LearningOptions(max_trials=ITERATIONS, stop_on_capture=False)
    return [Cell(f"convergence/{slug(p)}", settings, options, plant_env(p), {"plant": p}) for p in PLANTS]


def variant_cells(settings: ILCSettings) -> list[Cell]:
    """One cell per basis, variant and plant, stopping at the first capture (iterations 0 … TARGET)."""
    cells = []
    for label, basis in VARIANT_BASES.items():
        for name, changes in VARIANTS.items():
            options = dataclasses.replace(LearningOptions(max_trials=TARGET + 1), **changes)
            for p in PLANTS:
                meta = {"basis": label, "variant": name, "plant": p}
                folder = f"variants/{slug(label)}/{slug(name)}/{slug(p)}"
                cells.append(Cell(folder, settings.replace(basis=basis), options, plant_env(p), meta))
    return cells


def plant_summary(plant: str, runs: Sequence[LearningRun], iterations: int = ITERATIONS) -> dict[str, object]:
    """Capture rates by iteration, mean first capture and error quantiles of iterations 0 … `iterations` − 1.

    The quantiles are over the runs that reached the iteration (all, when runs do not
    stop at a capture).
    """
    errors = error_table(runs, iterations)
    row: dict[str, object] = {"plant": plant, "n": len(runs)}
    for k in range(TARGET + 1):
        row[f"captured_within_{k}"] = capture_rate(runs, k)
    row["first_capture_mean"] = mean_or_none(first_captures(runs))
    for k in range(iterations):
        column = errors[:, k][~np.isnan(errors[:, k])]
        row[f"error_median_{k}"] = float(np.median(column)) if column.size else None
        row[f"error_p90_{k}"] = float(np.percentile(column, 90)) if column.size else None
    return row


def convergence_markdown(rows: Sequence[dict[str, object]]) -> str:
    headers = [
        "plant",
        *[f"≤ {k}" for k in range(TARGET + 1)],
        "mean first",
        *[f"e{k}" for k in range(ITERATIONS)],
    ]
    body = [
        [
            r["plant"],
            *[count_text(r[f"captured_within_{k}"], r["n"]) for k in range(TARGET + 1)],
            fmt(r["first_capture_mean"]),
            *[f"{fmt(r[f'error_median_{k}'])} ({fmt(r[f'error_p90_{k}'])})" for k in range(ITERATIONS)],
        ]
        for r in rows
    ]
    return (
        "Capture within ≤ k learning iterations (runs), mean iteration of the first capture, and the "
        "median (90th percentile) of the measured end-point error ‖D e‖ at iteration k.\n\n"
        + markdown_table(headers, body)
    )


def variants_markdown(rows: Sequence[dict[str, object]]) -> str:
    plants = list(PLANTS)
    headers = ["basis", "update", *plants, "all", "mean first"]
    body = []
    for label in VARIANT_BASES:
        for name in VARIANTS:
            cells = [r for r in rows if r["variant"] == name and r["basis"] == label]
            n = sum(r["n"] for r in cells)
            hits = sum(round(r[f"captured_within_{TARGET}"] * r["n"]) for r in cells)
            per = {r["plant"]: count_text(r[f"captured_within_{TARGET}"], r["n"]) for r in cells}
            firsts = [r["first_capture_mean"] for r in cells]
            body.append([label, name, *[per[p] for p in plants], f"{hits}/{n}", fmt(mean_or_none(firsts))])
    return (
        f"Capture within ≤ {TARGET} iterations by variant of the update on the plant.\n\n"
        + markdown_table(headers, body)
    )


def plot(
    rows: Sequence[dict[str, object]], runs: Sequence[Sequence[LearningRun]], path: pathlib.Path
) -> None:
    fig, axes = figure(1, 2, size=(10.0, 4.0))
    left, right = axes[0]
    iterations = np.arange(ITERATIONS)
    for row, plant_runs in zip(rows, runs):
        left.semilogy(
            iterations, [row[f"error_median_{k}"] for k in iterations], marker="o", label=row["plant"]
        )
        rate = [capture_rate(plant_runs, k) for k in iterations]
        right.plot(iterations, rate, marker="o", label=row["plant"])
    left.set(xlabel="iteration", ylabel="median ‖D e‖ (rad)", title="measured end-point error")
    right.set(xlabel="iteration", ylabel="captured within ≤ k", ylim=(-0.05, 1.05), title="capture")
    right.axvline(TARGET, color="0.5", linestyle="--", linewidth=0.8)
    for ax in (left, right):
        ax.grid(True, linewidth=0.4, alpha=0.5)
        ax.set_xticks(iterations)
    right.legend(fontsize="small")
    save_figure(fig, path)


def main(argv: Sequence[str] | None = None) -> None:
    args = parser(__doc__, DEFAULT_OUT, seeds=20).parse_args(argv)
    out: pathlib.Path = args.out
    settings = ILCSettings()
    seeds = list(range(args.seeds))
    cells = convergence_cells(settings)
    runs = run_cells(cells, seeds, out, "ILC convergence")
    rows = [plant_summary(c.meta["plant"], r) for c, r in zip(cells, runs)]
    columns = list(rows[0])
    write_csv(rows, columns, out / "convergence.csv")
    write_csv(
        (row for c, r in zip(cells, runs) for row in trial_rows(r, c.meta)),
        ["plant", *TRIAL_COLUMNS],
        out / "convergence_trials.csv",
    )
    plot(rows, runs, out / "convergence.png")

    vcells = variant_cells(settings)
    vseeds = seeds[: max(10, len(seeds) // 2)]
    vruns = run_cells(vcells, vseeds, out, "ILC update variants")
    vrows = [{**c.meta, **plant_summary(c.meta["plant"], r, iterations=1)} for c, r in zip(vcells, vruns)]
    write_csv(vrows, ["basis", "variant", *list(vrows[0])[2:]], out / "convergence_variants.csv")

    text = "\n\n".join(
        ["# ILC convergence on the plant", convergence_markdown(rows), variants_markdown(vrows)]
    )
    write_text(text + "\n", out / "convergence.md")
    print(text)


if __name__ == "__main__":
    main()
