"""Figures 2-10 of Jung & Wen, Section 5.2: the NMPC swing-up, simulated and "experimental".

Run: ``python -m experiments.nmpc_figures [--out DIR]`` (default ``results/nmpc/``).
Plants as in :mod:`experiments.plants`; NMPC with the paper's settings
(T = 0.4 s, ts = 5 ms, M = 80, γ = 0.45, umax = 0.1 N·m, saturation ±0.45 N·m).

Writes, in the output folder:

- ``fig02_simulation.png``: NMPC alone on the analytical model, ideal sensing, 5 s
  (policy ``"nmpc-alone-washout"``: fed the measured state, here the exact one);
- ``fig03..06_experiment_seed*.png``: NMPC alone on the experiment plant, four seeds,
  as the paper ran it (policy ``"nmpc-alone"``: washout velocities, the linear
  observer's estimate near the top);
- ``fig07_states_overlay.png``: those four runs over the simulation, first 2 s (the
  paper's Figure 7 shows the states; the input panel comes with the layout);
- ``fig08_inputs_overlay.png``: their inputs over the simulation's, one panel a run;
- ``fig09/10_balancer_seed*.png``: NMPC + observer-based linear balancer (policy
  ``"nmpc"``) on the experiment plant over the same controller on the model;
- ``nmpc_balancer_seed*.gif``: the animation of the first balancer run, real time;
- ``nmpc_runs.csv`` and ``.md``: per run, swing-up, swings, falls, recovery, capture;
- ``nmpc_trajectories.csv``: every run's samples (t, θ1, θ2, θ̇1, θ̇2, u).
"""

from __future__ import annotations

import dataclasses
import pathlib
from collections.abc import Sequence
from typing import Any

from tqdm import tqdm

import rip_gym
from experiments.common import figure, markdown_table, parser, save_figure, write_csv, write_text
from experiments.episodes import (
    DURATION,
    EPISODE_COLUMNS,
    TRAJECTORY_COLUMNS,
    episode_summary,
    run_policy,
    trajectory,
    trajectory_rows,
)
from experiments.nmpc_common import DEFAULT_OUT
from experiments.plants import experiment_env, experiment_params, simulation_env
from rip_gym.envs.render import Renderer, save_gif
from rip_gym.evaluation.episodes import EpisodeResult
from rip_gym.plotting import plot_trajectory

OVERLAY_TIME = 2.0  # s, Figures 7-8
RUN_COLUMNS = ("figure", "label", "policy", "plant", *EPISODE_COLUMNS, "behaviour")


@dataclasses.dataclass(frozen=True)
class Job:
    """One episode: its figure, label, registered policy, plant ("simulation" or "experiment"), seed."""

    figure: str
    label: str
    policy: str
    plant: str
    seed: int


def make_jobs(seed: int, runs: int, balancer_runs: int) -> list[Job]:
    """The episodes of the figures: the two simulations, `runs` NMPC-alone and `balancer_runs` NMPC + balancer runs."""
    jobs = [
        Job("fig02", "simulation", "nmpc-alone-washout", "simulation", seed),
        Job("sim-balancer", "simulation", "nmpc", "simulation", seed),
    ]
    jobs += [
        Job(f"fig{3 + i:02d}", f"run {i + 1} (seed {seed + i})", "nmpc-alone", "experiment", seed + i)
        for i in range(runs)
    ]
    jobs += [
        Job(f"fig{9 + i:02d}", f"experiment (seed {seed + i})", "nmpc", "experiment", seed + i)
        for i in range(balancer_runs)
    ]
    return jobs


def run_all(jobs: Sequence[Job], duration: float) -> dict[str, EpisodeResult]:
    """Run the jobs with a progress bar; results by figure name."""
    plants = {"simulation": simulation_env(), "experiment": experiment_env()}
    return {
        job.figure: run_policy(job.policy, plants[job.plant], [job.seed], duration)[0]
        for job in tqdm(jobs, desc="NMPC figures", unit="run")
    }


def behaviour(s: dict[str, Any]) -> str:
    """One line on what the pendulum did, from :func:`~experiments.episodes.episode_summary`."""
    if not s["swung_up"]:
        return "never swung up"
    text = f"swung up at {s['first_swing_up_time']:.2f} s after {s['swings']} swing{'' if s['swings'] == 1 else 's'}"
    if s["falls"]:
        text += f"; fell {s['falls']}x (first at {s['first_fall_time']:.2f} s)"
        text += (
            f", swung up again {s['recovery_time']:.2f} s later" if s["recovered"] else ", not swung up again"
        )
    return text + (f"; held from {s['capture_time']:.2f} s" if s["held"] else "; not held at the end")


def _plot_inputs(
    sim: EpisodeResult, runs: Sequence[tuple[str, EpisodeResult]], path: pathlib.Path
) -> pathlib.Path:
    """Figure 8: each run's input over the simulation's, first 2 s, one panel a run."""
    fig, axes = figure(len(runs), 1, size=(7.0, 1.8 * len(runs) + 0.8))
    t_s, _, u_s = trajectory(sim, OVERLAY_TIME)
    for ax, (label, result) in zip(axes[:, 0], runs):
        t, _, u = trajectory(result, OVERLAY_TIME)
        ax.step(t, u, where="post", color="tab:red", linewidth=0.9, label=label)
        ax.step(t_s, u_s, where="post", color="k", linewidth=1.1, label="simulation")
        ax.set_ylabel("u (N-m)")
        ax.set_ylim(-0.5, 0.5)
        ax.grid(True, linewidth=0.4, alpha=0.5)
        ax.legend(loc="upper right", fontsize="small")
    axes[-1, 0].set_xlabel("time (sec)")
    fig.suptitle("Fig. 8: NMPC input, experiment runs vs simulation, first 2 s")
    return save_figure(fig, path)


