"""Layer 2: what lies between a command and the plant on a real rig: latency, a sluggish actuator, pushes.

``action_delay`` d (s): the torque applied in [t, t + dt) is the command of t − d. With
d = m dt + f dt (m whole periods, 0 <= f < 1) the command issued m + 1 periods ago is held
for the first f dt of a period and the one issued m periods ago for the rest, so that the
torque switches inside the period at the time it would on a rig with that latency; the
substep that holds the switch is split there. Before the first command arrives (t < d
after a reset) the applied torque is 0.

``torque_lag`` τ (s): a first-order actuator, τ u̇ = u_cmd − u, started at 0 N·m. Over a
piece of length L of a substep with the command held, the plant gets the piece's exact
mean torque, u_cmd + (u − u_cmd)(1 − e^(−L/τ))·τ/L, and u moves to
u_cmd + (u − u_cmd) e^(−L/τ): the same impulse as the continuous lag.

``pushes``: pulses of disturbance torque on the arm or the pendulum joint, as the
perturbations of DFKI's robustness benchmark: a Gaussian pulse p·exp(−(t − c)²/(2σ²))
of peak p (random sign) and width σ, cut to c ± 4σ (it has fallen to 3.4e-4 of its peak
there). A push begins at the start of a period with the chance 1 − e^(−rate·dt) (a Poisson
process of ``rate`` per second), once ``after`` seconds of the episode have passed and
while no other push is on. Peak and width are drawn per push, the rate per episode, each
uniformly within its range (a number is a range of one value). Each step draws 5 uniform
numbers from the env's generator (push or not), so the stream does not depend on the
pushes' outcome. A push on the arm adds to the motor's torque (not saturated); one on the
pendulum enters its momentum as two half impulses around each RK4 substep (Strang
splitting, second order, as the substeps).

Each rig keeps its actuator state in a row of the simulator's work array; the slots
(``A_*``) are relative to the row's start, and the configuration is a float and an int
array (``F_*``, ``I_*``), built by [`actuator_config`][rip_gym.sim.actuator.actuator_config].
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numba
import numpy as np

from rip_gym.checks import REAL, is_real, real
from rip_gym.model.elementary import exp
from rip_gym.model.prediction import WHOLE, delay_periods, lag_piece_k
from rip_gym.sim.plant import plant_step_k

__all__ = [
    "A_FIXED",
    "A_PUSH1",
    "A_PUSH_P",
    "A_PUSH_T",
    "JOINTS",
    "PUSH_DRAWS",
    "PUSH_KEYS",
    "PUSH_SPAN",
    "WHOLE",
    "actuate_k",
    "actuator_config",
    "check_range",
    "episode_actuator",
    "check_pushes",
    "push_chance",
    "reset_actuator_k",
]

#: Joints a push may act on ("either": drawn per push).
JOINTS = {"arm": 0, "pendulum": 1, "either": 2}
#: The keys of ``pushes``: rate (1/s), peak (N·m), width (s, the Gaussian's σ), joint, after (s).
PUSH_KEYS = ("rate", "peak", "width", "joint", "after")
#: A push lasts PUSH_SPAN widths, centred on its peak.
PUSH_SPAN = 8.0
#: Uniform numbers drawn per rig and step when pushes are on.
PUSH_DRAWS = 5

# Slots of a rig's actuator row.
A_LAG = 0  # the actuator's torque (N·m), with torque_lag
A_PUSH_T = 1  # time since the push began (s); < 0: none on
A_PUSH_PEAK = 2  # its signed peak (N·m)
A_PUSH_WIDTH = 3  # its σ (s)
A_PUSH_JOINT = 4  # 0 arm, 1 pendulum
A_PUSH_P = 5  # chance that a push begins in a period (from the episode's rate)
A_PUSH1, A_PUSH2 = 6, 7  # mean push torque of the last period on the arm and the pendulum (N·m)
# The episode's delay (whole periods m, -1 for none; and the fraction f) and lag τ (s): the
# configuration's, or drawn per episode (the simulator's ``randomize``), read by the kernel
# from here so that a new episode's actuator needs no new configuration.
A_DELAY, A_FRACTION, A_TAU = 8, 9, 10
A_FIXED = 11  # the ring of commands follows: one per period of the longest delay, plus two
# The float configuration.
F_FRACTION, F_LAG, F_PEAK_LO, F_PEAK_HI, F_WIDTH_LO, F_WIDTH_HI, F_AFTER = range(7)
# The int configuration.
I_DELAY, I_RING, I_JOINT, I_PUSHES = range(4)


def check_range(name: str, value: Any, low: float, strict: bool) -> tuple[float, float]:
    """A number or a [low, high] pair as (low, high), each checked as [`real`][rip_gym.checks.real] checks, low <= high.

    Raises
    ------
    ValueError
        Naming `name` and what is allowed, for anything else.
    """
    if is_real(value):
        v = real(name, value, low, strict=strict)
        return v, v
    if not isinstance(value, (tuple, list)) or len(value) != 2:
        raise ValueError(f"{name} must be {REAL} or a [low, high] pair of them; got {value!r}")
    lo, hi = (real(name, v, low, strict=strict) for v in value)
    if lo > hi:
        raise ValueError(f"{name} range [{lo:g}, {hi:g}] has its low end above its high end; allowed: low <= high")
    return lo, hi


def check_pushes(pushes: Any) -> dict[str, Any] | None:
    """The ``pushes`` keyword checked and normalized (ranges as pairs), or None for no pushes.

    Raises
    ------
    ValueError
        For anything but None or a mapping of `PUSH_KEYS` (``rate``, ``peak`` and
        ``width`` required), a negative or non-finite number, a non-positive width, a
        range whose low end exceeds its high end, or an unknown joint.
    """
    if pushes is None:
        return None
    if not isinstance(pushes, Mapping):
        raise ValueError(f"pushes must be None or a mapping with the keys {list(PUSH_KEYS)}; got {pushes!r}")
    unknown = [k for k in pushes if k not in PUSH_KEYS]
    missing = [k for k in PUSH_KEYS[:3] if k not in pushes]
    if unknown or missing:
        raise ValueError(
            f"pushes has unknown keys {unknown} and lacks {missing}; allowed: {list(PUSH_KEYS)}, "
            "rate, peak and width required"
        )
    joint = pushes.get("joint", "either")
    if not isinstance(joint, str) or joint not in JOINTS:
        raise ValueError(f"unknown pushes['joint'] {joint!r}; allowed: {list(JOINTS)}")
    return {
        "rate": check_range("pushes['rate'] (1/s)", pushes["rate"], 0.0, False),
        "peak": check_range("pushes['peak'] (N·m)", pushes["peak"], 0.0, False),
        "width": check_range("pushes['width'] (s)", pushes["width"], 0.0, True),
        "joint": joint,
        "after": real("pushes['after'] (s)", pushes.get("after", 0.0), 0.0),
    }


def actuator_config(
    dt: float, action_delay: Any, torque_lag: Any, pushes: dict[str, Any] | None, longest_delay: float = 0.0
) -> tuple[list[float], list[int]]:
    """The float and int configuration of [`actuate_k`][rip_gym.sim.actuator.actuate_k] (``F_*``, ``I_*``).

    `pushes` is [`check_pushes`][rip_gym.sim.actuator.check_pushes]'s; the delay and the lag are checked here.
    The ring of commands holds the longer of `action_delay` and `longest_delay` (s), the
    largest an episode may draw.

    Raises
    ------
    ValueError
        For a negative or non-finite delay or lag, or a delay of more than
        `MAX_DELAY_PERIODS` periods ([`rip_gym.model.prediction`][]).
    """
    delay = real("action_delay (s)", action_delay, 0.0)
    lag = real("torque_lag (s)", torque_lag, 0.0)
    m, fraction = delay_periods(delay, dt)
    longest, _ = delay_periods(max(delay, longest_delay), dt)
    p = pushes or {"peak": (0.0, 0.0), "width": (1.0, 1.0), "joint": "either", "after": 0.0}
    floats = [fraction, lag, *p["peak"], *p["width"], p["after"]]
    ints = [m, max(longest, 0) + 2, JOINTS[p["joint"]], int(pushes is not None)]
    return floats, ints


def episode_actuator(dt: float, action_delay: float, torque_lag: float) -> tuple[float, float, float]:
    """The values of an actuator row's ``A_DELAY``, ``A_FRACTION`` and ``A_TAU`` for an
    episode's delay and lag (s), as [`actuator_config`][rip_gym.sim.actuator.actuator_config] makes them of the keywords."""
    m, fraction = delay_periods(action_delay, dt)
    return float(m), fraction, torque_lag


