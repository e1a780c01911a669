"""Layer 5, identification: the logging mistakes of hardware users, found before they fail the fit.

A log in other units or directions than a [`Run`][rip_gym.identification.runs.Run]'s
does not fail where it is wrong: the derivative filter refuses its cutoff, or the fit
reaches an impossible coupling or no finite residual. Checked here, each refused with
a ValueError that says what seems wrong and how to fix it:

- time in milliseconds ([`check_sampling`][rip_gym.identification.mistakes.check_sampling]): a sampling step too long for the
  derivative filter, and a thousandth of it a plausible one;
- angles in degrees, or wrapped ([`check_angles`][rip_gym.identification.mistakes.check_angles]): a step between two samples
  faster than the model's ±100 rad/s, which in radians, or unwrapped, it would not be;
- an encoder, or the torque, counting the other way ([`physical`][rip_gym.identification.mistakes.physical], [`explains`][rip_gym.identification.mistakes.explains],
  [`reversed_message`][rip_gym.identification.mistakes.reversed_message]): the linear stage's inertias, gravity and coupling have
  impossible signs under every θ2 zero the fit tries, unless one column is negated,
  and then the fit explains the torque (the fit, [`rip_gym.identification.fit`][],
  tries each).

The header's mistakes (spaces, units in the names) are
[`rip_gym.identification.runs.read_csv`][]'s.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from rip_gym.identification.base import BASE
from rip_gym.identification.regressor import lowpass
from rip_gym.identification.runs import Run
from rip_gym.sim.plant import VELOCITY_BOUND

__all__ = [
    "REVERSIBLE",
    "check_angles",
    "check_sampling",
    "explains",
    "negated",
    "physical",
    "reversed_message",
]

#: The columns whose sign a log may have the other way round.
REVERSIBLE = ("theta1", "theta2", "u")
#: Sampling steps (s) of a plausible control loop: 0.1 ms to 100 ms.
PLAUSIBLE_DT = (1e-4, 0.1)
#: Base parameters that are positive on any rig; the coupling m12_s is negative (l1 > 0).
POSITIVE = ("m11_0", "m11_90", "m22", "mgl")
#: The linear fit's error in the arm's equation, as a share of the torque's rms, below
#: which the runs show a motion that the model explains: a recorded run's is a few per
#: cent, random data's about 1, so that random data are not called reversed.
EXPLAINED = 0.5

_DIRECTIONS = (
    "The directions: θ1 grows the way a positive torque u turns the arm; θ2 goes from −π/2 (hanging) "
    "through 0 (level, pointing the way the arm's tip moves as θ1 grows) to +π/2 (upright). So from rest "
    "a positive torque turns the arm to growing θ1 and first swings the pendulum back, θ2 below −π/2 "
    '(README, "System identification").'
)
_WHAT = {
    "theta1": "θ1 seems to count the other way round (the arm's encoder reversed)",
    "theta2": "θ2 seems to count the other way round (the pendulum's encoder reversed)",
    "u": "the torque u seems to have the opposite sign (the motor or amplifier reversed)",
}
_FIX = {
    "theta1": "Negate theta1 (and theta1_dot)",
    "theta2": "Negate theta2 (and theta2_dot)",
    "u": "Negate u",
}


def check_sampling(runs: Sequence[Run], cutoff: float) -> None:
    """Raise ValueError if a run's sampling step is too long for the derivative filter's
    `cutoff` (Hz), saying whether its times seem to be in milliseconds."""
    for run in runs:
        dt = run.dt
        if cutoff < 0.5 / dt:
            continue
        fix = (
            f"is t in milliseconds? It must be in seconds: divide it by 1000 ({dt / 1000:g} s a sample)"
            if PLAUSIBLE_DT[0] <= dt / 1000 <= PLAUSIBLE_DT[1]
            else f"t must be in seconds; sample faster, or lower the cutoff below {0.5 / dt:g} Hz"
        )
        raise ValueError(
            f"{run.name}: one sample every {dt:g} s (the median step of t) is too slow for the derivative "
            f"filter's {cutoff:g} Hz cutoff; {fix}"
        )


def check_angles(runs: Sequence[Run]) -> None:
    """Raise ValueError if an angle moves faster than the model's ±100 rad/s between two
    samples, saying whether the angles seem to be in degrees or wrapped."""
    for run in runs:
        for column in ("theta1", "theta2"):
            steps = np.abs(np.diff(getattr(run, column)))
            k = int(np.argmax(steps))
            step = float(steps[k])
            if step <= VELOCITY_BOUND * run.dt:
                continue
            raise ValueError(
                f"{run.name}: {column} changes by {step:.4g} between samples {k} and {k + 1} "
                f"(t = {run.t[k]:g} to {run.t[k + 1]:g} s), {step / run.dt:.4g} rad/s if in radians, faster "
                f"than the model's ±{VELOCITY_BOUND:g} rad/s; {_angle_fix(step, run.dt)}"
            )


def _angle_fix(step: float, dt: float) -> str:
    """What a step of `step` rad in one sample of `dt` s suggests, beyond the model's speeds."""
    turns = round(step / (2 * np.pi))
    # Within 0.5 rad of whole turns: far more than the motion of one sample.
    if turns >= 1 and abs(step - 2 * np.pi * turns) < 0.5:
        return "the angles seem wrapped: they must be unwrapped (numpy.unwrap), counted over any turns"
    if np.radians(step) <= VELOCITY_BOUND * dt:
        return "are the angles in degrees? They must be in radians: multiply theta1 and theta2 by π/180"
    return "a glitch in the log? The angles must be in radians, and move within the model's speeds"


def physical(beta: np.ndarray) -> bool:
    """Whether base parameters have the signs of a rig: arm and pendulum inertias and the
    gravity torque positive, the coupling m12_s negative (l1 > 0)."""
    b = dict(zip(BASE, beta))
    return min(b[name] for name in POSITIVE) > 0 and b["m12_s"] < 0


def explains(sigma: np.ndarray, runs: Sequence[Run], cutoff: float) -> bool:
    """Whether the linear fit's equation errors `sigma` (N·m) show a motion the model
    explains (`EXPLAINED`): the arm's below that share of the torque's rms, the
    torque low-passed at `cutoff` (Hz) as the fit sees it."""
    u = np.concatenate([lowpass(r.u, r.dt, cutoff) for r in runs])
    return bool(sigma[0] < EXPLAINED * np.sqrt(np.mean(u * u)))


def _impossible(beta: np.ndarray) -> str:
    """The base parameters of `beta` with a sign no rig has, as text."""
    b = dict(zip(BASE, beta))
    wrong = [f"{name} = {b[name]:.3g}" for name in POSITIVE if b[name] <= 0]
    return ", ".join(wrong + ([f"m12_s = {b['m12_s']:.3g} > 0"] if b["m12_s"] >= 0 else []))


def negated(run: Run, column: str) -> Run:
    """`run` with `column` (one of `REVERSIBLE`) negated."""
    return dataclasses.replace(run, **{column: -getattr(run, column)})


def reversed_message(column: str, as_logged: np.ndarray) -> str:
    """The error of runs that fit a rig only with `column` negated; `as_logged` the linear
    stage's estimate without that."""
    return (
        f"{_WHAT[column]}: as logged, the runs fit no rig under any θ2 zero (the linear fit gives "
        f"{_impossible(as_logged)}); with {column} negated they do. {_FIX[column]} and identify again. "
        + _DIRECTIONS
    )
