"""Layer 3: the env built from keyword arguments and ``KEY=VALUE`` strings, for every layer above.

Evaluation, comparison, training and the command line all build their envs here, so a
scenario file, ``--env`` options and Python keywords go through one path. Here too
``actuator`` (a params file with an ``"actuator"`` section, as ``rip-gym identify
--actuator`` writes it, or a mapping) becomes the env's ``action_delay``, ``torque_lag``
and ``sensor_delay`` ([`resolve_actuator`][rip_gym.envs.make.resolve_actuator]).
"""

from __future__ import annotations

import ast
import json
import math
import pathlib
from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium as gym

import rip_gym
from rip_gym.checks import real
from rip_gym.model.actuator import ACTUATOR_KEYS, get_actuator
from rip_gym.model.params import PendulumParams
from rip_gym.sim.simulator import RANDOMIZED_KEYWORDS

__all__ = [
    "SIGMAS",
    "literal",
    "make_env",
    "make_vector_env",
    "merged",
    "parse_env_overrides",
    "parse_overrides",
    "parse_randomize",
    "randomize_from",
    "resolve_actuator",
    "with_randomize",
]


def literal(text: str) -> Any:
    """A Python literal (``512``, ``None``, ``(1024, 512)``), or else the string itself: also
    for what only looks like one (``{[]}``, a list in a set: TypeError; brackets nested too
    deep for the parser: RecursionError or MemoryError), which the keyword's check refuses."""
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError, TypeError, RecursionError, MemoryError):
        return text


def parse_env_overrides(items: Sequence[str]) -> dict[str, Any]:
    """Env keyword arguments from ``KEY=VALUE`` strings (``--env``); see [`parse_overrides`][rip_gym.envs.make.parse_overrides]
    and, for ``actuator=FILE``, [`resolve_actuator`][rip_gym.envs.make.resolve_actuator]."""
    return resolve_actuator(parse_overrides(items, "--env"))


def resolve_actuator(kwargs: Mapping[str, Any]) -> dict[str, Any]:
    """`kwargs` with an ``actuator`` entry replaced by the env keywords it sets.

    ``actuator`` is what [`get_actuator`][rip_gym.model.actuator.get_actuator] reads: a params
    file (``.json``) with an ``"actuator"`` section, or a mapping of ``action_delay``,
    ``torque_lag`` and ``sensor_delay`` (s); it sets all three (a missing key as 0).

    Raises
    ------
    ValueError
        For an actuator that `get_actuator` refuses, or one given beside any of the
        keywords it sets.
    """
    out = dict(kwargs)
    if "actuator" not in out:
        return out
    spec = out.pop("actuator")
    both = [key for key in ACTUATOR_KEYS if key in out]
    if both:
        raise ValueError(f"env keyword actuator sets {', '.join(ACTUATOR_KEYS)}, and {', '.join(both)} "
                         "is given too; allowed: actuator or those keywords, not both")  # fmt: skip
    if isinstance(spec, str) and spec == "env":
        raise ValueError("env keyword actuator='env' names the env's own actuator, which only a policy is told; "
                         "allowed for the env: a params file (.json) with an 'actuator' section or a mapping")  # fmt: skip
    try:
        out.update(get_actuator(spec))
    except ValueError as err:
        raise ValueError(f"env keyword actuator: {err}") from None
    return out


def parse_overrides(items: Sequence[str], option: str, example: str = "dt=0.004 or params.m2=0.05") -> dict[str, Any]:
    """Keyword arguments from the ``KEY=VALUE`` strings of a command-line `option`.

    Values are Python literals ([`literal`][rip_gym.envs.make.literal]) or else strings; a dotted key sets one
    entry of a mapping: ``params.m2=0.05`` overrides one model parameter,
    ``policy_kwargs.net_arch=[64, 64]`` one entry of a hyperparameter's mapping.

    Raises
    ------
    ValueError
        For an item without ``=`` (the message shows `example`), or a key set both as
        a value and as a mapping (``params=PRESET`` before ``params.NAME=VALUE``).
    """
    kwargs: dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key:
            raise ValueError(f"{option} takes KEY=VALUE (e.g. {example}), got {item!r}")
        *parents, leaf = key.split(".")
        node = kwargs
        for part in parents:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ValueError(f"{option} sets {part!r} both as a value and as a mapping: give one or the other")
        node[leaf] = literal(text)
    return kwargs


