"""Seeded episodes of a registered policy, their metrics and their recordings.

Episode metrics beyond :mod:`rip_gym.evaluation.evaluate` (all from the true state)
-------------------------------------------------------------------------------------
swing-up
    An entry into the upright band |wrap(θ2 − π/2)| < :data:`~rip_gym.evaluation.evaluate.TOLERANCE`
    (0.2 rad) while the pendulum counts as down.
fall
    The pendulum counts as up from a swing-up until |wrap(θ2 − π/2)| exceeds
    :data:`FALL_ANGLE` (π/2, below horizontal); that is a fall. The two thresholds are a
    hysteresis: wobbling near the top is neither a fall nor a new swing-up, while a
    pendulum spinning through the top counts one fall and one swing-up a turn.
recovered
    Fell at least once and was swung up again afterwards.
swings
    Half-swings before the first swing-up: reversals of the pendulum's direction,
    each counted once the pendulum has come back :data:`SWING_HYSTERESIS` (0.05 rad)
    from its last extreme, so the start's noise and the input's chatter add none.
held
    :func:`rip_gym.evaluation.evaluate.swing_up_time`: upright from some time to the episode's
    end, for at least 0.5 s; that time is the time to capture.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

from rip_gym.envs.make import make_env
from rip_gym.evaluation.episodes import EpisodeResult, record
from rip_gym.evaluation.evaluate import TOLERANCE, max_abs_torque, swing_up_time, upright_error, velocity_errors
from rip_gym.policies.registry import make_policy

__all__ = [
    "DURATION",
    "EPISODE_COLUMNS",
    "FALL_ANGLE",
    "SWING_HYSTERESIS",
    "TRAJECTORY_COLUMNS",
    "Phases",
    "episode_summary",
    "phases",
    "run_policy",
    "swings_before",
    "trajectory",
    "trajectory_rows",
]

#: Episode length (s), the paper's 5 s figures.
DURATION = 5.0
#: Pendulum angle error (rad) beyond which an upright pendulum has fallen.
FALL_ANGLE = math.pi / 2
#: Return (rad) from an extreme that makes a direction reversal count as a swing.
SWING_HYSTERESIS = 0.05
#: Columns of :func:`trajectory_rows`.
TRAJECTORY_COLUMNS = ("run", "seed", "t", "theta1", "theta2", "dtheta1", "dtheta2", "u")
#: Keys of :func:`episode_summary`, the columns of per-episode CSVs.
EPISODE_COLUMNS = (
    "seed",
    "swung_up",
    "first_swing_up_time",
    "swings",
    "swing_ups",
    "falls",
    "first_fall_time",
    "recovered",
    "recovery_time",
    "held",
    "capture_time",
    "max_abs_torque",
    "top_speed",
    "velocity_error_swing",
    "velocity_error_capture",
    "estimator_restarts",
)


def run_policy(
    policy: str,
    env_kwargs: Mapping[str, Any],
    seeds: Iterable[int],
    duration: float = DURATION,
    policy_kwargs: Mapping[str, Any] | None = None,
) -> list[EpisodeResult]:
    """Seeded episodes of a registered policy on one env.

    A batched policy runs them at once on the native vector env
    (:func:`rip_gym.evaluation.episodes.record`), which gives the controllers' episodes
    of one-at-a-time runs bit for bit; each step's compute time is then the batch's
    call divided by the episodes.

    Parameters
    ----------
    policy : str
        A name of :func:`rip_gym.policies.registry.make_policy`.
    env_kwargs : mapping
        Env keywords (:func:`rip_gym.envs.make.make_env`; without ``max_episode_steps``).
    seeds : iterable of int
        One episode per seed, each reset with it.
    duration : float
        Episode length (s); ``round(duration / dt)`` steps.
    policy_kwargs : mapping or None
        Keywords of the policy's entry point.

    Returns
    -------
    list of EpisodeResult
        One per seed, in order.
    """
    kwargs = {**env_kwargs, "max_episode_steps": max(1, round(duration / env_kwargs.get("dt", 0.005)))}
    env = make_env(**kwargs)
    try:
        agent = make_policy(policy, env, **dict(policy_kwargs or {}))
        return [r for group in record(env, kwargs, agent, [int(s) for s in seeds]) for r in group]
    finally:
        env.close()


def trajectory(
    result: EpisodeResult, t_max: float | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t, states, torque) of an episode, of equal length, for plotting.

    Torque k is held from ``times[k]``, so the last state (with no torque after it)
    is dropped. `t_max` (s) keeps only ``t <= t_max``.
    """
    n = len(result.torques)
    keep = n if t_max is None else int(np.searchsorted(result.times[:n], t_max + 1e-9))
    return result.times[:keep], result.states[:keep], result.torques[:keep]