def push_chance(rate: float, dt: float) -> float:
    """Chance that a push begins in a period of dt: 1 − e^(−rate·dt), a Poisson process's."""
    return 1.0 - float(exp(-rate * dt))


@numba.njit(cache=True)
def reset_actuator_k(a, f, n):
    """The actuator at rest, no push on, no command yet (the ring all zeros), with the
    configuration's delay and lag."""
    a[:] = 0.0
    a[A_PUSH_T] = -1.0
    a[A_DELAY], a[A_FRACTION], a[A_TAU] = n[I_DELAY], f[F_FRACTION], f[F_LAG]


@numba.njit(cache=True, inline="always")
def _commands_k(a, u, count, n):
    """(early, late): the commands applied before and after the period's switch."""
    m = int(a[A_DELAY])
    if m < 0:
        return u, u
    ring = n[I_RING]
    a[A_FIXED + count % ring] = u
    # Slots not yet written since the reset hold 0: no command has arrived.
    return a[A_FIXED + (count - m - 1) % ring], a[A_FIXED + (count - m) % ring]


@numba.njit(cache=True, inline="always")
def _lagged_k(a, command, length, tau):
    """The actuator's mean torque over a piece of `length` s, its state moved to the end."""
    mean, a[A_LAG] = lag_piece_k(a[A_LAG], command, length, tau)
    return mean