def _low_high(text: str) -> tuple[float, float] | None:
    """(low, high) of ``LOW-HIGH`` (either may be written with an exponent, ``1e-3-2e-3``), or None."""
    for at in (i for i, c in enumerate(text) if c == "-" and 0 < i < len(text) - 1):
        try:
            return float(text[:at]), float(text[at + 1 :])
        except ValueError:
            continue
    return None


def parse_randomize(items: Sequence[str]) -> dict[str, list[float]]:
    """The env's ``randomize`` mapping from ``KEY=LOW-HIGH`` strings (``--randomize``): each
    episode draws the keyword uniformly in [LOW, HIGH] from the env's generator.

    Keys: ``action_delay`` and ``torque_lag`` (s), and ``params.NAME``, a scale of the
    parameter NAME (``params.m2=0.8-1.2``: the mass × 0.8 to 1.2). The ranges are lists, as
    a run's ``config.json`` keeps them.

    Raises
    ------
    ValueError
        For an item that is not ``KEY=LOW-HIGH``, an unknown key, a key given twice, a
        bound that is not finite, or LOW > HIGH.
    """
    names = [n for n in PendulumParams.field_names() if n != "g"]
    allowed = [*RANDOMIZED_KEYWORDS, "params.NAME"]
    out: dict[str, list[float]] = {}
    for item in items:
        key, sep, text = item.partition("=")
        bounds = _low_high(text.strip()) if sep else None
        if bounds is None:
            raise ValueError(
                f"--randomize takes KEY=LOW-HIGH (e.g. action_delay=0-0.03 or params.m2=0.8-1.2), got {item!r}"
            )
        name = key.removeprefix("params.") if key.startswith("params.") else key
        if name not in (names if key.startswith("params.") else RANDOMIZED_KEYWORDS):
            raise ValueError(f"--randomize: unknown key {key!r}; allowed: {allowed}, NAME one of {names}")
        if name in out:
            raise ValueError(f"--randomize gives {key!r} twice: give each key once")
        low, high = bounds
        if not (math.isfinite(low) and math.isfinite(high)) or low > high:
            raise ValueError(f"--randomize {key}: LOW-HIGH must be finite with LOW <= HIGH, got {text!r}")
        out[name] = [low, high]
    return out


#: Standard errors either side of an identified value that `randomize_from` spans by default.
SIGMAS = 3.0


def randomize_from(path: str | pathlib.Path, sigmas: float = SIGMAS) -> dict[str, list[float]]:
    """The env's ``randomize`` ranges around an identification: ``sigmas`` standard errors either side.

    Parameters
    ----------
    path : path-like
        What ``rip-gym identify --params-out`` (or ``--json``) wrote: ``"params"`` and their
        ``"std"``, and with ``--actuator`` the ``"actuator"`` and ``"actuator_std"`` sections.
    sigmas : float
        Standard errors either side, > 0.

    Returns
    -------
    dict
        ``{NAME: [1 - sigmas·std/value, 1 + sigmas·std/value]}``, the scale of each parameter
        whose `sigmas` standard errors are below its size (an env made with ``params=path`` is
        the centre; a parameter the data did not determine that well, or near 0, is not
        drawn: a scale cannot span it), and
        ``action_delay``, ``torque_lag``: ``[value - sigmas·std, value + sigmas·std]`` (s),
        not below 0.

    Raises
    ------
    ValueError
        If the file cannot be read, has no standard errors, or `sigmas` is not positive.
    """
    sigmas = real("sigmas", sigmas, 0.0, strict=True)
    try:
        data = json.loads(pathlib.Path(path).read_text())
    except (OSError, ValueError) as err:
        raise ValueError(f"cannot read the identification {str(path)!r}: {err}") from None
    if not isinstance(data, dict) or not isinstance(data.get("std"), dict) or not isinstance(data.get("params"), dict):
        raise ValueError(f"{str(path)!r} has no 'params' with their 'std': write it with rip-gym identify --params-out")
    out: dict[str, list[float]] = {}
    for name, std in data["std"].items():
        value = data["params"].get(name)
        if std is not None and value and sigmas * abs(std) < abs(value) and name != "g":
            share = sigmas * abs(std / value)
            out[name] = [1.0 - share, 1.0 + share]
    actuator, spread = data.get("actuator") or {}, data.get("actuator_std") or {}
    for name in RANDOMIZED_KEYWORDS:
        if spread.get(name) is not None:
            out[name] = [max(actuator[name] - sigmas * spread[name], 0.0), actuator[name] + sigmas * spread[name]]
    return out


