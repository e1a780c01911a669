"""Layer 3: what the single and the vector env share: the action space and its check, and
:class:`SimulatorBacked`, the simulator's settings as properties and the drawing of its rigs."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium import spaces

from rip_gym.checks import real
from rip_gym.model.params import PendulumParams
from rip_gym.sim.simulator import STATE_SLOTS, W_THETA1, W_THETA2, W_TORQUE, Simulator

__all__ = ["ACTION_SPACE", "check_action", "check_render_mode", "check_episode_steps", "SimulatorBacked"]

#: Normalized torque: 1 is the torque limit; beyond ±1 the amplifier saturates.
ACTION_SPACE = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)


def check_action(action: Any, shape: tuple[int, ...]) -> np.ndarray:
    """The action as a float64 array of `shape`, or a ValueError naming what is allowed.

    The trailing axis of length 1 may be left out (a scalar for the single env).
    """
    try:
        a = None if action is None else np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError):
        a = None
    if a is None or a.shape not in (shape, shape[:-1]):
        got = getattr(action, "shape", None) or type(action).__name__
        raise ValueError(
            f"action must be an array of shape {shape} (normalized torque in [-1, 1], "
            f"saturating beyond), got {got!r}"
        )
    return a.reshape(-1)


def check_render_mode(render_mode: Any, allowed: Sequence[str]) -> None:
    """Raise ValueError naming the allowed modes unless `render_mode` is one of them or None."""
    if render_mode is not None and (not isinstance(render_mode, str) or render_mode not in allowed):
        raise ValueError(f"unknown render_mode {render_mode!r}; allowed: {list(allowed)} or None")


def check_episode_steps(max_episode_steps: Any) -> int:
    """`max_episode_steps` as an int, or a ValueError unless it is a positive integer."""
    return real("max_episode_steps", max_episode_steps, 0, strict=True, integer=True)


class SimulatorBacked:
    """What the single and the vector env share: the settings of their
    :class:`Simulator` in ``self.sim``, and the drawing of its rigs."""

    sim: Simulator
    _renderer: Any = None

    def _frame(self, i: int) -> np.ndarray:
        """RGB frame of rig i; the renderer is made on first use, so that envs that
        never render never import pygame."""
        if self._renderer is None:
            from rip_gym.envs.render import Renderer

            self._renderer = Renderer(self.sim.params.l1, self.sim.params.l2, self.sim.torque_limit)
        w = self.sim.W[i]
        return self._renderer.frame(w[W_THETA1], w[W_THETA2], w[W_TORQUE])

    def _state_and_torque(self) -> tuple[np.ndarray, np.ndarray]:
        """Copies of the true states (n, 4) and the applied torques (n,) of the rigs."""
        return self.sim.W[:, STATE_SLOTS].copy(), self.sim.W[:, W_TORQUE].copy()

    @property
    def params(self) -> PendulumParams:
        """The plant's nominal parameters (before any randomization)."""
        return self.sim.params

    @property
    def dt(self) -> float:
        """Control period (s)."""
        return self.sim.dt

    @property
    def torque_limit(self) -> float:
        """Torque (N·m) of action 1."""
        return self.sim.torque_limit

    @property
    def obs_mode(self) -> str:
        """Observation layout, ``"trig"`` or ``"angles"``."""
        return self.sim.obs_mode