@numba.njit(cache=True, inline="always")
def _begin_push_k(a, draws, f, n, now):
    """Start a push with the chance of a period, unless one is on or it is too early."""
    if a[A_PUSH_T] >= 0.0 or now < f[F_AFTER] or draws[0] >= a[A_PUSH_P]:
        return
    a[A_PUSH_JOINT] = n[I_JOINT] if n[I_JOINT] < 2 else (0.0 if draws[1] < 0.5 else 1.0)
    sign = 1.0 if draws[2] < 0.5 else -1.0
    a[A_PUSH_PEAK] = sign * (f[F_PEAK_LO] + draws[3] * (f[F_PEAK_HI] - f[F_PEAK_LO]))
    a[A_PUSH_WIDTH] = f[F_WIDTH_LO] + draws[4] * (f[F_WIDTH_HI] - f[F_WIDTH_LO])
    a[A_PUSH_T] = 0.0


@numba.njit(cache=True, inline="always")
def _push_k(a, t):
    """The push torque (N·m) at time t into the period."""
    s = a[A_PUSH_T]
    if s < 0.0:
        return 0.0
    width = a[A_PUSH_WIDTH]
    z = (s + t) / width - 0.5 * PUSH_SPAN
    return a[A_PUSH_PEAK] * exp(-0.5 * z * z) if abs(z) <= 0.5 * PUSH_SPAN else 0.0


@numba.njit(cache=True, inline="always")
def _piece_k(k, x, command, bias, noise, a, start, length, tmp):
    """Advance x over one piece of a substep; returns the actuator's impulse over it (N·m·s)."""
    torque = _lagged_k(a, command, length, a[A_TAU])
    push = _push_k(a, start + 0.5 * length)
    arm = push if a[A_PUSH_JOINT] == 0.0 else 0.0
    pendulum = push - arm
    if pendulum != 0.0:
        x[3] += 0.5 * pendulum * length
    plant_step_k(k, x, torque + bias + noise + arm, length, 1, tmp)
    if pendulum != 0.0:
        x[3] += 0.5 * pendulum * length
    a[A_PUSH1] += arm * length
    a[A_PUSH2] += pendulum * length
    return torque * length


@numba.njit(cache=True)
def actuate_k(k, x, u, bias, noise, a, f, n, draws, dt, substeps, count, tmp):
    """Advance the plant state x by dt from the command u (N·m) through the delay, the lag
    and the pushes; returns the mean torque the actuator applied over the period.

    `bias` and `noise` are the disturbance torques on the arm, `a` the rig's actuator
    row, `f` and `n` the configuration, `draws` the step's PUSH_DRAWS uniform numbers,
    `count` the steps since the reset.
    """
    early, late = _commands_k(a, u, count, n)
    if n[I_PUSHES]:
        _begin_push_k(a, draws, f, n, count * dt)
    a[A_PUSH1] = a[A_PUSH2] = 0.0
    switch = a[A_FRACTION] * dt
    h = dt / substeps
    impulse = 0.0
    for j in range(substeps):
        t0, t1 = j * h, (j + 1) * h
        if t0 < switch < t1:  # the late command arrives inside this substep
            impulse += _piece_k(k, x, early, bias, noise, a, t0, switch - t0, tmp)
            impulse += _piece_k(k, x, late, bias, noise, a, switch, t1 - switch, tmp)
        else:
            impulse += _piece_k(k, x, early if t1 <= switch else late, bias, noise, a, t0, h, tmp)
    a[A_PUSH1] /= dt
    a[A_PUSH2] /= dt
    if a[A_PUSH_T] >= 0.0:
        a[A_PUSH_T] += dt
        if a[A_PUSH_T] >= PUSH_SPAN * a[A_PUSH_WIDTH]:
            a[A_PUSH_T] = -1.0
    if a[A_TAU] <= 0.0 and (switch <= 0.0 or early == late):  # one torque all period: say it exactly
        return late
    return impulse / dt
