"""Layer 6: the default hyperparameters of the stable-baselines3 baselines, and their overrides.

The defaults and why they are what they are live in one YAML file per algorithm,
``rip_gym/training/hyperparams/ALGO.yml``
([`hyperparameter_file`][rip_gym.training.hyperparameters.hyperparameter_file]), in rl_zoo3's
format, so that ``python -m rl_zoo3.train --conf-file`` trains with the same;
``--hp KEY=VALUE`` overrides merge into them ([`hyperparameters`][rip_gym.training.hyperparameters.hyperparameters]).
"""

from __future__ import annotations

import copy
import inspect
import pathlib
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import yaml

from rip_gym import ENV_ID
from rip_gym.envs.make import parse_overrides
from rip_gym.policies.trained import ALGORITHMS, algorithm_class, check_algorithm

__all__ = [
    "HYPERPARAMETERS",
    "HYPERPARAMETERS_DIR",
    "NUM_ENVS",
    "TOTAL_STEPS",
    "hyperparameter_file",
    "hyperparameters",
    "hyperparameters_help",
    "parse_hyperparameters",
    "sb3_kwargs",
]

#: The folder of the hyperparameter files, one per algorithm (``sac.yml`` ...), package data.
HYPERPARAMETERS_DIR = pathlib.Path(__file__).with_name("hyperparams")
# rl_zoo3's keys that are not keywords of the SB3 class: the budget, the env count and the policy
# (rip-gym trains "MlpPolicy"), and noise_std, read with noise_type.
_ZOO_ONLY = frozenset({"n_timesteps", "n_envs", "policy", "noise_std"})


def hyperparameter_file(algo: str) -> pathlib.Path:
    """The YAML file of `algo`'s defaults, in rl_zoo3's format (``python -m rl_zoo3.train --conf-file``).

    Raises
    ------
    ValueError
        For an unknown algorithm (the message lists the allowed).
    """
    return HYPERPARAMETERS_DIR / f"{check_algorithm(algo)}.yml"


def _read(algo: str) -> tuple[dict[str, Any], int, int]:
    """(SB3 keywords, env count, budget) of `algo` on `ENV_ID`, from its file.

    rl_zoo3's ``noise_type: normal`` with ``noise_std`` becomes ``action_noise``, the σ that
    `sb3_kwargs` makes a noise object of, so that ``--hp action_noise=SIGMA`` overrides it
    (tests/test_zoo.py holds the files to ``normal`` noise and ``MlpPolicy``, what rip-gym trains).
    """
    with hyperparameter_file(algo).open(encoding="utf-8") as f:
        zoo = yaml.safe_load(f)[ENV_ID]
    kwargs = {}
    for key, value in zoo.items():
        if key == "noise_type":
            kwargs["action_noise"] = zoo["noise_std"]
        elif key not in _ZOO_ONLY:
            kwargs[key] = value
    return kwargs, zoo["n_envs"], zoo["n_timesteps"]


_DEFAULTS = {algo: _read(algo) for algo in ALGORITHMS}
#: Default hyperparameters (keyword arguments of the stable-baselines3 class), read from
#: the files of `hyperparameter_file`, where the reasons for each value are.
#: ``action_noise`` is the standard deviation of Gaussian exploration noise on the
#: normalized torque (a float here, made a ``NormalActionNoise``).
HYPERPARAMETERS: dict[str, dict[str, Any]] = {algo: kwargs for algo, (kwargs, _, _) in _DEFAULTS.items()}
#: Default number of envs (the files' ``n_envs``).
NUM_ENVS = {algo: n_envs for algo, (_, n_envs, _) in _DEFAULTS.items()}
#: Default training budget (env steps; the files' ``n_timesteps``).
TOTAL_STEPS = {algo: steps for algo, (_, _, steps) in _DEFAULTS.items()}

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
