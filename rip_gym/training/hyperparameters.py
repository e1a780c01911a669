"""Layer 6: the default hyperparameters of the stable-baselines3 baselines, and their overrides.

The defaults and why they are what they are live here, one table per algorithm;
``--hp KEY=VALUE`` overrides merge into them ([`hyperparameters`][rip_gym.training.hyperparameters.hyperparameters]).
"""

from __future__ import annotations

import copy
import inspect
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from rip_gym.envs.make import parse_overrides
from rip_gym.policies.trained import ALGORITHMS, algorithm_class

__all__ = [
    "HYPERPARAMETERS",
    "NUM_ENVS",
    "TOTAL_STEPS",
    "hyperparameters",
    "hyperparameters_help",
    "parse_hyperparameters",
    "sb3_kwargs",
]

#: Default hyperparameters (keyword arguments of the stable-baselines3 class).
#: Shared reasons: at dt = 5 ms, γ = 0.99 looks 100 steps (0.5 s, one period of the
#: hanging pendulum) ahead, which is the time scale of a pump of the swing-up; the
#: replay buffers hold a whole 200k-step run, so nothing is forgotten; 5000 steps
#: (5 episodes) of uniformly random torque seed the buffer with swings before learning.
#: ``action_noise`` is the standard deviation of Gaussian exploration noise on the
#: normalized torque (a float here, made a ``NormalActionNoise``).
HYPERPARAMETERS: dict[str, dict[str, Any]] = {
    "sac": {
        "learning_rate": 3e-4,
        "buffer_size": 200_000,
        "learning_starts": 5_000,
        "batch_size": 256,
        "tau": 0.005,
        "gamma": 0.99,
        # With 4 envs: 2 updates per 4 env steps, 100k updates in a 200k-step run.
        "train_freq": 1,
        "gradient_steps": 2,
        "ent_coef": "auto",
        # 64x64, not SB3's 256x256: on the default env both swing up 20 of 20 held-out
        # seeds after 200k steps (100 % from 30k on), but 64x64 trains in 12.5 min
        # instead of 28 (on one shared core) and saves 0.26 MB instead of 3 MB.
        # (256x256 balances with less torque, ∫u²dt 0.30 vs 0.52, and a higher return.)
        "policy_kwargs": {"net_arch": [64, 64]},
    },
    "td3": {
        "learning_rate": 1e-3,
        "buffer_size": 200_000,
        "learning_starts": 5_000,
        "batch_size": 256,
        "tau": 0.005,
        "gamma": 0.99,
        "train_freq": 1,
        "gradient_steps": 2,
        "action_noise": 0.1,
        "policy_kwargs": {"net_arch": [256, 256]},
    },
    "ppo": {
        "learning_rate": 3e-4,
        # 256 steps (1.28 s, a swing-up's length) from each of 32 envs: 8192 a rollout.
        "n_steps": 256,
        "batch_size": 512,
        "n_epochs": 10,
        "gamma": 0.99,
        "gae_lambda": 0.95,
        "clip_range": 0.2,
        "ent_coef": 0.0,
        "policy_kwargs": {"net_arch": [64, 64]},
    },
}
#: Default number of envs: few for the off-policy methods, whose cost is the updates;
#: many for PPO, whose rollouts are cheap on the native vector env.
NUM_ENVS = {"sac": 4, "td3": 4, "ppo": 32}
#: Default training budget (env steps).
TOTAL_STEPS = {"sac": 200_000, "td3": 200_000, "ppo": 2_000_000}

# Keyword arguments of the SB3 classes that train() sets itself.
_RESERVED = frozenset(
    {"self", "policy", "env", "seed", "device", "verbose", "tensorboard_log", "_init_setup_model"}
)

def hyperparameters_help() -> str:
    """The default hyperparameters, env count and budget of each algorithm, for ``--help``."""
    lines = []
    for algo in ALGORITHMS:
        items = ", ".join(f"{k}={v!r}" for k, v in HYPERPARAMETERS[algo].items())
        lines.append(f"  {algo}: {NUM_ENVS[algo]} envs, {TOTAL_STEPS[algo]:_} steps; {items}")
    return "\n".join(lines)


def parse_hyperparameters(items: Sequence[str]) -> dict[str, Any]:
    """Hyperparameter overrides from ``KEY=VALUE`` strings (``--hp``).

    Values are Python literals, or else strings (``gamma=0.995``, ``ent_coef=auto``);
    a dotted key sets one entry of a mapping (``policy_kwargs.net_arch=[64, 64]``).

    Raises
    ------
    ValueError
        For an item without ``=``, or a key set both as a value and as a mapping.
    """
    return parse_overrides(items, "--hp", "gamma=0.995 or policy_kwargs.net_arch=[64,64]")


def _merge(base: Mapping[str, Any], overrides: Mapping[str, Any]) -> dict[str, Any]:
    out = copy.deepcopy(dict(base))
    for key, value in overrides.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = _merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def hyperparameters(algo: str, overrides: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The defaults of `algo` (`HYPERPARAMETERS`) with `overrides` merged in.

    Raises
    ------
    ValueError
        For an unknown algorithm, a key that the algorithm's class does not take (the
        message lists those it does), or a value of another kind than the default's (a
        string where the class's default is a number, say).
    """
    parameters = inspect.signature(algorithm_class(algo).__init__).parameters
    allowed = sorted(set(parameters) - _RESERVED)
    unknown = sorted(set(overrides or {}) - set(allowed))
    if unknown:
        raise ValueError(f"unknown {algo} hyperparameter(s) {unknown}; allowed: {allowed}")
    for key, value in (overrides or {}).items():
        _check_kind(key, value, HYPERPARAMETERS[algo].get(key, parameters[key].default))
    return _merge(HYPERPARAMETERS[algo], overrides or {})


def _check_kind(key: str, value: Any, default: Any) -> None:
    """Raise ValueError if `value` is not a number where `default` is one (or a bool where it is one)."""
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ValueError(f"hyperparameter {key}={value!r}: allowed: True or False")
    elif isinstance(default, (int, float)):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"hyperparameter {key}={value!r}: allowed: a number (default {default!r})")


def sb3_kwargs(hp: Mapping[str, Any]) -> dict[str, Any]:
    """Hyperparameters as the class takes them: ``action_noise`` σ becomes a noise object."""
    from stable_baselines3.common.noise import NormalActionNoise

    kwargs = copy.deepcopy(dict(hp))
    sigma = kwargs.get("action_noise")
    if isinstance(sigma, (int, float)) and not isinstance(sigma, bool):
        kwargs["action_noise"] = NormalActionNoise(np.zeros(1), np.full(1, float(sigma)))
    if isinstance(kwargs.get("train_freq"), list):  # JSON has no tuples
        kwargs["train_freq"] = tuple(kwargs["train_freq"])
    return kwargs
