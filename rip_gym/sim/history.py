"""Layer 2: an observation history, the last commands and observations beside the newest reading.

A policy that is not told its actuator can still infer a delay or a lag from what it sent
and what it saw since: the ``history`` keyword of the env appends to each observation the
last K commands (newest first, saturated to [−1, 1]) and the last J observations before
the newest (newest first). After a reset the commands are 0 (none was sent) and the past
observations are the first one (the rig stood there), as ``sensor_delay``'s ring starts.

The one layout, for the env that trains a model and for the policy that runs it on a plain
env ([`rip_gym.policies.trained.SB3Policy`][]), so that both see the same bits:

    [observation (size), command t−1, ..., command t−K, observation t−1, ..., observation t−J]
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from gymnasium import spaces

from rip_gym.checks import real

__all__ = ["HISTORY_KEYS", "MAX_HISTORY", "History", "check_history"]

#: The keys of the ``history`` keyword's mapping: commands K, observations J.
HISTORY_KEYS = ("commands", "observations")
#: Largest K or J: an observation of thousands of entries is beyond any small network.
MAX_HISTORY = 1000


def check_history(history: Any) -> tuple[int, int]:
    """(K commands, J observations) of the ``history`` keyword: None or 0 (none), an int K
    (commands only), or a mapping ``{"commands": K, "observations": J}`` (each default 0).

    Raises
    ------
    ValueError
        For anything else, naming what is allowed.
    """
    if history is None:
        return 0, 0
    if isinstance(history, Mapping):
        unknown = [key for key in history if key not in HISTORY_KEYS]
        if unknown:
            raise ValueError(f"history has unknown keys {unknown}; allowed: {list(HISTORY_KEYS)}")
        counts = {key: history.get(key, 0) for key in HISTORY_KEYS}
    else:
        counts = {"commands": history, "observations": 0}
    k, j = (real(f"history[{key!r}]", counts[key], 0, integer=True, high=MAX_HISTORY) for key in HISTORY_KEYS)
    return k, j


class History:
    """The history of n rigs written into their observations (n, size + K + J·size), float32.

    Parameters
    ----------
    size : int
        Entries of one observation.
    commands, observations : int
        K and J.
    """

    def __init__(self, size: int, commands: int, observations: int) -> None:
        self.size, self.commands, self.observations = size, commands, observations
        self.width = size * (1 + observations) + commands

    def space(self, sensed: spaces.Box) -> spaces.Box:
        """The observation space of `sensed`'s observations with the history beside them."""
        ones = np.ones(self.commands, dtype=np.float32)
        low = np.concatenate([sensed.low, -ones, *[sensed.low] * self.observations])
        high = np.concatenate([sensed.high, ones, *[sensed.high] * self.observations])
        return spaces.Box(low, high, dtype=np.float32)

    def reset(self, obs: np.ndarray, i: int, first: np.ndarray) -> None:
        """Start row i of `obs` afresh at its first observation `first` (size,)."""
        size, past = self.size, self.size + self.commands
        obs[i, :size] = first
        obs[i, size:past] = 0.0
        obs[i, past:] = np.tile(first, self.observations)

    def advance(self, obs: np.ndarray, actions: np.ndarray, sensed: np.ndarray) -> None:
        """Move every row of `obs` one period on: `actions` (n,) were sent, `sensed` (n, size) is new."""
        size, past = self.size, self.size + self.commands
        if self.commands:
            obs[:, size + 1 : past] = obs[:, size : past - 1]  # NumPy copies overlapping slices safely
            obs[:, size] = np.clip(actions, -1.0, 1.0)
        if self.observations:
            obs[:, past + size :] = obs[:, past : obs.shape[1] - size]
            obs[:, past : past + size] = obs[:, :size]
        obs[:, :size] = sensed
