"""The NMPC experiments (Section 5.2): sweeps of seeded NMPC episodes, cached per configuration.

The scripts ``nmpc_figures``, ``nmpc_robustness`` and ``nmpc_horizon`` build on this
module, on the plants of :mod:`experiments.plants` and the episode metrics of
:mod:`experiments.episodes`. A sweep runs every :class:`Cell` (a policy, an env and
their settings) over the same seeds; each cell's per-episode metrics are cached in a
file of their own (:func:`experiments.common.cached`), so an interrupted sweep
resumes with the cells it has not done.
"""

from __future__ import annotations

import dataclasses
import pathlib
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from experiments.common import Job, mean_or_none, run_jobs, write_csv, write_text
from experiments.episodes import (
    EPISODE_COLUMNS,
    FALL_ANGLE,
    SWING_HYSTERESIS,
    episode_summary,
    run_policy,
)
from rip_gym.evaluation.evaluate import TOLERANCE

__all__ = [
    "ALONE",
    "CACHE_VERSION",
    "DEFAULT_OUT",
    "STAT_COLUMNS",
    "Cell",
    "cell_episodes",
    "cell_stats",
    "nmpc_policy_kwargs",
    "run_cells",
    "write_sweep",
]

#: Default output folder of the NMPC experiments.
DEFAULT_OUT = pathlib.Path("results/nmpc")
#: Bump when :func:`~experiments.episodes.episode_summary` changes, so that cached
#: cells are recomputed. The cache is keyed on the settings, not on the code: after
#: changing a controller, delete ``<out>/cache`` (or bump this).
#: 2: "nmpc-alone" is fed the observer's estimate near the top (issue 10); 3: the episodes'
#: top speed and estimate's errors (issue 19); 4: the estimator's restarts (issue 19).
CACHE_VERSION = 4
#: The registry's NMPC-alone policies: as the paper ran it (the linear observer's estimate
#: near the top), and fed the env's velocity estimates everywhere.
ALONE = ("nmpc-alone", "nmpc-alone-washout")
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


def nmpc_policy_kwargs(policy: str, **nmpc: Any) -> dict[str, Any]:
    """Keyword arguments of the registry's `policy` that give its NMPC the keywords `nmpc`.

    ``"nmpc-alone"`` (fed the observer's estimate near the top) and ``"nmpc-alone-washout"``
    take them directly, ``"nmpc"`` (NMPC + balancer) as ``swing_up``.
    """
    if policy == "nmpc":
        return {"swing_up": nmpc} if nmpc else {}
    if policy in ALONE:
        return dict(nmpc)
    raise ValueError(f"policy must be one of {['nmpc', *ALONE]}, got {policy!r}")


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
        Env keywords (:func:`rip_gym.envs.make.make_env`) and the policy's.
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


def cell_episodes(cell: Cell, seeds: Sequence[int], duration: float) -> list[dict[str, Any]]:
    """The :func:`~experiments.episodes.episode_summary` rows of `cell`'s episodes, one a seed."""
    results = run_policy(cell.policy, cell.env_kwargs, seeds, duration, cell.policy_kwargs)
    return [episode_summary(r) for r in results]


def run_cells(
    cells: Sequence[Cell], seeds: Sequence[int], duration: float, cache: pathlib.Path, desc: str
) -> list[dict[str, Any]]:
    """Run every cell over `seeds` (cached per cell in `cache`), with a progress bar over episodes.

    Returns
    -------
    list of dict
        Per cell: its ``meta``, :func:`cell_stats` (``n`` the episode count) and ``"episodes"`` (the
        :func:`~experiments.episodes.episode_summary` rows), in the order of `cells`.
    """

    jobs = [
        Job(cache / f"{c.name}.json", _cell_config(c, seeds, duration),
            lambda _, c=c: cell_episodes(c, seeds, duration), len(seeds))  # fmt: skip
        for c in cells
    ]
    return [
        {**cell.meta, **cell_stats(episodes), "episodes": episodes}
        for cell, episodes in zip(cells, run_jobs(jobs, desc, "episode"))
    ]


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


def write_sweep(
    results: Sequence[Mapping[str, Any]],
    meta: Sequence[str],
    text: str,
    stem: pathlib.Path,
    plot: Callable[[Sequence[Mapping[str, Any]], pathlib.Path], pathlib.Path],
    figure: pathlib.Path,
) -> None:
    """Print the sweep's tables `text` and write its files, printing their paths.

    ``<stem>.md`` (`text`), ``<stem>.csv`` (one row per cell: `meta` and
    :data:`STAT_COLUMNS`), ``<stem>_episodes.csv`` (one row per episode: `meta` and
    :data:`~experiments.episodes.EPISODE_COLUMNS`) and `figure`, drawn by ``plot(results, figure)``.
    """
    print(text)
    episodes = ({**{k: r[k] for k in meta}, **e} for r in results for e in r["episodes"])
    paths = [
        write_text(text, stem.with_suffix(".md")),
        write_csv(results, [*meta, *STAT_COLUMNS], stem.with_suffix(".csv")),
        write_csv(episodes, [*meta, *EPISODE_COLUMNS], stem.with_name(stem.name + "_episodes.csv")),
        plot(results, figure),
    ]
    for path in paths:
        print(f"wrote {path}")
