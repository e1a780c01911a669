"""Layer 6: one configuration trained with several seeds, on a local pool or on Ray, resumable.

Seed s trains into ``OUT/seed_s/`` exactly as ``rip-gym train --seed s --out
OUT/seed_s`` would ([`rip_gym.training.train.train`][]), so each seed has its model,
learning curve and checkpoint; a seed whose run is finished is not trained again, one
with a checkpoint resumes from it. The seeds' curves are aggregated into
``OUT/learning_curves.csv`` (mean, min and max across seeds at each evaluation) and
``OUT/learning_curves.png``.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import os
import pathlib
from collections.abc import Sequence
from typing import Any

from tqdm import tqdm

from rip_gym.files import atomic_open
from rip_gym.jobs import run_jobs
from rip_gym.training.curves import plot_seed_curves, read_learning_curve, seed_spread
from rip_gym.training.train import TrainConfig, train

__all__ = ["parse_seeds", "train_seeds"]


def parse_seeds(text: str) -> list[int]:
    """Seeds from ``"0-9"``, ``"0,3,5"`` or a mix (``"0-2,7"``), each ≥ 0, without repeats.

    Raises
    ------
    ValueError
        For anything else; the message shows the forms allowed.
    """
    seeds: list[int] = []
    for part in text.split(","):
        first, dash, last = part.strip().partition("-")
        if not (first.isdigit() and (not dash or last.isdigit())):
            raise ValueError(f"seeds {text!r}: allowed: A-B, A,B,C or a mix of them, with integers >= 0")
        seeds += range(int(first), int(last if dash else first) + 1)
    if not seeds or len(set(seeds)) != len(seeds):
        raise ValueError(f"seeds {text!r}: give at least one seed, each once")
    return seeds


def _train_seed(config: TrainConfig, out: pathlib.Path) -> dict[str, Any]:
    """Train one seed into `out`, or resume it, or read it back if finished."""
    final = out / "final_eval.json"
    if final.exists() and json.loads(final.read_text())["steps"] >= config.total_steps:
        report = json.loads(final.read_text())
        agg = report["aggregate"]
        return {"steps": report["steps"], "wall_time_s": report["wall_time_s"], "success_rate": agg["swung_up_rate"],
                "return_mean": agg["return_mean"], "model": str(out / "model.zip"),
                "curve": str(out / "learning_curve.csv")}  # fmt: skip
    return train(config, out, resume=(out / "checkpoint" / "state.json").exists())


def train_seeds(
    config: TrainConfig,
    seeds: Sequence[int],
    out: str | os.PathLike[str],
    workers: int = 2,
    backend: str = "local",
    address: str | None = None,
    progress: bool | None = None,
) -> list[dict[str, Any]]:
    """Train `config` once per seed, `workers` at a time ([`rip_gym.jobs.run_jobs`][]),
    with a progress bar over the seeds (None: only on a terminal).

    Returns
    -------
    list of dict
        The summary of each seed's run ([`rip_gym.training.train.train`][]), in the
        order of `seeds`, each with its ``"seed"``.
    """
    out = pathlib.Path(out)
    jobs = [(dataclasses.replace(config, seed=s, progress=False), out / f"seed_{s}") for s in seeds]
    summaries: dict[int, dict[str, Any]] = {}
    disable = None if progress is None else not progress
    with tqdm(total=len(jobs), desc=f"train {config.algo}", unit="seed", disable=disable) as bar:
        for k, summary in run_jobs(_train_seed, jobs, workers, backend, address):
            summaries[k] = {"seed": seeds[k], **summary}
            bar.update()
    curves = [out / f"seed_{s}" / "learning_curve.csv" for s in seeds]
    _write_spread(curves, out / "learning_curves.csv")
    plot_seed_curves(curves, out / "learning_curves.png", title=f"{config.algo.upper()}, seeds {list(seeds)}")
    return [summaries[k] for k in range(len(seeds))]


def _write_spread(csv_paths: Sequence[pathlib.Path], path: pathlib.Path) -> None:
    curves = [read_learning_curve(p) for p in csv_paths]
    spreads = {key: seed_spread(curves, key) for key in ("success_rate", "return_mean")}
    text = io.StringIO()
    writer = csv.writer(text, lineterminator="\n")
    writer.writerow(["steps", *(f"{key}_{stat}" for key in spreads for stat in ("mean", "min", "max"))])
    for j, steps in enumerate(spreads["success_rate"]["steps"]):
        writer.writerow([int(steps), *(f"{spreads[k][s][j]:.6g}" for k in spreads for s in ("mean", "min", "max"))])
    with atomic_open(path) as f:
        f.write(text.getvalue().encode("utf-8"))