def trajectory_rows(label: str, result: EpisodeResult) -> Iterable[dict[str, Any]]:
    """Rows (run, seed, t, theta1..dtheta2 in rad and rad/s, u in N·m) of one episode."""
    for t, x, u in zip(*trajectory(result)):
        yield {
            "run": label,
            "seed": result.seed,
            "t": t,
            "theta1": x[0],
            "theta2": x[1],
            "dtheta1": x[2],
            "dtheta2": x[3],
            "u": u,
        }


# --- metrics --------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Phases:
    """Swing-ups and falls of an episode (see the module's docstring); sample indices."""

    swing_ups: tuple[int, ...]
    falls: tuple[int, ...]


def phases(errors: np.ndarray, tolerance: float = TOLERANCE, fall: float = FALL_ANGLE) -> Phases:
    """Swing-ups and falls from the pendulum's angle errors |wrap(θ2 − π/2)| (rad).

    >>> phases(np.array([3.0, 0.1, 0.5, 2.0, 0.1]))
    Phases(swing_ups=(1, 4), falls=(3,))
    """
    ups: list[int] = []
    downs: list[int] = []
    up = False
    for k, e in enumerate(np.asarray(errors, dtype=float)):
        if not up and e < tolerance:
            up = True
            ups.append(k)
        elif up and e > fall:
            up = False
            downs.append(k)
    return Phases(tuple(ups), tuple(downs))


def swings_before(theta2: np.ndarray, end: int | None = None, hysteresis: float = SWING_HYSTERESIS) -> int:
    """Direction reversals of the pendulum angle θ2 (rad, unwrapped) before sample `end`.

    A reversal counts once θ2 has come back `hysteresis` from its running extreme.

    >>> swings_before(np.array([0.0, 0.3, 0.1, -0.4, -0.38, 0.5]))
    2
    """
    x = np.asarray(theta2, dtype=float)[:end]
    count, direction, extreme = 0, 0, x[0] if x.size else 0.0
    for v in x[1:]:
        if direction == 0:  # not yet moved `hysteresis` from the start
            if abs(v - x[0]) >= hysteresis:
                direction, extreme = (1 if v > x[0] else -1), v
        elif (v - extreme) * direction > 0:
            extreme = v  # still moving the same way: a new extreme
        elif abs(v - extreme) >= hysteresis:
            count, direction, extreme = count + 1, -direction, v
    return count


def _time(result: EpisodeResult, index: int | None) -> float | None:
    return None if index is None else float(result.times[index])


def episode_summary(result: EpisodeResult) -> dict[str, Any]:
    """Per-episode metrics of the NMPC experiments, JSON-able (None where undefined).

    Keys: ``seed``, ``swung_up`` (reached the upright band), ``first_swing_up_time``,
    ``swings`` (before it; in the whole episode if never), ``swing_ups``, ``falls``, ``first_fall_time``,
    ``recovered``, ``recovery_time`` (first fall to the next swing-up),
    ``held`` and ``capture_time`` (:func:`rip_gym.evaluation.evaluate.swing_up_time`),
    ``max_abs_torque``, ``top_speed`` (|θ̇2| at the first swing-up, rad/s), and for a policy
    fed an estimator ``velocity_error_swing`` and ``velocity_error_capture``
    (:func:`rip_gym.evaluation.evaluate.velocity_errors`) and ``estimator_restarts``
    (:attr:`rip_gym.evaluation.episodes.EpisodeResult.restarts`).
    """
    p = phases(upright_error(result.states))
    first = p.swing_ups[0] if p.swing_ups else None
    first_fall = p.falls[0] if p.falls else None
    again = next((k for k in p.swing_ups if first_fall is not None and k > first_fall), None)
    capture = swing_up_time(result.times, result.states)
    return {
        "seed": result.seed,
        "swung_up": first is not None,
        "first_swing_up_time": _time(result, first),
        "swings": swings_before(result.states[:, 1], first),
        "swing_ups": len(p.swing_ups),
        "falls": len(p.falls),
        "first_fall_time": _time(result, first_fall),
        "recovered": again is not None,
        "recovery_time": None if again is None else float(result.times[again] - result.times[first_fall]),
        "held": capture is not None,
        "capture_time": capture,
        "max_abs_torque": max_abs_torque(result.torques),
        "top_speed": None if first is None else float(abs(result.states[first, 3])),
        **dict(zip(("velocity_error_swing", "velocity_error_capture"),
                   (None, None) if result.estimates is None else velocity_errors(result))),  # fmt: skip
        "estimator_restarts": result.restarts,
    }
