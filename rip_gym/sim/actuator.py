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

DFKI's applied torque (``torque_response``, ``torque_noise_mode="command"``,
``perturbations``): the chain of double_pendulum's simulator (``get_real_applied_u``), one
torque per period. The command u is filtered, u_f = u_prev + k (u − u_prev), where u_prev
is the torque applied the period before (after noise, the limit and the perturbation, 0
after a reset) and k the response factor (none: u_f = u; above 1 it overshoots, at 2 it
oscillates); the torque noise is added to u_f, the sum is clipped to the torque limit,
and the arm's perturbation is added after the limit. ``perturbations`` are DFKI's: sums
of full (untruncated) Gaussians a·exp(−(t − μ)²/(2σ²)) per joint, sampled at the period's
start t = k dt and held over it; on the pendulum they enter as the pushes do. They are
given as DFKI's arrays ``{"mu", "sigma", "amplitude"}`` (a list per joint), or drawn at
each reset as DFKI's ``get_random_gauss_perturbation_array`` draws them:
``{"count", "spacing", "width", "peak", "duration"}``, `count` pulses per joint whose
2·count centres are at least `spacing` s apart within `duration` s, widths and |peaks|
uniform in their ranges, signs random. The chain takes no ``action_delay``,
``torque_lag`` or ``pushes``.

