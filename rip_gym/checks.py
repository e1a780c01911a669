"""Layer 0: the rules for what users give, in every layer: a number is a real number, a
batch changes its size only where every env starts ([`batch_resized`][rip_gym.checks.batch_resized]), and episodes
are a count or their seeds ([`episode_seeds`][rip_gym.checks.episode_seeds]).

A real number is an ``int``, a ``float`` or a NumPy integer or floating scalar; not a
bool (``True`` is not a length or a torque), not a string (``"0.1"`` is not
converted: a typo should not pass as a number) and not a NumPy timedelta. Every refusal is a ``ValueError``
that names the argument and what it allows.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = ["REAL", "batch_resized", "episode_seeds", "is_real", "real"]

#: How the messages name a real number.
REAL = "a real number (int, float or NumPy real scalar; not bool or str)"


def is_real(value: Any) -> bool:
    """Whether `value` is a real number in the sense of this module (finite or not)."""
    # np.timedelta64 is a NumPy signed integer type, but a duration, not a number.
    real_type = isinstance(value, (int, float, np.integer, np.floating))
    return real_type and not isinstance(value, (bool, np.bool_, np.timedelta64))


def real(
    name: str,
    value: Any,
    low: float = -math.inf,
    strict: bool = False,
    integer: bool = False,
    high: float = math.inf,
) -> float | int:
    """`value` as a finite float (an int if `integer`) that is ≥ `low` (> `low` if `strict`)
    and ≤ `high` (an int `high` is compared exactly with an int `value`).

    Raises
    ------
    ValueError
        Naming `name` and what it allows, for anything else.
    """
    kind = "an integer (int or NumPy integer; not bool)" if integer else REAL
    bounds = []
    if low != -math.inf:
        bounds.append(f"{'>' if strict else '>='} {low:g}")
    if high != math.inf:
        bounds.append(f"<= {high}" if isinstance(high, int) else f"<= {high:g}")
    bound = " " + " and ".join(bounds) if bounds else ""
    ok = is_real(value) and (isinstance(value, (int, np.integer)) or not integer)
    try:
        number = float(value) if ok else math.nan
    except OverflowError:  # an int beyond float's range
        number = math.nan
    exact = int(value) if integer and ok else number
    if not (math.isfinite(number) and (number > low if strict else number >= low) and exact <= high):
        raise ValueError(f"{name} must be {kind}, finite{bound}; got {value!r}")
    return int(value) if integer else number


def batch_resized(holder: str, held: int, n: int, starts: np.ndarray, fresh: bool) -> bool:
    """Whether `holder`'s rows, `held` of them, must be made again for a batch of `n` envs.

    A batch holds each env's filter, mode or warm start in its row, so its size may change
    only where every env starts an episode (`starts` all True) or while `fresh` (nothing
    computed since a reset).

    Raises
    ------
    ValueError
        If `n` differs from `held` while some env does not start.
    """
    if n == held:
        return False
    if not (fresh or np.all(starts)):
        raise ValueError(
            f"{holder} holds {held} envs; its batch may change to {n} only where every env starts an episode "
            "(episode_start all True) or after reset()"
        )
    return True


def episode_seeds(episodes: int | Sequence[int], seed: int = 0) -> list[int]:
    """The reset seeds of `episodes`: a count of them from `seed` on, or the seeds themselves.

    Raises
    ------
    ValueError
        For a count below 1, or seeds that are not integers >= 0, none, or one given twice.
    """
    if not isinstance(episodes, Sequence):
        return list(range(seed, seed + real("episodes", episodes, low=1, integer=True)))
    seeds = [real("a seed of episodes", s, integer=True) for s in episodes]
    if not seeds or min(seeds) < 0 or len(set(seeds)) < len(seeds):
        raise ValueError(f"episodes must be seeds >= 0, at least one, each once; got {list(episodes)!r}")
    return seeds