def with_randomize(env: Mapping[str, Any], randomize: Mapping[str, Any]) -> dict[str, Any]:
    """`env`'s keywords with the ranges of [`parse_randomize`][rip_gym.envs.make.parse_randomize] added to its ``randomize``.

    Raises
    ------
    ValueError
        If `env` gives ``randomize`` as a spread (not a mapping) or already sets one of the keys.
    """
    if not randomize:
        return dict(env)
    given = env.get("randomize") or {}
    if not isinstance(given, Mapping):
        raise ValueError(
            f"--env randomize={given!r} and --randomize both set randomize: give one or the other"
        )
    both = sorted(set(given) & set(randomize))
    if both:
        raise ValueError(f"--env randomize and --randomize both set {both}: give each once")
    return {**env, "randomize": {**given, **randomize}}


def merged(base: Mapping[str, Any], overrides: Mapping[str, Any]) -> dict[str, Any]:
    """`base` with `overrides` on top, a mapping in both merged entry by entry, at any depth:
    ``params.m2=0.05`` over a scenario's ``params = {Fc1 = 0}`` keeps its ``Fc1``."""
    out = dict(base)
    for key, value in overrides.items():
        both = isinstance(value, Mapping) and isinstance(out.get(key), Mapping)
        out[key] = merged(out[key], value) if both else value
    return out


def make_env(overrides: Sequence[str] = (), **kwargs: Any) -> gym.Env:
    """``gym.make`` the rip-gym env with ``KEY=VALUE`` overrides on top of `kwargs`.

    Raises
    ------
    ValueError
        For a bad keyword or value (the env's refusal, or
        [`resolve_actuator`][rip_gym.envs.make.resolve_actuator]'s), or a delay not shorter than the
        episode (``gym.make``'s ``max_episode_steps``, which the env itself does not see).
    """
    kwargs = resolve_actuator({**kwargs, **parse_env_overrides(overrides)})
    env = gym.make(rip_gym.ENV_ID, **kwargs)
    if env.spec is not None and env.spec.max_episode_steps is not None:
        env.unwrapped.sim.check_episode(env.spec.max_episode_steps)
    return env


def make_vector_env(num_envs: int, **kwargs: Any) -> gym.vector.VectorEnv:
    """The native vector env of `num_envs` rigs from the keywords of [`make_env`][rip_gym.envs.make.make_env].

    ``max_episode_steps`` defaults to the registered env's, so that sub-env i reset
    with seed s runs the episode that ``make_env(**kwargs)`` reset with seed s runs.
    """
    from rip_gym.envs.vector import RotaryInvertedPendulumVectorEnv

    kwargs = resolve_actuator(kwargs)
    kwargs.setdefault("max_episode_steps", gym.spec(rip_gym.ENV_ID).max_episode_steps)
    return RotaryInvertedPendulumVectorEnv(num_envs=num_envs, **kwargs)
