"""Per-episode records of the published experiments: the pages' aggregates read from them,
a sample of their episodes run again on every test run.

The experiments behind the pages' tables run thousands of seeded 5 s episodes (NMPC's
robustness grid alone: 12 cells × 50 seeds for each of five settings). Running them all
on every test run costs minutes; so ``tests/records/<group>.json`` holds each episode's
row (its :func:`~experiments.episodes.episode_summary`, or what a test measures of it),
and a test

1. runs a sample of the recorded seeds again and requires each row to be the recorded
   one, bit for bit (every float compared by its ``repr``): the sample is every
   :data:`STRIDE`-th seed, and the first seed of each outcome the record holds that the
   stride missed (each combination of the row's true/false fields: held or not, swung up
   or not), so a rare outcome is run again too;
2. computes the published aggregate from all the recorded rows, as the experiment does.

The cost of an episode batch is its steps more than its episodes, so a grid's test runs
its sample in one cell of each row (:func:`spread`: every T and every ts of NMPC's grid
once) and reads the other cells' records. Everything is seeded and a batch gives its
episodes bit for bit as single runs do (:func:`~experiments.episodes.run_policy`), so a
change that moves any episode moves the sampled ones with it unless it is confined to
unsampled seeds or cells; running them all is one setting away, and the CI's second leg
(``.ci/run``) runs them all, on the other CPU:

``RIP_GYM_RECORDS=check``
    Run every recorded seed again and compare (minutes).
``RIP_GYM_RECORDS=write``
    Run every seed and write the records (after a change that is meant to move them; the
    diff then shows which episodes moved).
"""

from __future__ import annotations

import json
import os
import pathlib
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

RECORDS = pathlib.Path(__file__).resolve().parent / "records"
#: Every STRIDE-th recorded seed is run again (with each outcome's first; see the module).
STRIDE = 10
#: The modes of ``RIP_GYM_RECORDS``: the default runs a sample.
MODES = ("sample", "check", "write")

Row = dict[str, Any]


def _mode() -> str:
    mode = os.environ.get("RIP_GYM_RECORDS", "sample")
    if mode not in MODES:
        raise ValueError(f"RIP_GYM_RECORDS={mode!r}: expected one of {', '.join(MODES)}")
    return mode


def _plain(value: Any) -> Any:
    """`value` as JSON holds it (NumPy scalars as Python's), so that a row compares with its record."""
    return json.loads(json.dumps(value, default=lambda v: v.item() if isinstance(v, np.generic) else str(v)))


def _text(row: Row) -> str:
    return json.dumps(row, sort_keys=True)


def sample(seeds: Sequence[int], rows: Sequence[Row]) -> list[int]:
    """Indices of the rows run again: every STRIDE-th, and each outcome's first that those miss.

    >>> sample(range(25), [{"held": s == 13} for s in range(25)])
    [0, 10, 20, 13]
    """
    picked = list(range(0, len(seeds), STRIDE))
    outcomes = {_outcome(rows[i]) for i in picked}
    for i, row in enumerate(rows):
        if _outcome(row) not in outcomes:
            outcomes.add(_outcome(row))
            picked.append(i)
    return picked


def spread(i: int, j: int, columns: int) -> bool:
    """Whether cell (`i`, `j`) of a grid with `columns` columns is one of those sampled: one a row,
    in the column ``i % columns``, so that every row and (with as many rows) every column has one.

    >>> [(i, j) for i in range(4) for j in range(3) if spread(i, j, 3)]
    [(0, 0), (1, 1), (2, 2), (3, 0)]
    """
    return j == i % columns


def _outcome(row: Row) -> tuple[tuple[str, bool], ...]:
    return tuple(sorted((k, v) for k, v in row.items() if isinstance(v, bool)))


#: The groups read so far, {(folder, group): records}: a group's file is parsed once a run, not
#: once a record (the grid's is 1.1 MB, and 60 records).
_LOADED: dict[tuple[pathlib.Path, str], dict[str, Any]] = {}


def _load(group: str) -> dict[str, Any]:
    path = RECORDS / f"{group}.json"
    if (RECORDS, group) not in _LOADED:
        _LOADED[RECORDS, group] = json.loads(path.read_text(encoding="utf-8")) if path.exists() else {}
    return _LOADED[RECORDS, group]


def _write(group: str, key: str, seeds: list[int], rows: list[Row]) -> None:
    """Put one key's record into its group's file, atomically (a stopped run leaves the old file)."""
    records = _load(group)
    records[key] = {"seeds": seeds, "rows": rows}
    RECORDS.mkdir(exist_ok=True)
    path = RECORDS / f"{group}.json"
    tmp = path.with_suffix(".tmp")
    lines = ",\n".join(f"{json.dumps(k)}: {json.dumps(records[k], sort_keys=True)}" for k in sorted(records))
    tmp.write_text("{\n" + lines + "\n}\n", encoding="utf-8")
    tmp.replace(path)


def episodes(
    group: str, key: str, run: Callable[[list[int]], list[Row]], seeds: Sequence[int], rerun: bool = True
) -> list[Row]:
    """The rows of `run` over `seeds`, from the record `key` of `group` after a sample is run again.

    Parameters
    ----------
    group : str
        The records' file, ``tests/records/<group>.json``.
    key : str
        The record in it: what `run` runs (its settings, in words a reader can follow).
    run : callable
        ``run(seeds) -> rows``: one JSON-able row per seed, in order; a seed's row must not
        depend on the other seeds it is run with.
    seeds : sequence of int
        The record's seeds.
    rerun : bool
        Whether the sample runs again; False for the cells of a grid that a test leaves to
        ``RIP_GYM_RECORDS=check`` (:func:`spread`), which runs every record's every seed.

    Returns
    -------
    list of dict
        One row per seed, as recorded (``RIP_GYM_RECORDS=write``: as just run).
    """
    seeds = [int(s) for s in seeds]
    mode = _mode()
    if mode == "write":
        rows = [_plain(r) for r in run(seeds)]
        _write(group, key, seeds, rows)
        return rows
    record = _load(group).get(key)
    if record is None or record["seeds"] != seeds:
        raise AssertionError(
            f"tests/records/{group}.json has no record {key!r} of seeds {seeds[0]}–{seeds[-1]}: "
            "write it with RIP_GYM_RECORDS=write"
        )
    rows = record["rows"]
    picked = range(len(seeds)) if mode == "check" else sample(seeds, rows) if rerun else []
    again = [_plain(r) for r in run([seeds[i] for i in picked])] if picked else []
    moved = [f"seed {seeds[i]}: recorded {_text(rows[i])}, now {_text(r)}" for i, r in zip(picked, again)
             if _text(r) != _text(rows[i])]  # fmt: skip
    if moved:
        raise AssertionError(
            f"{len(moved)} of {len(picked)} episodes run again differ from tests/records/{group}.json [{key!r}] "
            "(RIP_GYM_RECORDS=write records them, if the change is meant):\n" + "\n".join(moved)
        )
    return rows