def _gif(result: EpisodeResult, path: pathlib.Path, fps: float) -> pathlib.Path:
    """The motion of an episode, real time at `fps` frames a second."""
    p = rip_gym.get_params(experiment_params())
    renderer = Renderer(p.l1, p.l2, torque_limit=0.45, width=400, height=400)
    try:
        every = max(1, round(1.0 / (fps * result.dt)))
        t, x, u = trajectory(result)
        frames = [renderer.frame(x[k, 0], x[k, 1], u[k], time=t[k]) for k in range(0, len(t), every)]
    finally:
        renderer.close()
    return save_gif(frames, path, fps=1.0 / (every * result.dt))


def _plot_alone(
    sim: EpisodeResult, alone: Sequence[tuple[Job, EpisodeResult]], out: pathlib.Path
) -> list[pathlib.Path]:
    """Figures 2-8: the simulation, the NMPC-alone experiment runs and the overlays."""
    title = "Fig. 2: NMPC, simulation (analytical model, ideal sensing)"
    paths = [plot_trajectory(*trajectory(sim), out / "fig02_simulation.png", title=title)]
    for j, r in alone:
        title = f"Fig. {int(j.figure[3:])}: NMPC alone, experiment plant, {j.label}"
        paths.append(
            plot_trajectory(*trajectory(r), out / f"{j.figure}_experiment_seed{j.seed}.png", title=title)
        )
    overlays = [(j.label, *trajectory(r, OVERLAY_TIME)) for j, r in alone]
    title = "Fig. 7: experiment runs vs simulation, first 2 s"
    paths.append(
        plot_trajectory(*trajectory(sim, OVERLAY_TIME), out / "fig07_states_overlay.png", title, overlays)
    )
    paths.append(_plot_inputs(sim, [(j.label, r) for j, r in alone], out / "fig08_inputs_overlay.png"))
    return paths


def _plot_balanced(
    sim: EpisodeResult, balanced: Sequence[tuple[Job, EpisodeResult]], out: pathlib.Path
) -> list[pathlib.Path]:
    """Figures 9-10: NMPC + balancer runs over the same controller on the model."""
    paths = []
    for j, r in balanced:
        title = f"Fig. {int(j.figure[3:])}: NMPC + linear balancer, {j.label} vs simulation"
        path = out / f"{j.figure}_balancer_seed{j.seed}.png"
        paths.append(plot_trajectory(*trajectory(sim), path, title, [(j.label, *trajectory(r))]))
    return paths


def plot_all(
    jobs: Sequence[Job], results: dict[str, EpisodeResult], out: pathlib.Path, gif_fps: float
) -> list[pathlib.Path]:
    """Draw Figures 2-10 and the animation of the first balancer run; returns the written paths."""
    runs = {(j.policy, j.plant): [] for j in jobs}
    for j in jobs:
        runs[j.policy, j.plant].append((j, results[j.figure]))
    (_, sim), (_, sim_balancer) = runs["nmpc-alone-washout", "simulation"][0], runs["nmpc", "simulation"][0]
    balanced = runs["nmpc", "experiment"]
    paths = _plot_alone(sim, runs["nmpc-alone", "experiment"], out) + _plot_balanced(
        sim_balancer, balanced, out
    )
    j, r = balanced[0]
    return [*paths, _gif(r, out / f"nmpc_balancer_seed{j.seed}.gif", gif_fps)]


def summarize(jobs: Sequence[Job], results: dict[str, EpisodeResult]) -> list[dict[str, Any]]:
    """One row per run: the job, :func:`episode_summary` and :func:`behaviour`."""
    rows = []
    for j in jobs:
        s = episode_summary(results[j.figure])
        rows.append({**dataclasses.asdict(j), **s, "behaviour": behaviour(s)})
    return rows


def main(argv: Sequence[str] | None = None) -> int:
    """Run the episodes, write the figures, the animation and the tables; print the summary."""
    p = parser(__doc__, DEFAULT_OUT, duration=DURATION)
    p.add_argument(
        "--seed", type=int, default=0, help="seed of the simulation and of the first run (default 0)"
    )
    p.add_argument(
        "--runs", type=int, choices=range(1, 5), default=4, help="NMPC-alone experiment runs (Fig. 3-6)"
    )
    p.add_argument(
        "--balancer-runs", type=int, choices=range(1, 3), default=2, help="NMPC + balancer runs (Fig. 9-10)"
    )
    p.add_argument("--gif-fps", type=float, default=50.0, help="animation frame rate (default 50)")
    args = p.parse_args(argv)
    jobs = make_jobs(args.seed, args.runs, args.balancer_runs)
    results = run_all(jobs, args.duration)
    rows = summarize(jobs, results)
    write_csv(rows, RUN_COLUMNS, args.out / "nmpc_runs.csv")
    write_csv(
        (row for j in jobs for row in trajectory_rows(j.figure, results[j.figure])),
        TRAJECTORY_COLUMNS,
        args.out / "nmpc_trajectories.csv",
    )
    shown = ("figure", "label", "policy", "plant", "behaviour")
    table = markdown_table(shown, [[r[c] for c in shown] for r in rows])
    write_text(table + "\n", args.out / "nmpc_runs.md")
    print(table)
    for path in plot_all(jobs, results, args.out, args.gif_fps):
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