The voltage drive (``motor``, ``voltage_limit``): the action is a voltage V = a·V_limit
across the motor's winding (Quanser's QUBE-Servo 2: an amplifier commanded in volts), and the
motor's torque is k_t (V − k_m θ̇1)/R_m (`MOTOR_KEYS`: R_m, k_t, k_m). Its first part,
(k_t/R_m) V, is the command of the chain above (so the torque limit is (k_t/R_m) V_limit, the
stall torque, and a delay, a lag or DFKI's filter act on the voltage); its second, the
back-EMF's −(k_t k_m/R_m) θ̇1, is a viscous damping of the arm that the plant integrates with
its own, continuously within every RK4 substep ([`with_back_emf`][rip_gym.sim.actuator.with_back_emf]):
exactly the motor's law, not a torque held over the period from the speed at its start.

The winding's inductance L_m is left out of the drive: its electrical time constant L_m/R_m
(the QUBE's 1.16 mH/8.4 Ω = 0.14 ms) is 2.8 % of the 5 ms control period and 7 % of a
2 ms one, so the current is within 3 % of its steady value 0.5 ms after each change of the
voltage, and integrating it
would make the plant stiff (an eigenvalue of −R_m/L_m = −7240/s, RK4 substeps under 0.36
ms). Its whole effect is a first-order lag of the voltage's torque, which ``torque_lag =
L_m/R_m`` adds exactly where it matters: with a control period near L_m/R_m, or to follow
the current's rise within a period (the back-EMF's own lag, at the arm's speed's time scale
of 0.2 s, stays out).

Each rig keeps its actuator state in a row of the simulator's work array; the slots
(``A_*``) are relative to the row's start, and the configuration is a float and an int
array (``F_*``, ``I_*``), built by [`actuator_config`][rip_gym.sim.actuator.actuator_config].
"""

from __future__ import annotations

import math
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
    "MOTORS",
    "MOTOR_KEYS",
    "VOLTAGE_LIMIT",
    "PUSH_DRAWS",
    "PUSH_KEYS",
    "PUSH_SPAN",
    "NOISE_MODES",
    "PERTURBATION_KEYS",
    "WHOLE",
    "actuate_k",
    "actuator_config",
    "actuator_slots",
    "back_emf_damping",
    "check_motor",
    "check_perturbations",
    "check_voltage_limit",
    "check_range",
    "commands_k",
    "episode_actuator",
    "check_pushes",
    "draw_perturbations",
    "lagged_k",
    "motor_gain",
    "push_chance",
    "reset_actuator_k",
    "with_back_emf",
]

#: Joints a push may act on ("either": drawn per push).
JOINTS = {"arm": 0, "pendulum": 1, "either": 2}
#: The keys of ``pushes``: rate (1/s), peak (N·m), width (s, the Gaussian's σ), joint, after (s).
PUSH_KEYS = ("rate", "peak", "width", "joint", "after")
#: A push lasts PUSH_SPAN widths, centred on its peak.
PUSH_SPAN = 8.0
#: Uniform numbers drawn per rig and step when pushes are on.
PUSH_DRAWS = 5
#: Where ``torque_noise`` acts: beside the amplifier on the arm (rip-gym's), or on the
#: command before the torque limit, so that it is clipped (DFKI's).
NOISE_MODES = {"arm": 0, "command": 1}
#: The keys of ``perturbations``: DFKI's arrays, or the ranges of their random draw.
PERTURBATION_KEYS = {
    "arrays": ("mu", "sigma", "amplitude"),
    "drawn": ("count", "spacing", "width", "peak", "duration"),
}
#: Largest number of perturbation pulses (both joints together): each is 4 floats of the row.
MAX_PULSES = 64
#: Largest torque_response factor: beyond 2 the filter's error grows every period.
MAX_RESPONSE = 2.0

#: The keys of a ``motor``: terminal resistance R_m (Ω), torque constant k_t (N·m/A) and
#: back-EMF constant k_m (V·s/rad).
MOTOR_KEYS = ("resistance", "torque_constant", "back_emf")
#: Motors by name: Quanser's QUBE-Servo 2 (QUBE-Servo 2 User Manual: R_m = 8.4 Ω,
#: k_t = k_m = 0.042; its winding's 1.16 mH is left out, see the module docstring).
MOTORS = {"qube-servo-2": {"resistance": 8.4, "torque_constant": 0.042, "back_emf": 0.042}}
#: The voltage drive's default limit (V): gym-brt's 3 V for the QUBE (0.015 N·m stalled,
#: 0.36 A through its winding), a third of its amplifier's recommended ±10 V.
VOLTAGE_LIMIT = 3.0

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
A_FIXED = 11  # the ring of commands follows: one per period of the longest delay, plus two; then the pulses
# The float configuration.
F_FRACTION, F_LAG, F_PEAK_LO, F_PEAK_HI, F_WIDTH_LO, F_WIDTH_HI, F_AFTER, F_RESPONSE, F_LIMIT = range(9)
# The int configuration: I_CHAIN 1 for DFKI's applied torque, I_NOISE its noise mode,
# I_PULSES its perturbation pulses (joint, μ, σ, amplitude each, after the ring).
I_DELAY, I_RING, I_JOINT, I_PUSHES, I_CHAIN, I_NOISE, I_PULSES = range(7)
#: Floats of a perturbation pulse in the row: joint (0 arm, 1 pendulum), μ (s), σ (s), amplitude (N·m).
PULSE = 4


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


def check_motor(motor: Any) -> dict[str, float] | None:
    """The ``motor`` keyword checked: None (the torque drive), a name of `MOTORS` or a mapping
    of `MOTOR_KEYS`, each a finite number > 0, as a new dict of floats.

    Raises
    ------
    ValueError
        For anything else, naming the motors and the keys allowed.
    """
    if motor is None:
        return None
    if isinstance(motor, str):
        if motor not in MOTORS:
            raise ValueError(
                f"unknown motor {motor!r}; allowed: None, one of {sorted(MOTORS)} "
                f"or a mapping of {list(MOTOR_KEYS)}"
            )
        return dict(MOTORS[motor])
    if not isinstance(motor, Mapping) or set(motor) != set(MOTOR_KEYS):
        raise ValueError(
            f"motor must be None, one of {sorted(MOTORS)} or a mapping with exactly the keys "
            f"{list(MOTOR_KEYS)} (Ω, N·m/A, V·s/rad); got {motor!r}"
        )
    return {key: real(f"motor[{key!r}]", motor[key], 0.0, strict=True) for key in MOTOR_KEYS}


def check_voltage_limit(voltage_limit: Any, motor: dict[str, float] | None) -> float | None:
    """The voltage drive's limit (V): `voltage_limit`, or `VOLTAGE_LIMIT` for None; None without a motor.

    Raises
    ------
    ValueError
        For a limit that is not a finite number > 0, or one given without a motor.
    """
    if motor is None:
        if voltage_limit is not None:
            raise ValueError(
                f"voltage_limit={voltage_limit!r} is the voltage drive's: give motor (one of {sorted(MOTORS)} "
                "or a mapping) too, or leave voltage_limit None for the torque drive (torque_limit)"
            )
        return None
    limit = VOLTAGE_LIMIT if voltage_limit is None else voltage_limit
    return real("voltage_limit (V)", limit, 0.0, strict=True)


def motor_gain(motor: Mapping[str, float]) -> float:
    """k_t/R_m: the motor's torque per volt at standstill (N·m/V)."""
    return motor["torque_constant"] / motor["resistance"]


def back_emf_damping(motor: Mapping[str, float]) -> float:
    """k_t k_m/R_m: the viscous damping of the arm by the motor's back-EMF (N·m·s/rad)."""
    return motor["torque_constant"] * motor["back_emf"] / motor["resistance"]


def with_back_emf(values: Mapping[str, float], motor: Mapping[str, float] | None) -> dict[str, float]:
    """The plant's parameter values (the fields of a
    [`PendulumParams`][rip_gym.model.params.PendulumParams]) with the back-EMF's damping of
    `motor` added to the arm's Fv1, or as they are without a motor (the torque drive)."""
    out = dict(values)
    if motor is not None:
        out["Fv1"] = out["Fv1"] + back_emf_damping(motor)
    return out


def _per_joint(name: str, value: Any, low: float, strict: bool) -> list[list[float]]:
    """A pair of lists (arm, pendulum) of numbers, each checked as `real` checks."""
    pair = isinstance(value, (tuple, list)) and len(value) == 2
    if not pair or not all(isinstance(v, (tuple, list)) for v in value):
        raise ValueError(f"perturbations[{name!r}] must be a pair of lists (arm, pendulum); got {value!r}")
    return [[real(f"perturbations[{name!r}]", v, low, strict=strict) for v in joint] for joint in value]


def check_perturbations(perturbations: Any) -> dict[str, Any] | None:
    """The ``perturbations`` keyword checked and normalized, or None for none.

    Either DFKI's arrays ``{"mu": [arm, pendulum], "sigma": ..., "amplitude": ...}``
    (lists of the pulses' centres (s), widths (s, > 0) and signed peaks (N·m) per joint),
    normalized to ``{"table": array (pulses, 4)}``; or the ranges of DFKI's random draw,
    ``{"count": pulses per joint, "spacing": s, "width": s or [low, high], "peak": N·m or
    [low, high], "duration": s}``, normalized as [`check_pushes`][rip_gym.sim.actuator.check_pushes] normalizes ranges.

    Raises
    ------
    ValueError
        For anything else: unknown or missing keys, lists of unequal lengths, more than
        `MAX_PULSES` pulses, a non-positive width, or a duration too short for the
        centres' spacing, ``duration >= (2 count + 1) spacing``.
    """
    if perturbations is None:
        return None
    keys = PERTURBATION_KEYS
    given = set(perturbations) if isinstance(perturbations, Mapping) else None
    form = next((f for f, names in keys.items() if given == set(names)), None)
    if form is None:
        raise ValueError(
            f"perturbations must be None or a mapping with exactly the keys {list(keys['arrays'])} "
            f"or {list(keys['drawn'])}; got {perturbations!r}"
        )
    if form == "arrays":
        mu = _per_joint("mu", perturbations["mu"], -math.inf, False)
        sigma = _per_joint("sigma", perturbations["sigma"], 0.0, True)
        amplitude = _per_joint("amplitude", perturbations["amplitude"], -math.inf, False)
        if not [len(j) for j in mu] == [len(j) for j in sigma] == [len(j) for j in amplitude]:
            raise ValueError(
                "perturbations' mu, sigma and amplitude must have the same lengths per joint; "
                f"got {perturbations!r}"
            )
        rows = [(j, *pulse) for j in (0, 1) for pulse in zip(mu[j], sigma[j], amplitude[j])]
        if len(rows) > MAX_PULSES:
            raise ValueError(f"perturbations has {len(rows)} pulses; allowed: at most {MAX_PULSES}")
        return {"table": np.array(rows, dtype=np.float64).reshape(-1, PULSE)}
    count = real("perturbations['count']", perturbations["count"], 1.0, integer=True, high=MAX_PULSES // 2)
    spacing = real("perturbations['spacing'] (s)", perturbations["spacing"], 0.0)
    duration = real("perturbations['duration'] (s)", perturbations["duration"], 0.0, strict=True)
    if duration < (2 * count + 1) * spacing:
        raise ValueError(
            f"perturbations' duration {duration:g} s cannot hold {2 * count} centres {spacing:g} s apart; "
            f"allowed: duration >= (2 count + 1) spacing = {(2 * count + 1) * spacing:g} s"
        )
    return {
        "count": int(count),
        "spacing": spacing,
        "duration": duration,
        "width": check_range("perturbations['width'] (s)", perturbations["width"], 0.0, True),
        "peak": check_range("perturbations['peak'] (N·m)", perturbations["peak"], 0.0, False),
    }


def draw_perturbations(perturbations: dict[str, Any], rng: np.random.Generator) -> np.ndarray:
    """The pulses (joint, μ, σ, amplitude) of an episode: the arrays given, or a draw from
    `rng` in the order of DFKI's ``get_random_gauss_perturbation_array``.

    `perturbations` is [`check_perturbations`][rip_gym.sim.actuator.check_perturbations]'s. The 2·count centres follow one
    another, each `spacing` plus a uniform share of the room left after the one before,
    and are shuffled between the joints; then the widths, then the peaks, whose magnitude
    is uniform in the peak range and whose sign is random.
    """
    if "table" in perturbations:
        return perturbations["table"]
    n, spacing = perturbations["count"], perturbations["spacing"]
    room = (perturbations["duration"] - (2 * n + 1) * spacing) / (2 * n)
    mu = np.cumsum([spacing + rng.random() * room for _ in range(2 * n)])
    rng.shuffle(mu)
    (w_lo, w_hi), (p_lo, p_hi) = perturbations["width"], perturbations["peak"]
    sigma = w_lo + rng.random((2, n)) * (w_hi - w_lo)
    amplitude = rng.uniform(-(p_hi - p_lo), p_hi - p_lo, (2, n))
    amplitude += p_lo * np.sign(amplitude)
    joints = np.repeat([0.0, 1.0], n)
    return np.column_stack([joints, mu.reshape(2, n).ravel(), sigma.ravel(), amplitude.ravel()])


def _chain(
    torque_response: Any, torque_noise_mode: Any, perturbations: dict[str, Any] | None
) -> tuple[float, int, int, int]:
    """(factor or 0 for none, chain on, noise mode, pulses) of DFKI's applied torque, checked."""
    if not isinstance(torque_noise_mode, str) or torque_noise_mode not in NOISE_MODES:
        raise ValueError(f"unknown torque_noise_mode {torque_noise_mode!r}; allowed: {list(NOISE_MODES)}")
    factor = 0.0
    if torque_response is not None:
        factor = real("torque_response (the factor k)", torque_response, 0.0, strict=True, high=MAX_RESPONSE)
    if perturbations is None:
        pulses = 0
    else:
        pulses = len(perturbations["table"]) if "table" in perturbations else 2 * perturbations["count"]
    on = torque_response is not None or NOISE_MODES[torque_noise_mode] == 1 or perturbations is not None
    return factor, int(on), NOISE_MODES[torque_noise_mode], pulses


def actuator_config(
    dt: float,
    action_delay: Any,
    torque_lag: Any,
    pushes: dict[str, Any] | None,
    torque_limit: float = math.inf,
    torque_response: Any = None,
    torque_noise_mode: Any = "arm",
    perturbations: dict[str, Any] | None = None,
    longest_delay: float = 0.0,
) -> tuple[list[float], list[int]]:
    """The float and int configuration of [`actuate_k`][rip_gym.sim.actuator.actuate_k] (``F_*``, ``I_*``).

    `pushes` is [`check_pushes`][rip_gym.sim.actuator.check_pushes]'s and `perturbations`
    [`check_perturbations`][rip_gym.sim.actuator.check_perturbations]'s; the rest is checked here.
    The ring of commands holds the longer of `action_delay` and `longest_delay` (s), the
    largest an episode may draw.

    Raises
    ------
    ValueError
        For a negative or non-finite delay or lag, a delay of more than
        `MAX_DELAY_PERIODS` periods ([`rip_gym.model.prediction`][]), a response factor
        outside (0, `MAX_RESPONSE`], an unknown noise mode, or DFKI's applied torque with a
        delay (`longest_delay` too), a lag or pushes.
    """
    delay = real("action_delay (s)", action_delay, 0.0)
    lag = real("torque_lag (s)", torque_lag, 0.0)
    m, fraction = delay_periods(delay, dt)
    longest, _ = delay_periods(max(delay, longest_delay), dt)
    factor, chain, noise_mode, pulses = _chain(torque_response, torque_noise_mode, perturbations)
    if chain and (max(delay, longest_delay) > 0 or lag > 0 or pushes is not None):
        raise ValueError(
            "torque_response, torque_noise_mode='command' and perturbations (DFKI's applied torque) take no "
            "action_delay, torque_lag or pushes; allowed: sensor_delay (DFKI's measurement delay) beside them"
        )
    p = pushes or {"peak": (0.0, 0.0), "width": (1.0, 1.0), "joint": "either", "after": 0.0}
    floats = [fraction, lag, *p["peak"], *p["width"], p["after"], factor, torque_limit]
    ints = [m, max(longest, 0) + 2, JOINTS[p["joint"]], int(pushes is not None), chain, noise_mode, pulses]
    return floats, ints


def actuator_slots(ints: list[int]) -> int:
    """The length of a rig's actuator row for the int configuration `ints`: its fixed slots,
    the ring of commands and the perturbation pulses."""
    return A_FIXED + ints[I_RING] + PULSE * ints[I_PULSES]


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
def commands_k(a, u, count, n):
    """(early, late): the commands applied before and after the period's switch, with `u` the
    command of period `count` written into the ring of actuator row `a` (`n`: its integers)."""
    m = int(a[A_DELAY])
    if m < 0:
        return u, u
    ring = n[I_RING]
    a[A_FIXED + count % ring] = u
    # Slots not yet written since the reset hold 0: no command has arrived.
    return a[A_FIXED + (count - m - 1) % ring], a[A_FIXED + (count - m) % ring]


@numba.njit(cache=True, inline="always")
def lagged_k(a, command, length, tau):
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
    torque = lagged_k(a, command, length, a[A_TAU])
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


@numba.njit(cache=True, inline="always")
def _perturbation_k(a, n, joint, t):
    """The sum of the perturbation pulses on `joint` (0.0 arm, 1.0 pendulum) at time t (N·m)."""
    total = 0.0
    first = A_FIXED + n[I_RING]
    for i in range(n[I_PULSES]):
        s = first + PULSE * i
        if a[s] == joint:
            z = (t - a[s + 1]) / a[s + 2]
            total += a[s + 3] * exp(-0.5 * z * z)
    return total


@numba.njit(cache=True)
def _applied_chain_k(k, x, u, bias, noise, a, f, n, dt, substeps, count, tmp):
    """DFKI's applied torque over one period (see the module docstring); returns it."""
    previous = a[A_LAG]
    factor = f[F_RESPONSE]
    command = previous + factor * (u - previous) if factor > 0.0 else u
    if n[I_NOISE] == 1:  # on the command, so that the limit clips it
        command += noise
        noise = 0.0
    limit = f[F_LIMIT]
    t = count * dt
    arm = _perturbation_k(a, n, 0.0, t)
    pendulum = _perturbation_k(a, n, 1.0, t)
    applied = min(max(command, -limit), limit) + arm
    a[A_LAG] = applied
    a[A_PUSH1], a[A_PUSH2] = arm, pendulum
    h = dt / substeps
    for _ in range(substeps):
        x[3] += 0.5 * pendulum * h
        plant_step_k(k, x, applied + bias + noise, h, 1, tmp)
        x[3] += 0.5 * pendulum * h
    return applied


@numba.njit(cache=True)
def actuate_k(k, x, u, bias, noise, a, f, n, draws, dt, substeps, count, tmp):
    """Advance the plant state x by dt from the command u (N·m) through the delay, the lag
    and the pushes, or DFKI's applied torque; returns the mean torque the actuator applied
    over the period.

    `bias` and `noise` are the disturbance torques on the arm, `a` the rig's actuator
    row, `f` and `n` the configuration, `draws` the step's PUSH_DRAWS uniform numbers,
    `count` the steps since the reset.
    """
    if n[I_CHAIN]:
        return _applied_chain_k(k, x, u, bias, noise, a, f, n, dt, substeps, count, tmp)
    early, late = commands_k(a, u, count, n)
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
