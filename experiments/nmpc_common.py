"""Shared pieces of the Section 5.2 (NMPC) experiments: plants, runs, metrics, files.

The scripts ``nmpc_figures``, ``nmpc_robustness`` and ``nmpc_horizon`` build on this
module; nothing here is specific to one of them.

Plants
------
*Simulation* (the paper's Figure 2): the controllers' own analytical model, i.e. the
``"default"`` parameter set with the Coulomb friction switched off (``Fc1 = Fc2 = 0``),
ideal encoders and exact velocities. The only differences left between plant and
NMPC model are the discretization (RK4 substeps against the NMPC's Euler map) and
the zero-order hold.

*Experiment* (Figures 3-10 and the tables): a stand-in for the paper's hardware,
the same in every run (as the paper's four runs used one rig), with

- Coulomb friction, which the controllers' model leaves out;
- a fixed parameter mismatch, :data:`EXPERIMENT_MISMATCH`: pendulum mass m2 + 5 %,
  arm viscous friction Fv1 × 1.5 and arm Coulomb friction Fc1 × 1.5 against the
  ``"default"`` set that the NMPC and the balancer use. The paper blames the fragile
  balancing on "modeling error ..., the relatively poor velocity estimation ... and
  poor estimate of the Coulomb friction" (Section 5.2); the mismatch stands for
  the first and the last, the sensing for the second;
- 1024-count encoders and washout velocity estimates (the env's defaults).

Runs differ only by their seed, which draws the env's initial state (hanging,
±0.05 rad and rad/s of uniform noise).

Episode metrics beyond :mod:`rip_gym.evaluation.evaluate` (all from the true state)
-------------------------------------------------------------------------
swing-up
    An entry into the upright band |wrap(θ2 − π/2)| < :data:`~rip_gym.evaluation.evaluate.TOLERANCE`
    (0.2 rad) while the pendulum counts as down.
fall
    The pendulum counts as up from a swing-up until |wrap(θ2 − π/2)| exceeds
    :data:`FALL_ANGLE` (π/2, below horizontal); that is a fall. The two thresholds are a
    hysteresis: wobbling near the top is neither a fall nor a new swing-up, while a
    pendulum spinning through the top counts one fall and one swing-up a turn.
recovered
    Fell at least once and was swung up again afterwards.
swings
    Half-swings before the first swing-up: reversals of the pendulum's direction,
    each counted once the pendulum has come back :data:`SWING_HYSTERESIS` (0.05 rad)
    from its last extreme, so the start's noise and the input's chatter add none.
held
    :func:`rip_gym.evaluation.evaluate.swing_up_time`: upright from some time to the episode's
    end, for at least 0.5 s; that time is the time to capture.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import io
import json
import math
import os
import pathlib
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from tqdm import tqdm

import rip_gym
from rip_gym.evaluation.evaluate import (
    TOLERANCE,
    EpisodeResult,
    max_abs_torque,
    run_episode,
    save_json,
    swing_up_time,
    upright_error,
)
from rip_gym.files import atomic_open
from rip_gym.policies.registry import make_policy

__all__ = [
    "CACHE_VERSION",
    "DEFAULT_OUT",
    "DURATION",
    "EPISODE_COLUMNS",
    "EXPERIMENT_MISMATCH",
    "FALL_ANGLE",
    "STAT_COLUMNS",
    "SWING_HYSTERESIS",
    "TRAJECTORY_COLUMNS",
    "Cell",
    "Phases",
    "base_parser",
    "cached",
    "cell_stats",
    "episode_summary",
    "experiment_env",
    "experiment_params",
    "figure",
    "fmt",
    "markdown_table",
    "mean_or_none",
    "nmpc_policy_kwargs",
    "phases",
    "rate",
    "run_cells",
    "run_policy",
    "save_figure",
    "simulation_env",
    "swings_before",
    "trajectory",
    "trajectory_rows",
    "write_csv",
    "write_sweep_csvs",
    "write_text",
]

#: Default output folder of the NMPC experiments.
DEFAULT_OUT = pathlib.Path("results/nmpc")
#: Episode length (s), the paper's 5 s figures.
DURATION = 5.0
#: Relative factors of the experiment plant's parameters against ``"default"``.
EXPERIMENT_MISMATCH: Mapping[str, float] = {"m2": 1.05, "Fv1": 1.5, "Fc1": 1.5}
#: Pendulum angle error (rad) beyond which an upright pendulum has fallen.
FALL_ANGLE = math.pi / 2
#: Return (rad) from an extreme that makes a direction reversal count as a swing.
SWING_HYSTERESIS = 0.05
#: Columns of :func:`trajectory_rows`.
TRAJECTORY_COLUMNS = ("run", "seed", "t", "theta1", "theta2", "dtheta1", "dtheta2", "u")
_OBS_MODE = "angles"


# --- plants and runs ------------------------------------------------------------------


def experiment_params() -> dict[str, float]:
    """The experiment plant's parameter overrides: ``"default"`` × :data:`EXPERIMENT_MISMATCH`."""
    nominal = rip_gym.get_params("default").as_dict()
    return {name: nominal[name] * factor for name, factor in EXPERIMENT_MISMATCH.items()}


