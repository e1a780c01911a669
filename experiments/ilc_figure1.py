"""Figure 1 of Jung & Wen (Section 5.1): the plant's response after the third learning iteration.

Run: ``python -m experiments.ilc_figure1 [--out DIR] [--seed S] [--plant NAME]``
(default ``results/ilc/``, seed 0, the experiment plant of :mod:`experiments.ilc_common`).

Learns with the default :class:`ilc.ILCSettings` and :class:`ilc.LearningOptions` for
iterations 0 … 3 (not stopping at an earlier capture), then replays each trial (same
input, same reset seed, so the same run) for the figures. Writes, in the output folder:

- ``learned.json``: the learning run (:mod:`ilc.runfile`'s run file; resumable, and
  the feedforward that :func:`ilc.policy.make_ilc_policy` plays by default);
- ``fig01_ilc_iteration3.png``: states and input over 5 s of the trial after the third
  iteration, in the paper's layout (true states; the balancer takes over after the
  1.5 s playback);
- ``fig01_model_vs_plant.png``: the model's response to the same input over the
  horizon (``"simulation"``) under the plant's first 2 s;
- ``fig01_iterations.png``: pendulum angle and input of iterations 0 … 3;
- ``fig01_trials.csv``: every sample of the four trials (t, θ1, θ2, θ̇1, θ̇2, u);
- ``fig01.md`` (also printed): per iteration the measured end-point error, capture,
  swings before the swing-up, and the largest input.
"""

from __future__ import annotations

import pathlib
from collections.abc import Sequence

import numpy as np

from experiments.common import figure, fmt, markdown_table, parser, save_figure, write_csv, write_text
from experiments.episodes import TRAJECTORY_COLUMNS, episode_summary, trajectory, trajectory_rows
from experiments.ilc_common import DEFAULT_OUT, PLANTS, plant_env
from ilc import ILCSettings, LearningOptions, LearningRun, learn
from ilc.openloop import model_trajectory
from ilc.trials import TrialRecord, run_trial, trial_env
from rip_gym.plotting import plot_trajectory
from rip_gym.policies.balancer import LQRBalancer

#: The paper's figure: the trial after this many learning iterations.
ITERATION = 3


def replay(run: LearningRun) -> list[TrialRecord]:
    """Run the trials of `run` again (same coefficients and reset seeds: the same runs)."""
    env = trial_env(run.settings, run.options, run.env_kwargs)
    try:
        balancer = LQRBalancer(env, params=run.settings.params)
        return [
            run_trial(
                env,
                t.coefficients,
                run.settings,
                t.seed,
                balancer,
                t.index,
                t.step,
                t.base,
                run.options.rates,
            )
            for t in run.trials
        ]
    finally:
        env.close()


def plot_iterations(records: Sequence[TrialRecord], path: pathlib.Path, t_max: float = 2.5) -> None:
    fig, axes = figure(2, 1, size=(7.0, 5.5))
    top, bottom = axes[:, 0]
    for r in records:
        t, x, u = trajectory(r.episode, t_max)
        label = f"iteration {r.trial.index}" + (" (captured)" if r.trial.captured else "")
        top.plot(t, np.degrees(x[:, 1]), label=label)
        bottom.plot(t, u, label=label)
    for level in (-90.0, 90.0):
        top.axhline(level, color="0.5", linestyle="--", linewidth=0.8)
    top.set(ylabel="x2 (deg)", title="pendulum angle and input by learning iteration")
    bottom.set(xlabel="time (sec)", ylabel="u (N-m)")
    for ax in (top, bottom):
        ax.grid(True, linewidth=0.4, alpha=0.5)
    top.legend(fontsize="small")
    save_figure(fig, path)


def iteration_table(records: Sequence[TrialRecord]) -> str:
    rows = []
    for r in records:
        s = episode_summary(r.episode)
        e = r.trial.end_error
        rows.append(
            [
                r.trial.index,
                fmt(r.trial.error_norm, ".3f"),
                fmt(e[1], ".3f"),
                fmt(e[2], ".2f"),
                fmt(e[3], ".2f"),
                r.trial.captured,
                fmt(r.trial.capture_time, ".3f"),
                s["swings"],
                fmt(r.trial.max_abs_torque, ".3f"),
            ]
        )
    headers = [
        "iteration",
        "‖D e‖",
        "e θ2 (rad)",
        "e θ̇1 (rad/s)",
        "e θ̇2 (rad/s)",
        "captured",
        "take-over (s)",
        "swings",
        "max \\|u\\| (N·m)",
    ]
    return markdown_table(headers, rows)


def main(argv: Sequence[str] | None = None) -> None:
    p = parser(__doc__, DEFAULT_OUT)
    p.add_argument("--seed", type=int, default=0, help="seed of the learning run (default 0)")
    p.add_argument("--plant", default="experiment", choices=list(PLANTS), help="plant (default experiment)")
    args = p.parse_args(argv)
    out: pathlib.Path = args.out
    settings = ILCSettings()
    options = LearningOptions(max_trials=ITERATION + 1, stop_on_capture=False)
    plant, path = plant_env(args.plant), out / "learned.json"
    try:
        run = learn(settings, options, plant, args.seed, path, progress=True)
    except ValueError:  # a run file of other settings: learn afresh
        run = learn(settings, options, plant, args.seed, path, resume=False, progress=True)
    records = replay(run)
    final = records[ITERATION]
    t, x, u = trajectory(final.episode)
    title = f"ILC on the {args.plant} plant after {ITERATION} learning iterations (seed {args.seed})"
    plot_trajectory(t, x, u, out / "fig01_ilc_iteration3.png", title)
    t_model = np.arange(settings.steps + 1) * settings.dt
    model = model_trajectory(final.trial.coefficients, settings, final.trial.start)
    u_model = np.append(settings.psi() @ final.trial.coefficients, 0.0)
    plot_trajectory(
        t_model,
        model,
        u_model,
        out / "fig01_model_vs_plant.png",
        f"Learned input after {ITERATION} iterations: model (simulation) and plant",
        overlays=[(f"{args.plant} plant", *trajectory(final.episode, 2.0))],
    )
    plot_iterations(records, out / "fig01_iterations.png")
    rows = (row for r in records for row in trajectory_rows(f"iteration {r.trial.index}", r.episode))
    write_csv(rows, TRAJECTORY_COLUMNS, out / "fig01_trials.csv")
    text = f"# {title}\n\n{iteration_table(records)}\n"
    write_text(text, out / "fig01.md")
    print(text)


if __name__ == "__main__":
    main()
