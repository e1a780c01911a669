"""What every experiment script shares: its command line, tables and files, the sweep cache, figures.

Command line
    :func:`parser`: ``--out`` and, where a script has them, ``--seeds`` and ``--duration``.
Tables and files
    :func:`write_text`, :func:`write_csv` (atomic), :func:`markdown_table`, :func:`fmt`,
    :func:`count_text` ("k/n"), :func:`mean_or_none`.
Sweep cache
    :func:`cached` keeps a result in a JSON file together with the settings it was
    computed for, and recomputes it for other settings; :func:`run_jobs` runs the
    pieces (:class:`Job`) of a sweep through it with one progress bar, so an
    interrupted sweep resumes where it stopped. The cache is keyed on the settings,
    not on the code: after changing a controller, delete the cache folder.
Figures
    :func:`figure` (a Figure on its own Agg canvas), :func:`save_figure` (atomic PNG).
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

import numpy as np
from tqdm import tqdm

from rip_gym.evaluation.evaluate import save_json
from rip_gym.files import atomic_open

__all__ = [
    "Job",
    "cached",
    "count_text",
    "figure",
    "fmt",
    "markdown_table",
    "mean_or_none",
    "parser",
    "run_jobs",
    "save_figure",
    "write_csv",
    "write_text",
]


# --- command line ---------------------------------------------------------------------


def parser(
    description: str | None, out: pathlib.Path, seeds: int | None = None, duration: float | None = None
) -> argparse.ArgumentParser:
    """The command line of a script: ``--out``, and ``--seeds`` and ``--duration`` if given defaults.

    Parameters
    ----------
    description : str or None
        The script's docstring; its first line describes the command.
    out : path
        Default output folder.
    seeds : int or None
        Default number of seeds 0 … N−1 per configuration; None: no ``--seeds``.
    duration : float or None
        Default episode length (s); None: no ``--duration``.
    """
    p = argparse.ArgumentParser(description=(description or "").strip().splitlines()[0])
    p.add_argument("--out", type=pathlib.Path, default=out, help=f"output folder (default {out})")
    if seeds is not None:
        help_seeds = f"runs per configuration, seeds 0 … N−1 (default {seeds})"
        p.add_argument("--seeds", type=int, default=seeds, help=help_seeds)
    if duration is not None:
        p.add_argument(
            "--duration", type=float, default=duration, help=f"episode length in s (default {duration})"
        )
    return p


# --- tables and files -----------------------------------------------------------------


def fmt(value: Any, spec: str = ".2f") -> str | None:
    """`value` formatted with `spec`; None stays None (a "–" in :func:`markdown_table`)."""
    return None if value is None else format(value, spec)


def count_text(rate: float, n: int) -> str:
    """A rate over n runs as ``"k/n"``, for the tables."""
    return f"{round(rate * n)}/{n}"


def mean_or_none(values: Iterable[float | None]) -> float | None:
    """Mean of the values that are not None; None if there are none."""
    kept = [float(v) for v in values if v is not None]
    return float(np.mean(kept)) if kept else None


def markdown_table(headers: Sequence[str], rows: Iterable[Sequence[Any]]) -> str:
    """A GitHub Markdown table; cells are ``str``-ed, None as "–"."""
    lines = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
    for row in rows:
        lines.append("| " + " | ".join("–" if c is None else str(c) for c in row) + " |")
    return "\n".join(lines)


def write_text(text: str, path: str | os.PathLike[str]) -> pathlib.Path:
    """Write UTF-8 text atomically (``rip_gym.files.atomic_open``)."""
    with atomic_open(path) as f:
        f.write(text.encode("utf-8"))
    return pathlib.Path(path)


def _csv_cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, (float, np.floating)):
        return "" if math.isnan(value) else f"{value:.6g}"
    return str(value)


def write_csv(
    rows: Iterable[Mapping[str, Any]], columns: Sequence[str], path: str | os.PathLike[str]
) -> pathlib.Path:
    """Write rows (mappings; missing keys and None empty) as CSV with `columns`, atomically."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(columns)
    for row in rows:
        writer.writerow([_csv_cell(row.get(c)) for c in columns])
    return write_text(buffer.getvalue(), path)


# --- the sweep cache ------------------------------------------------------------------


def _normalized(data: Any) -> Any:
    return json.loads(json.dumps(data, default=repr))


def cached(path: str | os.PathLike[str], config: Mapping[str, Any], compute: Callable[[], Any]) -> Any:
    """The result stored at `path` for `config`, or ``compute()`` stored there atomically.

    A file written for another `config` (other seeds, plant or controller settings) is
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


@dataclasses.dataclass(frozen=True)
class Job:
    """One cached piece of a sweep.

    Attributes
    ----------
    path : path
        Its cache file.
    config : mapping
        The settings its result depends on (see :func:`cached`).
    compute : callable
        ``compute(bar) -> JSON-able result``; it may advance the progress bar `bar`.
    size : int
        The units of progress it stands for (e.g. episodes, trials).
    """

    path: pathlib.Path
    config: Mapping[str, Any]
    compute: Callable[[tqdm], Any]
    size: int


def run_jobs(jobs: Sequence[Job], desc: str, unit: str) -> list[Any]:
    """The results of `jobs`, in order, each from its cache or computed; one progress bar.

    The bar counts the jobs' sizes; a job read from its cache, or one that stopped
    short of its size (e.g. a learning run at its first capture), counts in full.
    """
    results = []
    with tqdm(total=sum(job.size for job in jobs), desc=desc, unit=unit) as bar:
        for job in jobs:
            before = bar.n
            results.append(cached(job.path, job.config, lambda job=job: job.compute(bar)))
            bar.update(before + job.size - bar.n)
    return results


# --- figures --------------------------------------------------------------------------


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