def experiment_env(dt: float = 0.005, **overrides: Any) -> dict[str, Any]:
    """Env keywords of the experiment plant (see the module's docstring).

    Parameters
    ----------
    dt : float
        Control period (s).
    **overrides
        Further env keywords (e.g. ``velocity_estimator="exact"``), applied last.
    """
    return {
        "params": experiment_params(),
        "dt": dt,
        "encoder_counts": 1024,
        "velocity_estimator": "washout",
        "obs_mode": _OBS_MODE,
        **overrides,
    }


def simulation_env(dt: float = 0.005) -> dict[str, Any]:
    """Env keywords of the simulation: the controllers' model, ideal sensing."""
    return {
        "params": {"Fc1": 0.0, "Fc2": 0.0},
        "dt": dt,
        "encoder_counts": None,
        "velocity_estimator": "exact",
        "obs_mode": _OBS_MODE,
    }


def nmpc_policy_kwargs(policy: str, **nmpc: Any) -> dict[str, Any]:
    """Keyword arguments of the registry's `policy` that give its NMPC the keywords `nmpc`.

    ``"nmpc-alone"`` takes them directly, ``"nmpc"`` (NMPC + balancer) as ``swing_up``.
    """
    if policy == "nmpc":
        return {"swing_up": nmpc} if nmpc else {}
    if policy == "nmpc-alone":
        return dict(nmpc)
    raise ValueError(f"policy must be 'nmpc' or 'nmpc-alone', got {policy!r}")


def run_policy(
    policy: str,
    env_kwargs: Mapping[str, Any],
    seeds: Iterable[int],
    duration: float = DURATION,
    policy_kwargs: Mapping[str, Any] | None = None,
) -> list[EpisodeResult]:
    """Seeded episodes of a registered policy on one env.

    Parameters
    ----------
    policy : str
        A name of :func:`rip_gym.policies.registry.make_policy`.
    env_kwargs : mapping
        Keywords of ``gym.make`` (without ``max_episode_steps``).
    seeds : iterable of int
        One episode per seed, each reset with it.
    duration : float
        Episode length (s); ``round(duration / dt)`` steps.
    policy_kwargs : mapping or None
        Keywords of the policy's entry point.

    Returns
    -------
    list of EpisodeResult
        One per seed, in order.
    """
    steps = max(1, round(duration / env_kwargs.get("dt", 0.005)))
    env = gym.make(rip_gym.ENV_ID, max_episode_steps=steps, **env_kwargs)
    try:
        agent = make_policy(policy, env, **dict(policy_kwargs or {}))
        return [run_episode(env, agent, seed=int(s)) for s in seeds]
    finally:
        env.close()


