"""Layer 3: the native vector environment as a stable-baselines3 ``VecEnv`` (needs the ``rl`` extra)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env import VecEnv

from rip_gym.envs.common import RUNAWAY_INFO, check_options
from rip_gym.envs.vector import RotaryInvertedPendulumVectorEnv

__all__ = ["SB3VecEnv"]


class SB3VecEnv(VecEnv):
    """The native vector env as a stable-baselines3 ``VecEnv``.

    SB3 resets a finished sub-env in the same step and reports the last observation
    in ``infos[i]["terminal_observation"]``, so the vector env runs in ``"SameStep"``
    mode underneath; ``infos[i]["TimeLimit.truncated"]`` says on every step, as
    ``DummyVecEnv``'s, whether it ended an episode by the time limit alone. Keywords are those of [`RotaryInvertedPendulumVectorEnv`][rip_gym.envs.vector.RotaryInvertedPendulumVectorEnv].

    ``infos[i]`` holds ``"state"`` and ``"torque"`` (and with ``pushes``, ``"push"``) as the
    single env's info (at the
    end of an episode: its last step's, beside the terminal observation, and
    ``"runaway"`` if that step ran away); ``reset_infos[i]`` the info of sub-env i's
    latest reset, by `reset` or at an episode's end, as ``DummyVecEnv``'s.
    ``set_options`` takes the single env's options (``{"state": ...}``), one dict for all
    sub-envs or a list of one per sub-env, used by the next `reset` alone.
    ``env_method`` runs ``"reset"`` and ``"render"`` for the sub-envs in ``indices``
    alone; the sub-envs share one configuration, so other methods and ``set_attr``
    take ``indices`` only when they name every sub-env. ``env_method("get_wrapper_attr",
    name)`` is `get_attr`'s answer, as ``DummyVecEnv``'s is for unwrapped envs.
    """

    #: Methods that ``env_method`` runs for some sub-envs alone.
    PER_ENV_METHODS = ("reset", "render")

    def __init__(self, num_envs: int = 1, **kwargs: Any) -> None:
        self.venv = RotaryInvertedPendulumVectorEnv(
            num_envs, autoreset_mode=AutoresetMode.SAME_STEP, **kwargs
        )
        self.render_mode = self.venv.render_mode
        super().__init__(num_envs, self.venv.single_observation_space, self.venv.single_action_space)
        self.metadata = {**self.metadata, "render_fps": self.venv.metadata["render_fps"]}
        self._actions: np.ndarray | None = None

    def reset(self) -> np.ndarray:
        seeds = self._seeds
        seed = None if all(s is None for s in seeds) else seeds
        starts = [check_options(o, ("state",)).get("state") for o in self._options]
        options = {"state": starts} if any(s is not None for s in starts) else None
        obs, info = self.venv.reset(seed=seed, options=options)
        self.reset_infos = _infos(info)
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        obs, reward, terminated, truncated, info = self.venv.step(self._actions)
        dones = terminated | truncated
        infos = _infos(info, info.get("final_info"), dones)
        started = _infos(info)  # the new episodes' starts
        for i, row in enumerate(infos):
            row["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
        for i in np.flatnonzero(dones):
            infos[i]["terminal_observation"] = info["final_obs"][i]
            self.reset_infos[i] = started[i]
        for i in np.flatnonzero(info.get("final_info", {}).get(RUNAWAY_INFO, ())):
            infos[i][RUNAWAY_INFO] = True
        return obs, reward.astype(np.float32), dones, infos

    def close(self) -> None:
        self.venv.close()

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        return [getattr(self.venv, attr_name)] * len(self._get_indices(indices))

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        self._all_of(self._get_indices(indices), "set_attr")
        setattr(self.venv, attr_name, value)

    def env_method(
        self, method_name: str, *method_args: Any, indices: Any = None, **method_kwargs: Any
    ) -> list[Any]:
        chosen = list(self._get_indices(indices))
        if method_name == "reset":
            return self._reset_some(chosen, *method_args, **method_kwargs)
        if method_name == "render":
            frames = self.venv.render(*method_args, **method_kwargs)
            return [None if frames is None else frames[i] for i in chosen]
        if method_name == "get_wrapper_attr":  # a gymnasium Env's method, which the vector env lacks
            return self.get_attr(*method_args, indices=chosen, **method_kwargs)
        self._all_of(chosen, f"env_method({method_name!r})")
        return [getattr(self.venv, method_name)(*method_args, **method_kwargs)] * len(chosen)

    def _reset_some(
        self, chosen: list[int], seed: int | None = None, options: dict[str, Any] | None = None
    ) -> list[Any]:
        """Reset the sub-envs `chosen` alone, each as the single env's ``reset(seed=seed)``."""
        mask = np.zeros(self.num_envs, dtype=bool)
        mask[chosen] = True
        seeds = [seed if m else None for m in mask]
        options = {**check_options(options, ("state",)), "reset_mask": mask}
        obs, info = self.venv.reset(seed=seeds, options=options)
        infos = _infos(info)
        return [(obs[i], infos[i]) for i in chosen]

    def _all_of(self, chosen: Sequence[int], what: str) -> None:
        if sorted(chosen) != list(range(self.num_envs)):
            raise ValueError(
                f"{what} applies to every sub-env (they share one configuration): indices must be None "
                f"or all of range({self.num_envs}), got {list(chosen)}; allowed for some sub-envs: "
                f"env_method with {list(self.PER_ENV_METHODS)}"
            )

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
        return [False] * len(self._get_indices(indices))

    def get_images(self) -> Sequence[np.ndarray | None]:
        frames = self.venv.render()
        return list(frames) if frames is not None else [None] * self.num_envs


#: The keys of the vector env's info that are the single env's, batched.
_KEYS = ("state", "torque", "push")


def _infos(
    info: dict[str, Any], final: dict[str, Any] | None = None, dones: np.ndarray | None = None
) -> list[dict[str, Any]]:
    """Per sub-env, the single env's info from the vector env's batched `info`; for the
    sub-envs in `dones`, from `final` (their ended episodes' last step)."""
    columns = {}
    for key in (k for k in _KEYS if k in info):
        values = info[key]
        if dones is not None and dones.any():
            values = np.where(dones.reshape(-1, *[1] * (values.ndim - 1)), final[key], values)
        columns[key] = values.tolist() if values.ndim == 1 else list(values)
    return [dict(zip(columns, row)) for row in zip(*columns.values())]
