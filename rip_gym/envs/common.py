"""Layer 3: what the single and the vector env share: the action space and its check, the
checks of ``reset``'s seed and options, the runaway's warning, and [`SimulatorBacked`][rip_gym.envs.common.SimulatorBacked], the
simulator's settings as properties and the drawing of its rigs."""

from __future__ import annotations

import math
import reprlib
import warnings
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from gymnasium import spaces

from rip_gym.checks import is_real, real
from rip_gym.model.params import PendulumParams
from rip_gym.sim.plant import VELOCITY_BOUND
from rip_gym.sim.simulator import (
    ANGLE_RANGE,
    STATE_SLOTS,
    W_THETA1,
    W_THETA2,
    W_TORQUE,
    Simulator,
)

__all__ = [
    "action_space",
    "check_action",
    "check_seed",
    "check_options",
    "check_render_mode",
    "check_episode_steps",
    "RUNAWAY_INFO",
    "RunawayWarning",
    "warn_runaway",
    "SimulatorBacked",
]


def action_space() -> spaces.Box:
    """A new action space, normalized torque: 1 is the torque limit; beyond ±1 the amplifier saturates.

    New for every env, as Gymnasium's own envs make theirs: a space holds the generator
    of its samples, so envs sharing one would share their samples' stream.
    """
    return spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)


def check_action(action: Any, shape: tuple[int, ...]) -> np.ndarray:
    """The action as a flat float64 array, or a ValueError naming what is allowed.

    Allowed: real numbers only, of `shape` or with its trailing axis of length 1 left
    out (a scalar for the single env): a Python or NumPy real scalar, a list, a NumPy
    array of an integer or floating dtype, or a CPU torch tensor that does not require
    grad (the env is not differentiable, so a tensor with grad is refused rather than
    detached behind the caller's back). Refused: bools, strings, bytes, datetimes,
    complex numbers, object and masked arrays. Non-finite values (an int too large for
    a float counts as infinite) are refused by the step, before anything changes.
    """
    # The common case first, cheaply: a NumPy array of floats (SB3's, Gymnasium's samples).
    a = action if type(action) is np.ndarray and action.dtype.kind in "iuf" else _real_array(action)
    if a is None or a.shape not in (shape, shape[:-1]):
        got = f"{type(action).__name__} of shape {a.shape}" if a is not None else reprlib.repr(action)
        raise ValueError(
            f"action must be real numbers of shape {shape} or {shape[:-1]} (normalized torque in [-1, 1], "
            f"saturating beyond): a number, a list, an int or float array, or a torch tensor without grad "
            f"(not bool, str, bytes, datetime, complex, object or masked); got {got}"
        )
    return np.asarray(a, dtype=np.float64).reshape(-1)


_REAL_KINDS = "iuf"  # NumPy dtype kinds of real numbers: signed, unsigned, floating


def _real_array(action: Any) -> np.ndarray | None:
    """`action` as an array of real numbers, or None if it is anything else."""
    if is_real(action):
        try:
            return np.asarray(float(action))
        except OverflowError:  # an int beyond float's range: infinite, refused as such
            return np.asarray(math.inf)
    if isinstance(action, np.ma.MaskedArray) or getattr(action, "requires_grad", False) is True:
        return None
    try:
        a = np.asarray(action)
    except (TypeError, ValueError, RuntimeError):  # ragged lists, GPU tensors, ...
        return None
    return a if a.dtype.kind in _REAL_KINDS else None


#: How the messages name a seed.
SEED = "None or an integer >= 0 (int or NumPy integer; not bool)"


def check_seed(seed: Any) -> int | None:
    """`seed` as an int (or None), or a ValueError unless it is `SEED`."""
    if seed is None:
        return None
    if is_real(seed) and isinstance(seed, (int, np.integer)) and seed >= 0:
        return int(seed)
    raise ValueError(f"seed must be {SEED}; got {reprlib.repr(seed)}")


def check_options(options: Any, allowed: Sequence[str]) -> dict[str, Any]:
    """`reset`'s `options` as a dict (None: empty), or a ValueError naming the `allowed` keys."""
    if options is None:
        return {}
    if not isinstance(options, Mapping):
        raise ValueError(
            f"options must be None or a mapping (dict) with the keys {list(allowed)}; "
            f"got {reprlib.repr(options)}"
        )
    unknown = [key for key in options if key not in allowed]
    if unknown:
        raise ValueError(f"unknown reset option {unknown[0]!r}; allowed: {list(allowed)}")
    return dict(options)


def check_render_mode(render_mode: Any, allowed: Sequence[str]) -> None:
    """Raise ValueError naming the allowed modes unless `render_mode` is one of them or None."""
    if render_mode is not None and (not isinstance(render_mode, str) or render_mode not in allowed):
        raise ValueError(f"unknown render_mode {render_mode!r}; allowed: {list(allowed)} or None")


def check_episode_steps(max_episode_steps: Any) -> int:
    """`max_episode_steps` as an int, or a ValueError unless it is a positive integer."""
    return real("max_episode_steps", max_episode_steps, 0, strict=True, integer=True)


#: The info key that marks a step that ran away (True; absent on the other steps).
RUNAWAY_INFO = "runaway"


class RunawayWarning(UserWarning):
    """A step of the single env ran away and was not taken; the episode terminated.

    A category of its own, so that a caller who counts runaways from
    ``info["runaway"]`` (as the evaluation layer does) can filter it out alone.
    """


def warn_runaway() -> None:
    """Warn that a step of the pendulum ran away and was not taken (the episode ends).

    A plain [`RunawayWarning`][rip_gym.envs.common.RunawayWarning], not Gymnasium's logger, whose colour codes would go
    into a log file too.
    """
    warnings.warn(
        f"the pendulum ran away (a speed beyond ±{VELOCITY_BOUND:g} rad/s, an angle beyond "
        f"±{ANGLE_RANGE:g} rad, or not finite): the step was not taken and the episode terminated "
        '(info["runaway"]); lower the torque or the substep',
        RunawayWarning,
        stacklevel=3,  # the caller of env.step
    )


class SimulatorBacked:
    """What the single and the vector env share: the settings of their
    [`Simulator`][rip_gym.sim.simulator.Simulator] in ``self.sim``, and the drawing of its rigs."""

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