def trajectory(
    result: EpisodeResult, t_max: float | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t, states, torque) of an episode, of equal length, for plotting.

    Torque k is held from ``times[k]``, so the last state (with no torque after it)
    is dropped. `t_max` (s) keeps only ``t <= t_max``.
    """
    n = len(result.torques)
    keep = n if t_max is None else int(np.searchsorted(result.times[:n], t_max + 1e-9))
    return result.times[:keep], result.states[:keep], result.torques[:keep]


# --- metrics --------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Phases:
    """Swing-ups and falls of an episode (see the module's docstring); sample indices."""

    swing_ups: tuple[int, ...]
    falls: tuple[int, ...]


def phases(errors: np.ndarray, tolerance: float = TOLERANCE, fall: float = FALL_ANGLE) -> Phases:
    """Swing-ups and falls from the pendulum's angle errors |wrap(θ2 − π/2)| (rad).

    >>> phases(np.array([3.0, 0.1, 0.5, 2.0, 0.1]))
    Phases(swing_ups=(1, 4), falls=(3,))
    """
    ups: list[int] = []
    downs: list[int] = []
    up = False
    for k, e in enumerate(np.asarray(errors, dtype=float)):
        if not up and e < tolerance:
            up = True
            ups.append(k)
        elif up and e > fall:
            up = False
            downs.append(k)
    return Phases(tuple(ups), tuple(downs))


def swings_before(theta2: np.ndarray, end: int | None = None, hysteresis: float = SWING_HYSTERESIS) -> int:
    """Direction reversals of the pendulum angle θ2 (rad, unwrapped) before sample `end`.

    A reversal counts once θ2 has come back `hysteresis` from its running extreme.

    >>> swings_before(np.array([0.0, 0.3, 0.1, -0.4, -0.38, 0.5]))
    2
    """
    x = np.asarray(theta2, dtype=float)[:end]
    count, direction, extreme = 0, 0, x[0] if x.size else 0.0
    for v in x[1:]:
        if direction == 0:  # not yet moved `hysteresis` from the start
            if abs(v - x[0]) >= hysteresis:
                direction, extreme = (1 if v > x[0] else -1), v
        elif (v - extreme) * direction > 0:
            extreme = v  # still moving the same way: a new extreme
        elif abs(v - extreme) >= hysteresis:
            count, direction, extreme = count + 1, -direction, v
    return count


def _time(result: EpisodeResult, index: int | None) -> float | None:
    return None if index is None else float(result.times[index])


def episode_summary(result: EpisodeResult) -> dict[str, Any]:
    """Per-episode metrics of the NMPC experiments, JSON-able (None where undefined).

    Keys: ``seed``, ``swung_up`` (reached the upright band), ``first_swing_up_time``,
    ``swings`` (before it; in the whole episode if never), ``swing_ups``, ``falls``, ``first_fall_time``,
    ``recovered``, ``recovery_time`` (first fall to the next swing-up),
    ``held`` and ``capture_time`` (:func:`rip_gym.evaluation.evaluate.swing_up_time`),
    ``max_abs_torque``.
    """
    p = phases(upright_error(result.states))
    first = p.swing_ups[0] if p.swing_ups else None
    first_fall = p.falls[0] if p.falls else None
    again = next((k for k in p.swing_ups if first_fall is not None and k > first_fall), None)
    capture = swing_up_time(result.times, result.states)
    return {
        "seed": result.seed,
        "swung_up": first is not None,
        "first_swing_up_time": _time(result, first),
        "swings": swings_before(result.states[:, 1], first),
        "swing_ups": len(p.swing_ups),
        "falls": len(p.falls),
        "first_fall_time": _time(result, first_fall),
        "recovered": again is not None,
        "recovery_time": None if again is None else float(result.times[again] - result.times[first_fall]),
        "held": capture is not None,
        "capture_time": capture,
        "max_abs_torque": max_abs_torque(result.torques),
    }


def mean_or_none(values: Iterable[float | None]) -> float | None:
    """Mean of the values that are not None; None if there are none."""
    kept = [float(v) for v in values if v is not None]
    return float(np.mean(kept)) if kept else None


# --- sweeps ---------------------------------------------------------------------------

#: Bump when :func:`episode_summary` changes, so that cached cells are recomputed. The
#: cache is keyed on the settings, not on the code: after changing a controller, delete
#: ``<out>/cache`` (or bump this).
CACHE_VERSION = 1
#: Episode columns of the sweeps' per-episode CSVs (after the cell's own columns).
EPISODE_COLUMNS = (
    "seed",
    "swung_up",
    "first_swing_up_time",
    "swings",
    "swing_ups",
    "falls",
    "first_fall_time",
    "recovered",
    "recovery_time",
    "held",
    "capture_time",
    "max_abs_torque",
)
#: Aggregate columns of :func:`cell_stats`.
STAT_COLUMNS = (
    "n",
    "swung_up_rate",
    "held_rate",
    "capture_time_mean",
    "first_swing_up_time_mean",
    "swings_mean",
    "swings_min",
    "swings_max",
    "falls_mean",
    "recovered_rate",
)


@dataclasses.dataclass(frozen=True)
class Cell:
    """One configuration of a sweep, run over the same seeds as the others.

    Attributes
    ----------
    name : str
        Stem of the cell's cache file.
    policy : str
        Registered policy name.
    env_kwargs, policy_kwargs : mapping
        Keywords of ``gym.make`` and of the policy.
    meta : mapping
        The cell's coordinates (e.g. T, dt), its first columns in tables and CSVs.
    """

    name: str
    policy: str
    env_kwargs: Mapping[str, Any]
    policy_kwargs: Mapping[str, Any]
    meta: Mapping[str, Any]


def cell_stats(episodes: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Aggregates (:data:`STAT_COLUMNS`) of :func:`episode_summary` rows.

    Times and swings are over the episodes where they are defined (captured, resp.
    swung up); rates over all.
    """
    n = len(episodes)
    swings = [e["swings"] for e in episodes if e["swung_up"]]
    return {
        "n": n,
        "swung_up_rate": sum(e["swung_up"] for e in episodes) / n,
        "held_rate": sum(e["held"] for e in episodes) / n,
        "capture_time_mean": mean_or_none(e["capture_time"] for e in episodes),
        "first_swing_up_time_mean": mean_or_none(e["first_swing_up_time"] for e in episodes),
        "swings_mean": mean_or_none(swings),
        "swings_min": min(swings, default=None),
        "swings_max": max(swings, default=None),
        "falls_mean": float(np.mean([e["falls"] for e in episodes])),
        "recovered_rate": sum(e["recovered"] for e in episodes) / n,
    }


def run_cells(
    cells: Sequence[Cell], seeds: Sequence[int], duration: float, cache: pathlib.Path, desc: str
) -> list[dict[str, Any]]:
    """Run every cell over `seeds` (cached per cell in `cache`), with a progress bar over episodes.

    Returns
    -------
    list of dict
        Per cell: its ``meta``, :func:`cell_stats` (``n`` the episode count) and ``"episodes"`` (the
        :func:`episode_summary` rows), in the order of `cells`.
    """
    out = []
    with tqdm(total=len(cells) * len(seeds), desc=desc, unit="episode") as bar:
        for cell in cells:

            def compute(c: Cell = cell) -> list[dict[str, Any]]:
                results = run_policy(c.policy, c.env_kwargs, seeds, duration, c.policy_kwargs)
                return [episode_summary(r) for r in results]

            episodes = cached(cache / f"{cell.name}.json", _cell_config(cell, seeds, duration), compute)
            bar.update(len(seeds))
            out.append({**cell.meta, **cell_stats(episodes), "episodes": episodes})
    return out


def _cell_config(cell: Cell, seeds: Sequence[int], duration: float) -> dict[str, Any]:
    """What a cell's cached result depends on (the code aside: see :data:`CACHE_VERSION`)."""
    return {
        "version": CACHE_VERSION,
        "policy": cell.policy,
        "env": cell.env_kwargs,
        "policy_kwargs": cell.policy_kwargs,
        "seeds": list(seeds),
        "duration": duration,
        "metrics": {"tolerance": TOLERANCE, "fall": FALL_ANGLE, "swing": SWING_HYSTERESIS},
    }


def write_sweep_csvs(
    results: Sequence[Mapping[str, Any]], meta: Sequence[str], stem: pathlib.Path
) -> list[pathlib.Path]:
    """``<stem>.csv`` (one row per cell: `meta` and :data:`STAT_COLUMNS`) and
    ``<stem>_episodes.csv`` (one row per episode: `meta` and :data:`EPISODE_COLUMNS`)."""
    episodes = ({**{k: r[k] for k in meta}, **e} for r in results for e in r["episodes"])
    return [
        write_csv(results, [*meta, *STAT_COLUMNS], stem.with_suffix(".csv")),
        write_csv(episodes, [*meta, *EPISODE_COLUMNS], stem.with_name(stem.name + "_episodes.csv")),
    ]


def fmt(value: Any, spec: str = ".2f") -> str | None:
    """`value` formatted with `spec`; None stays None (a "–" in :func:`markdown_table`)."""
    return None if value is None else format(value, spec)


def rate(stats: Mapping[str, Any], key: str) -> str:
    """A rate of :func:`cell_stats` as "k/n"."""
    return f"{round(stats[key] * stats['n'])}/{stats['n']}"


# --- files ----------------------------------------------------------------------------


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, (float, np.floating)):
        return "" if math.isnan(value) else f"{value:.6g}"
    return str(value)


def write_text(text: str, path: str | os.PathLike[str]) -> pathlib.Path:
    """Write UTF-8 text atomically (``rip_gym.files.atomic_open``)."""
    with atomic_open(path) as f:
        f.write(text.encode("utf-8"))
    return pathlib.Path(path)


def write_csv(
    rows: Iterable[Mapping[str, Any]], columns: Sequence[str], path: str | os.PathLike[str]
) -> pathlib.Path:
    """Write rows (mappings; missing keys and None empty) as CSV with `columns`, atomically."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(columns)
    for row in rows:
        writer.writerow([_cell(row.get(c)) for c in columns])
    return write_text(buffer.getvalue(), path)


def trajectory_rows(label: str, result: EpisodeResult) -> Iterable[dict[str, Any]]:
    """Rows (run, seed, t, theta1..dtheta2 in rad and rad/s, u in N·m) of one episode."""
    for t, x, u in zip(*trajectory(result)):
        yield {
            "run": label,
            "seed": result.seed,
            "t": t,
            "theta1": x[0],
            "theta2": x[1],
            "dtheta1": x[2],
            "dtheta2": x[3],
            "u": u,
        }


def markdown_table(headers: Sequence[str], rows: Iterable[Sequence[Any]]) -> str:
    """A GitHub Markdown table; cells are ``str``-ed, None as "–"."""
    lines = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
    for row in rows:
        lines.append("| " + " | ".join("–" if c is None else str(c) for c in row) + " |")
    return "\n".join(lines)


def _normalized(data: Any) -> Any:
    return json.loads(json.dumps(data, default=repr))


def cached(path: str | os.PathLike[str], config: Mapping[str, Any], compute: Callable[[], Any]) -> Any:
    """The result stored at `path` for `config`, or ``compute()`` stored there atomically.

    A file written for another `config` (other seeds, plant or policy settings) is
    recomputed and overwritten, so a resumed sweep never mixes settings.
    """
    path = pathlib.Path(path)
    config = _normalized(config)
    if path.exists():
        try:
            stored = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError):
            stored = {}
        if stored.get("config") == config:
            return stored["result"]
    result = compute()
    save_json({"config": config, "result": result}, path)
    return _normalized(result)


def figure(rows: int = 1, cols: int = 1, size: tuple[float, float] = (7.0, 4.0)) -> tuple[Any, Any]:
    """A matplotlib Figure on its own Agg canvas (no pyplot state) and its axes."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    return fig, fig.subplots(rows, cols, squeeze=False)


def save_figure(fig: Any, path: str | os.PathLike[str]) -> pathlib.Path:
    """Save a Figure as PNG, atomically."""
    with atomic_open(path) as f:
        fig.savefig(f, format="png")
    return pathlib.Path(path)


def base_parser(description: str | None) -> argparse.ArgumentParser:
    """Command line shared by the scripts: ``--out`` and ``--duration``."""
    parser = argparse.ArgumentParser(description=(description or "").strip().splitlines()[0])
    parser.add_argument(
        "--out", type=pathlib.Path, default=DEFAULT_OUT, help=f"output folder (default {DEFAULT_OUT})"
    )
    parser.add_argument(
        "--duration", type=float, default=DURATION, help=f"episode length in s (default {DURATION})"
    )
    return parser
