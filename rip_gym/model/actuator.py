"""Layer 1: the actuator a controller is told it drives: delays and a lag, in seconds.

The env's keywords of the same names (``action_delay``, ``torque_lag``, ``sensor_delay``,
see [`rip_gym.sim.actuator`][]) make the truth; this is what a policy believes, from a
mapping a user measured or from a params file's ``"actuator"`` section, as ``rip-gym
identify`` writes it: ``{"params": {...}, "actuator": {"action_delay": 0.012, "torque_lag":
0.02, "sensor_delay": 0.0}, "actuator_std": {...}}`` (the standard errors, same keys).
"""

from __future__ import annotations

import json
import pathlib
from collections.abc import Mapping
from typing import Any

from rip_gym.checks import real

__all__ = ["ACTUATOR_KEYS", "TORQUE_LIMIT", "check_actuator", "load_actuator_file", "get_actuator"]

#: The torque (N·m) at which the paper's amplifier saturates, ±0.45 N·m: the env's, the rig's and
#: the balancer's default.
TORQUE_LIMIT = 0.45

#: The keys of an actuator, each in seconds, >= 0; a missing key is 0.
ACTUATOR_KEYS = ("action_delay", "torque_lag", "sensor_delay")


def check_actuator(actuator: Mapping[str, Any]) -> dict[str, float]:
    """Every key of `actuator` as a float, the missing ones 0.

    Raises
    ------
    ValueError
        For a key not in `ACTUATOR_KEYS`, or a value that is not a finite number >= 0
        (the message names the key, the value and what is allowed).
    """
    if not isinstance(actuator, Mapping):
        raise ValueError(f"an actuator is a mapping of {', '.join(ACTUATOR_KEYS)} (s); got {actuator!r}")
    unknown = sorted(set(actuator) - set(ACTUATOR_KEYS))
    if unknown:
        raise ValueError(f"unknown actuator key(s) {', '.join(map(repr, unknown))}; allowed: {', '.join(ACTUATOR_KEYS)}")
    return {key: float(real(f"actuator {key} (s)", actuator.get(key, 0.0), 0.0)) for key in ACTUATOR_KEYS}


def load_actuator_file(path: str | pathlib.Path) -> dict[str, float]:
    """The ``"actuator"`` section of a JSON params file, checked by [`check_actuator`][rip_gym.model.actuator.check_actuator].

    Raises
    ------
    ValueError
        If the file cannot be read, is not JSON, has no ``"actuator"`` section, or the
        section is not a valid actuator; the message names the file.
    """
    try:
        data = json.loads(pathlib.Path(path).read_text())
    except (OSError, ValueError) as err:
        raise ValueError(f"cannot read the params file {str(path)!r}: {err}") from None
    if not isinstance(data, dict) or "actuator" not in data:
        raise ValueError(f"params file {str(path)!r} has no 'actuator' section "
                         "(rip-gym identify writes one when it fits the actuator)")  # fmt: skip
    try:
        return check_actuator(data["actuator"])
    except ValueError as err:
        raise ValueError(f"params file {str(path)!r}: {err}") from None


def get_actuator(spec: str | pathlib.Path | Mapping[str, Any]) -> dict[str, float]:
    """An actuator from a mapping or a path to a params file (``.json``).

    ``"env"`` (the env's own keywords) is resolved by whoever knows the env, not here.

    Raises
    ------
    ValueError
        For anything else, as [`check_actuator`][rip_gym.model.actuator.check_actuator] and
        [`load_actuator_file`][rip_gym.model.actuator.load_actuator_file] say.
    """
    if isinstance(spec, (str, pathlib.Path)):
        if str(spec).endswith(".json"):
            return load_actuator_file(spec)
        raise ValueError(f"an actuator is a mapping of {', '.join(ACTUATOR_KEYS)} (s), a params file "
                         f"(.json) with an 'actuator' section, or 'env'; got {str(spec)!r}")  # fmt: skip
    return check_actuator(spec)
