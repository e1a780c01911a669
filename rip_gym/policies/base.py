"""Layer 4: the policy interface shared by every controller and every stable-baselines3 model.

A policy maps an observation of the env to the env's normalized action::

    action, state = policy.predict(observation, state=None, episode_start=None, deterministic=True)

exactly as ``stable_baselines3`` models do, so classical controllers and RL baselines
run through the same evaluation loop; ``reset()`` is called at each episode start.
Controllers are built from the env they will run in and read ``dt``, the torque limit
and the observation layout from it.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

__all__ = ["Policy", "PolicyUnavailable", "ZeroPolicy", "observation_to_state", "env_settings"]


class PolicyUnavailable(ValueError):
    """A policy that cannot be built on this machine: a model or run file it needs is missing.

    ``rip-gym compare`` reports such a policy as skipped (as it does one whose package is
    not installed, an ``ImportError``) rather than failed.
    """


def env_settings(env: gym.Env) -> tuple[float, float, str]:
    """(dt, torque_limit, obs_mode) of a rip-gym env, through any wrappers."""
    base = env.unwrapped
    for name in ("dt", "torque_limit", "obs_mode"):
        if not hasattr(base, name):
            raise TypeError(f"{type(base).__name__} is not a rip-gym environment: it has no {name!r}")
    return base.dt, base.torque_limit, base.obs_mode


def observation_to_state(observation: np.ndarray, obs_mode: str) -> np.ndarray:
    """Measured (θ1, θ2, θ̇1, θ̇2) from one observation; angles in [−π, π).

    Raises
    ------
    ValueError
        If the observation has the wrong shape for `obs_mode` or is not finite.
    """
    obs = np.asarray(observation, dtype=np.float64)
    size = {"angles": 4, "trig": 6}.get(obs_mode)
    if size is None:
        raise ValueError(f"unknown obs_mode {obs_mode!r}; allowed: ['angles', 'trig']")
    if obs.shape != (size,):
        raise ValueError(f"observation must have shape ({size},) for obs_mode={obs_mode!r}, got {obs.shape}")
    if not np.all(np.isfinite(obs)):
        raise ValueError(f"observation must be finite, got {obs}")
    if obs_mode == "angles":
        return obs.copy()
    return np.array([np.arctan2(obs[1], obs[0]), np.arctan2(obs[3], obs[2]), obs[4], obs[5]])


class Policy:
    """Base class of the controllers: ``predict`` and ``reset`` as stable-baselines3's.

    Subclasses implement :meth:`act`, from the measured state (θ1, θ2, θ̇1, θ̇2) to the
    torque in N·m; the base turns observations into states and torques into the
    env's normalized, clipped action.
    """

    def __init__(self, env: gym.Env) -> None:
        self.dt, self.torque_limit, self.obs_mode = env_settings(env)

    def reset(self) -> None:
        """Forget everything of the previous episode."""

    def act(self, state: np.ndarray) -> float:
        """Torque (N·m) for the measured state (θ1, θ2, θ̇1, θ̇2)."""
        raise NotImplementedError

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        """Normalized action (1,) for one observation, as stable-baselines3's predict."""
        if episode_start is not None and np.any(episode_start):
            self.reset()
        torque = self.act(observation_to_state(observation, self.obs_mode))
        action = np.clip(np.array([torque / self.torque_limit], dtype=np.float32), -1.0, 1.0)
        return action, state


class ZeroPolicy(Policy):
    """No input: the pendulum stays hanging (the comparison's floor)."""

    def act(self, state: np.ndarray) -> float:
        return 0.0
