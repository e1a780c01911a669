"""Layer 3: the native vector environment.

[`RotaryInvertedPendulumVectorEnv`][rip_gym.envs.vector.RotaryInvertedPendulumVectorEnv] steps ``num_envs`` rigs in one compiled pass
(in two halves on two threads from 256 rigs on) with the physics and sensors of the single env; it is
what ``gym.make_vec("RotaryInvertedPendulum-v1", num_envs=N)`` returns. Sub-env i
reset with seed s + i follows the single env reset with that seed, bit for bit.
"""

from __future__ import annotations

import reprlib
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from rip_gym.envs.common import (
    RUNAWAY_INFO,
    SEED,
    SimulatorBacked,
    action_space,
    check_action,
    check_episode_steps,
    check_options,
    check_render_mode,
    check_seed,
)
from rip_gym.sim.simulator import W_REWARD, W_RUNAWAY, W_TERMINATED, Simulator, check_settings, initial_state

__all__ = ["RotaryInvertedPendulumVectorEnv"]


class RotaryInvertedPendulumVectorEnv(SimulatorBacked, VectorEnv):
    """``num_envs`` rotary inverted pendulums, batched.

    Keywords as [`rip_gym.envs.env.RotaryInvertedPendulumEnv`][], plus
    ``max_episode_steps`` (default 1000: truncation, counted per sub-env) and
    ``autoreset_mode``: ``"NextStep"`` (default, Gymnasium 1.x's: the step after an
    episode's end resets that sub-env and returns its first observation with reward 0)
    or ``"SameStep"`` (the ending step resets at once, returning the final observation
    in ``info["final_obs"]`` masked by ``info["_final_obs"]``).

    ``info`` holds ``"state"`` (num_envs, 4) and ``"torque"`` (num_envs,) (and with
    ``pushes``, ``"push"`` (num_envs, 2)), as the single env's, each with its mask (``"_state"``, ``"_torque"``) in Gymnasium's
    vector convention. A step that runs away ends its sub-env's episode as in the
    single env, without a warning: ``info["runaway"]`` (num_envs,) bool marks those
    sub-envs, with its mask ``"_runaway"`` (in ``"final_info"`` with ``"SameStep"``);
    the key is absent when none ran away. Sub-env i's random draws come from its own generator
    ``np_randoms[i]``, seeded with ``seed + i`` by ``reset(seed=seed)`` (or with
    ``seed[i]`` for a list).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 200, "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(
        self,
        num_envs: int = 1,
        max_episode_steps: int = 1000,
        autoreset_mode: str | AutoresetMode = AutoresetMode.NEXT_STEP,
        render_mode: str | None = None,
        **settings: Any,
    ) -> None:
        check_settings(settings, also=("num_envs", "max_episode_steps", "autoreset_mode", "render_mode"))
        self.sim = Simulator(num_envs, **settings)
        max_episode_steps = check_episode_steps(max_episode_steps)
        self.sim.check_episode(max_episode_steps)
        modes = (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP)
        mode = next(
            (
                m
                for m in modes
                if isinstance(autoreset_mode, (str, AutoresetMode)) and autoreset_mode in (m, m.value)
            ),
            None,
        )
        if mode is None:
            raise ValueError(
                f"unknown autoreset_mode {autoreset_mode!r}; allowed: {[m.value for m in modes]}"
            )
        check_render_mode(render_mode, self.metadata["render_modes"])
        self.metadata = {**self.metadata, "autoreset_mode": mode, "render_fps": round(1.0 / self.sim.dt)}
        self.num_envs = self.sim.num
        self.max_episode_steps = max_episode_steps
        self.render_mode = render_mode
        self.single_action_space = action_space()
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.single_observation_space = self.sim.observation_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.np_randoms: list[np.random.Generator] = []
        self._steps = np.zeros(self.num_envs, dtype=np.int64)
        self._done = np.zeros(self.num_envs, dtype=bool)
        self._everyone = np.ones(self.num_envs, dtype=bool)
        self._everyone.flags.writeable = False  # shared by every info's masks

    def reset(
        self, *, seed: int | Sequence[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset every sub-env. ``options`` may hold ``"state"``: one (4,) start for all,
        or one per sub-env (a (num_envs, 4) array, or a list of num_envs starts, None for
        the default, drawn); and ``"reset_mask"`` (num_envs,) bool to reset only some.

        As in Gymnasium's vector envs, a reset sub-env whose seed is None keeps its
        generator (the first reset makes them all); the seeds and options are checked
        before anything changes.
        """
        options = check_options(options, ("state", "reset_mask"))
        mask = np.asarray(options.get("reset_mask", np.ones(self.num_envs, dtype=bool)), dtype=bool)
        if mask.shape != (self.num_envs,):
            raise ValueError(f"options['reset_mask'] must have shape ({self.num_envs},), got {mask.shape}")
        starts = self._starts(options.get("state"))
        seeds = self._seeds(seed)
        if not self.np_randoms:
            self.np_randoms = [seeding.np_random(s)[0] for s in seeds]
        else:
            for i in np.flatnonzero(mask):
                if seeds[i] is not None:
                    self.np_randoms[i] = seeding.np_random(seeds[i])[0]
        self._np_random = self.np_randoms[0]
        for i in np.flatnonzero(mask):
            self.sim.reset_rig(i, self.np_randoms[i], starts[i])
        self._steps[mask] = 0
        self._done[mask] = False
        return self.sim.obs.copy(), self._info()

    def _starts(self, states: Any) -> list[np.ndarray | None]:
        """Checked start states per sub-env (None: the default, drawn)."""
        if states is None:
            return [None] * self.num_envs
        per_env = isinstance(states, (list, tuple)) and any(s is None or np.ndim(s) for s in states)
        if not per_env and np.ndim(states) == 1:
            return [initial_state(states)] * self.num_envs
        if not (per_env or np.ndim(states) == 2) or len(states) != self.num_envs:
            raise ValueError(
                f"options['state'] must be one (4,) start or {self.num_envs} of them (None for the default), "
                f"got {reprlib.repr(states)}"
            )
        return [None if s is None else initial_state(s) for s in states]

    def _seeds(self, seed: Any) -> list[int | None]:
        """The seed of each sub-env, or a ValueError naming what is allowed."""
        if seed is None or not isinstance(seed, (list, tuple, np.ndarray)):
            first = check_seed(seed)
            return [None if first is None else first + i for i in range(self.num_envs)]
        if len(seed) != self.num_envs:
            raise ValueError(
                f"seed must be {SEED}, or a list of {self.num_envs} of them (one per sub-env); "
                f"got {len(seed)} seeds"
            )
        return [check_seed(s) for s in seed]

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        if not self.np_randoms:
            raise RuntimeError("call reset() before step()")
        actions = check_action(actions, (self.num_envs, 1))
        resetting = self._done if self.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP else None
        if resetting is not None and resetting.any():
            # These sub-envs reset instead of stepping: their actions are ignored, as by
            # Gymnasium's vector envs, and their generators draw only for the reset.
            actions = np.where(resetting, 0.0, actions)
        self.sim.step(actions, self.np_randoms, skip=resetting)
        self._steps += 1
        reward = self.sim.W[:, W_REWARD].copy()
        terminated = self.sim.W[:, W_TERMINATED] > 0.5
        truncated = self._steps >= self.max_episode_steps
        ran = self.sim.W[:, W_RUNAWAY] > 0.5
        if self.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP:
            ran &= ~self._done  # a resetting sub-env's step is thrown away
            obs = self._reset_done(self._done)
            reward[self._done] = 0.0
            terminated[self._done] = truncated[self._done] = False
            self._done = terminated | truncated
            return obs, reward, terminated, truncated, _with_runaways(self._info(), ran)
        done = terminated | truncated
        final = {}
        if done.any():
            final = {
                "final_obs": self.sim.obs.copy(),
                "_final_obs": done,
                "final_info": _with_runaways(self._info(done), ran),
                "_final_info": done,
            }
        obs = self._reset_done(done)
        return obs, reward, terminated, truncated, {**self._info(), **final}

    def _reset_done(self, done: np.ndarray) -> np.ndarray:
        for i in np.flatnonzero(done):
            self.sim.reset_rig(i, self.np_randoms[i])
        self._steps[done] = 0
        return self.sim.obs.copy()

    def _info(self, mask: np.ndarray | None = None) -> dict[str, Any]:
        """The infos of the sub-envs in `mask` (all if None), in Gymnasium's vector
        layout: each key batched, with a ``_key`` mask; the rest zero, as Gymnasium's."""
        state, torque = self._state_and_torque()
        if mask is None:
            mask = self._everyone
        else:
            state[~mask], torque[~mask] = 0.0, 0.0
        info = {"state": state, "_state": mask, "torque": torque, "_torque": mask}
        if self.sim.pushing:
            push = self.sim.push_torques()
            push[~mask] = 0.0
            info["push"], info["_push"] = push, mask
        return info

    def render(self) -> tuple[np.ndarray, ...] | None:
        """One frame per sub-env (``render_mode="rgb_array"``)."""
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array'")
            return None
        return tuple(self._frame(i) for i in range(self.num_envs))


def _with_runaways(info: dict[str, Any], ran: np.ndarray) -> dict[str, Any]:
    """`info` with ``"runaway"`` and its mask, both `ran`, if a sub-env ran away: what
    Gymnasium's vector envs make of the single env's ``info["runaway"]``."""
    if ran.any():
        info[RUNAWAY_INFO], info[f"_{RUNAWAY_INFO}"] = ran, ran.copy()
    return info
