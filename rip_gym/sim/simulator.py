"""Layer 2: a batch of simulated rigs: plant, sensors, observation and reward in one compiled pass.

Both the single environment (n = 1) and the native vector environment run on a
[`Simulator`][rip_gym.sim.simulator.Simulator], so the physics and the sensing exist once. Per rig it holds the
packed plant parameters ``K[i]`` and a work row ``W[i]``, whose slots have names
(module-level integers, which numba folds into the kernels as constants):

    W_PLANT .. +3            plant state (θ1, θ2, p1, p2), unwrapped
    W_READING1, W_READING2   previous encoder readings (rad, unwrapped)
    W_ESTIMATE1, W_ESTIMATE2 velocity estimator states (rad/s)
    W_THETA1 .. W_DTHETA2    true state (θ1, θ2, θ̇1, θ̇2); STATE_SLOTS in Python
    W_TORQUE                 applied, saturated torque (N·m)
    W_REWARD                 reward of the last step
    W_TERMINATED             1.0 if the last step terminated the episode
    W_RUNAWAY                1.0 if the last step ran away (and was not taken)
    W_COUNT                  steps since the reset (with a delay, a lag or pushes on; the
                             row ends before it otherwise)
    W_ACT ..                 with a delay, lag, pushes or DFKI's applied torque on: the
                             actuator's row (``rip_gym.sim.actuator``: the episode's delay
                             and lag, its lag state, push, the ring of delayed commands and
                             the perturbation pulses)
    then                     with ``sensor_delay``, the ring of the last observations

The actuator's effects (``action_delay``, ``torque_lag``, ``pushes``, DFKI's applied torque:
``torque_response``, ``torque_noise_mode="command"``, ``perturbations``) and ``sensor_delay``
run only when one is on (a delay or lag that ``randomize`` draws counts as on): with all off
a step is the plain zero-order hold it was before.

An episode's drawn delay and lag go into its rig's actuator row at the reset, where the
kernels read them, so the configuration (``cfg``, ``icfg``, shared by every rig) and the
compiled kernels stay as they are; the ring of commands is sized for the longest delay the
draws allow. With ``history``, the kernels write the sensors' observation into a buffer of
its own and [`rip_gym.sim.history.History`][] composes the observation beside it.
"""

from __future__ import annotations

import inspect
import math
import os
from collections.abc import Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numba
import numpy as np
from gymnasium import spaces

from rip_gym.checks import REAL, is_real, real
from rip_gym.model.actuator import TORQUE_LIMIT
from rip_gym.model.angles import wrap_k
from rip_gym.model.dynamics import mass_k
from rip_gym.model.elementary import sin, sincos
from rip_gym.model.params import PendulumParams, geometry_errors, get_params, min_inertia_determinant, pack
from rip_gym.sim.actuator import (
    A_DELAY,
    A_PUSH1,
    A_PUSH_P,
    A_TAU,
    I_CHAIN,
    I_PULSES,
    PULSE,
    PUSH_DRAWS,
    VOLTAGE_LIMIT,
    WHOLE,
    actuate_k,
    actuator_config,
    actuator_slots,
    check_motor,
    check_perturbations,
    check_pushes,
    check_range,
    check_voltage_limit,
    draw_perturbations,
    episode_actuator,
    motor_gain,
    push_chance,
    reset_actuator_k,
    with_back_emf,
)
from rip_gym.sim.history import History, check_history
from rip_gym.sim.plant import VELOCITY_BOUND, check_substep, max_substep_packed, plant_step_k
from rip_gym.sim.sensors import (
    DEFAULT_WASHOUT_CUTOFF,
    ESTIMATORS,
    encoder_k,
    estimate_k,
    washout_pole,
)

__all__ = [
    "Simulator",
    "check_settings",
    "initial_state",
    "OBS_MODES",
    "RANDOMIZED_KEYWORDS",
    "observation_space",
    "observe_k",
    "reward_k",
    "reward_weight_values",
    "REWARD_WEIGHTS",
    "STATE_SLOTS",
    "W_TORQUE",
    "W_REWARD",
    "W_TERMINATED",
    "W_THETA1",
    "W_THETA2",
]

OBS_MODES = {"angles": 0, "trig": 1}
#: Default reward weights; see the environment's docstring for the formula.
REWARD_WEIGHTS = {
    "upright": 1.0,
    "arm_angle": 0.0,
    "arm_velocity": 1e-3,
    "pendulum_velocity": 1e-3,
    "torque": 1e-2,
}
#: A step that winds a joint beyond this (rad, 16 million turns) runs away too: further
#: out, float64 rounding would move a wrapped angle outside [−π, π).
ANGLE_RANGE = 1e8
#: Share of the rigs the worker thread steps: waking it takes ~40 µs here, so it gets
#: less and usually finishes first, and this thread seldom waits for a wake-up.
WORKER_SHARE = 0.4
#: From this many rigs on, a step runs as two parts on two threads.
PARALLEL_FROM = 256 if (os.cpu_count() or 1) > 1 else 1 << 62
#: Half-width of the uniform noise of the default start, hanging at rest (rad, rad/s).
START_NOISE = 0.05
#: Control periods (s) allowed: from 1 ns to 1e6 s (11.6 days), beyond any controller's
#: either way. Far shorter ones overflow 1/dt (the frame rate) and the Euler difference
#: of two readings; far longer ones the substeps dt/h_max that a refusal names.
MIN_DT, MAX_DT = 1e-9, 1e6
#: Largest |reward weight|: with |wrap θ1| <= π, speeds within ±VELOCITY_BOUND (the guard)
#: and |a| <= 1, every reward is then below 2.1e304 in magnitude, finite.
MAX_REWARD_WEIGHT = 1e300
#: Largest sensor_delay in periods: the ring keeps an observation per period.
MAX_SENSOR_PERIODS = 100_000
#: Largest integer keyword (num_envs, substeps, encoder counts): the kernels hold them as int64.
MAX_INT = int(np.iinfo(np.int64).max)

# The work row's slots (see the module docstring).
W_PLANT = 0
W_READING1, W_READING2 = 4, 5
W_ESTIMATE1, W_ESTIMATE2 = 6, 7
W_THETA1, W_THETA2, W_DTHETA1, W_DTHETA2 = 8, 9, 10, 11
W_TORQUE = 12
W_REWARD = 13
W_TERMINATED = 14
W_RUNAWAY = 15
W_COUNT = 16
W_ACT = 17
#: The true state (θ1, θ2, θ̇1, θ̇2) in a work row, for Python code.
STATE_SLOTS = slice(W_THETA1, W_DTHETA2 + 1)

# The kernels take the configuration as two arrays, since numba unboxes each argument
# on every call and the single env's step has a budget of a few microseconds:
#   cfg  = dt, torque_limit, washout pole, the REWARD_WEIGHTS in order, arm_limit,
#          torque_bias, then from C_ACT the actuator's floats (rip_gym.sim.actuator.F_*)
#   icfg = substeps, counts (arm), counts (pendulum), estimator, obs_mode, then
#          I_EFFECTS (1: a delay, lag or pushes on), I_SENSOR (sensor_delay in periods),
#          I_OBS_RING (where that ring starts in the work row), and from I_ACT the actuator's
#          ints (rip_gym.sim.actuator.I_*)
C_ACT = 10
I_EFFECTS, I_SENSOR, I_OBS_RING, I_ACT = 5, 6, 7, 8


@numba.njit(cache=True, inline="always")
def _clip(v, bound):
    return min(max(v, -bound), bound)


@numba.njit(cache=True, inline="always")
def _true_state(k, w):
    """The true state (θ1, θ2, θ̇1, θ̇2) of one rig from its plant state."""
    th1, th2, p1, p2 = w[W_PLANT], w[W_PLANT + 1], w[W_PLANT + 2], w[W_PLANT + 3]
    m11, m12, m22, _, _, _, _ = mass_k(k, th2)
    det = m11 * m22 - m12 * m12
    w[W_THETA1], w[W_THETA2] = th1, th2
    w[W_DTHETA1] = (m22 * p1 - m12 * p2) / det
    w[W_DTHETA2] = (m11 * p2 - m12 * p1) / det


@numba.njit(cache=True, inline="always")
def _sense(k, w, noise, cfg, icfg, obs, first):
    """Encoder readings, velocity estimates and observation of one rig, from its true state."""
    y1 = encoder_k(w[W_THETA1], icfg[1]) + noise[0]
    y2 = encoder_k(w[W_THETA2], icfg[2]) + noise[1]
    exact = icfg[3] == 2
    if first:
        w[W_ESTIMATE1] = w[W_DTHETA1] if exact else 0.0
        w[W_ESTIMATE2] = w[W_DTHETA2] if exact else 0.0
    else:
        w[W_ESTIMATE1] = estimate_k(y1, w[W_READING1], w[W_ESTIMATE1], w[W_DTHETA1], icfg[3], cfg[2], cfg[0])
        w[W_ESTIMATE2] = estimate_k(y2, w[W_READING2], w[W_ESTIMATE2], w[W_DTHETA2], icfg[3], cfg[2], cfg[0])
    w[W_READING1], w[W_READING2] = y1, y2
    observe_k(y1, y2, w[W_ESTIMATE1] + noise[2], w[W_ESTIMATE2] + noise[3], icfg[4], obs)


@numba.njit(cache=True, inline="always")
def observe_k(y1, y2, v1, v2, mode, obs):
    """The observation (layout `mode`, OBS_MODES' value) of the readings y (rad) and the
    velocity estimates v (rad/s, clipped to the bound), a simulated rig's or a real one's."""
    v1 = _clip(v1, VELOCITY_BOUND)
    v2 = _clip(v2, VELOCITY_BOUND)
    if mode == 0:
        obs[0], obs[1], obs[2], obs[3] = wrap_k(y1), wrap_k(y2), v1, v2
    else:
        s1, c1 = sincos(y1)
        s2, c2 = sincos(y2)
        obs[0], obs[1], obs[2], obs[3] = c1, s1, c2, s2
        obs[4], obs[5] = v1, v2


@numba.njit(cache=True, inline="always")
def _in_range(w):
    """Whether the true state is finite and within the speed and angle ranges (NaN fails every test)."""
    # & rather than `and`: no branches in the hot loop
    speeds = (abs(w[W_DTHETA1]) <= VELOCITY_BOUND) & (abs(w[W_DTHETA2]) <= VELOCITY_BOUND)
    return speeds & (abs(w[W_THETA1]) <= ANGLE_RANGE) & (abs(w[W_THETA2]) <= ANGLE_RANGE)


@numba.njit(cache=True)
def _put_back(k, w, x0, x1, x2, x3):
    """Undo a step that ran away: the plant state as it began. Not inlined: it is rare."""
    w[W_PLANT], w[W_PLANT + 1], w[W_PLANT + 2], w[W_PLANT + 3] = x0, x1, x2, x3
    _true_state(k, w)


@numba.njit(cache=True, inline="always")
def _step_one(k, w, a, noise, cfg, icfg, obs, tmp, timed):
    """Step one rig; `timed` (a constant of the caller's loop, so that the plain loop compiles
    without the branches) says whether a delay, lag or pushes are on."""
    a = min(max(a, -1.0), 1.0)
    u = a * cfg[1]
    x = w[W_PLANT : W_PLANT + 4]
    x0, x1, x2, x3 = x[0], x[1], x[2], x[3]  # put back if the step runs away
    # The disturbance acts on the arm beside the amplifier, so it is not saturated.
    if timed and icfg[I_EFFECTS]:
        count = int(w[W_COUNT])
        act, fa, ia = w[W_ACT:], cfg[C_ACT:], icfg[I_ACT:]
        applied = actuate_k(k, x, u, cfg[9], noise[4], act, fa, ia, noise[5:], cfg[0], icfg[0], count, tmp)
    else:
        plant_step_k(k, x, u + cfg[9] + noise[4], cfg[0], icfg[0], tmp)
        applied = u
    if timed:
        w[W_COUNT] += 1.0
    _true_state(k, w)
    runaway = not _in_range(w)
    if runaway:
        _put_back(k, w, x0, x1, x2, x3)
    _sense(k, w, noise, cfg, icfg, obs, False)
    if timed and icfg[I_SENSOR] > 0:
        _delay_observation_k(w, obs, icfg)
    w[W_TORQUE] = applied
    w[W_REWARD] = reward_k(cfg[3:8], w[W_THETA1], w[W_THETA2], w[W_DTHETA1], w[W_DTHETA2], a)
    w[W_TERMINATED] = 1.0 if runaway or abs(w[W_THETA1]) > cfg[8] else 0.0
    w[W_RUNAWAY] = 1.0 if runaway else 0.0


@numba.njit(cache=True, inline="always")
def reward_k(weights, th1, th2, w1, w2, a):
    """The reward of the state (θ1, θ2, θ̇1, θ̇2) and the saturated action a under the REWARD_WEIGHTS'
    values in order, `weights` (see the environment's docstring)."""
    th1 = wrap_k(th1) if weights[1] != 0.0 else 0.0
    return (
        weights[0] * sin(th2)
        - weights[1] * th1 * th1
        - weights[2] * w1 * w1
        - weights[3] * w2 * w2
        - weights[4] * a * a
    )


@numba.njit(cache=True, inline="always")
def _delay_observation_k(w, obs, icfg):
    """Keep this step's observation in the ring and put the one of I_SENSOR steps ago in `obs`.

    The ring holds I_SENSOR + 1 observations; the reset fills it with the first one, so that
    for the first steps the rig reports the reading it had at the reset.
    """
    m, start, size = icfg[I_SENSOR], icfg[I_OBS_RING], obs.shape[0]
    count = int(w[W_COUNT])
    now = start + (count % (m + 1)) * size
    then = start + ((count - m) % (m + 1)) * size
    for j in range(size):
        w[now + j] = obs[j]
    for j in range(size):
        obs[j] = w[then + j]


@numba.njit(cache=True)
def _first_bad(act):
    for i in range(act.shape[0]):
        if not np.isfinite(act[i]):
            return i
    return -1


@numba.njit(cache=True, nogil=True)
def step_serial_k(K, W, act, noise, cfg, icfg, obs):
    """Step every rig; returns the index of the first non-finite action (nothing
    stepped then), or -1. Releases the GIL, so that halves of a batch can run on two
    threads."""
    bad = _first_bad(act)
    if bad >= 0:
        return bad
    tmp = np.empty(4)
    if icfg[I_EFFECTS] or icfg[I_SENSOR]:
        for i in range(W.shape[0]):
            _step_one(K[i], W[i], act[i], noise[i], cfg, icfg, obs[i], tmp, True)
    else:
        for i in range(W.shape[0]):
            _step_one(K[i], W[i], act[i], noise[i], cfg, icfg, obs[i], tmp, False)
    return -1


@numba.njit(cache=True)
def reset_k(k, w, state, noise, cfg, icfg, obs):
    """Put one rig at rest-frame state (θ1, θ2, θ̇1, θ̇2) and take its first reading."""
    m11, m12, m22, _, _, _, _ = mass_k(k, state[1])
    w[W_PLANT], w[W_PLANT + 1] = state[0], state[1]
    w[W_PLANT + 2] = m11 * state[2] + m12 * state[3]
    w[W_PLANT + 3] = m12 * state[2] + m22 * state[3]
    w[W_TORQUE] = w[W_REWARD] = w[W_TERMINATED] = w[W_RUNAWAY] = 0.0
    if icfg[I_EFFECTS] or icfg[I_SENSOR]:
        w[W_COUNT] = 0.0
    if icfg[I_EFFECTS]:
        reset_actuator_k(w[W_ACT : icfg[I_OBS_RING]], cfg[C_ACT:], icfg[I_ACT:])
    _true_state(k, w)
    _sense(k, w, noise, cfg, icfg, obs, True)
    start, size = icfg[I_OBS_RING], obs.shape[0]
    for r in range(icfg[I_SENSOR] + 1 if icfg[I_SENSOR] > 0 else 0):
        for j in range(size):
            w[start + r * size + j] = obs[j]


def _positive(name: str, value: Any, integer: bool = False) -> float | int:
    return real(name, value, 0.0, strict=True, integer=integer, high=MAX_INT if integer else math.inf)


def _choice(name: str, value: Any, allowed: Mapping[str, int]) -> int:
    if not isinstance(value, str) or value not in allowed:
        raise ValueError(f"unknown {name} {value!r}; allowed: {list(allowed)}")
    return allowed[value]


def _encoder_counts(value: Any) -> tuple[int, int]:
    pair = value if isinstance(value, (tuple, list)) else (value, value)
    if len(pair) != 2:
        raise ValueError(f"encoder_counts must be None, an int or a pair (arm, pendulum), got {value!r}")
    return tuple(0 if c is None else _positive("encoder_counts", c, integer=True) for c in pair)


def _unknown(names: Any, allowed: Sequence[str]) -> list[Any]:
    """The entries of `names` not in `allowed` (keys of any type, so not sorted)."""
    return [n for n in names if n not in allowed]


#: Env keywords that ``randomize`` draws per episode from a [low, high] range (s), in this order.
RANDOMIZED_KEYWORDS = ("action_delay", "torque_lag")


#: Parameters that a spread alone (``randomize=0.1``) leaves: the arm's spring, 0 in every preset
#: (a scale of 0 draws nothing) and added after that spread's draws were pinned; a mapping may
#: name it.
UNSPREAD = ("Ks1",)

# Per parameter, the range of its factor and its relative spread (None for a scale range).
_Factors = dict[str, tuple[float, float, float | None]]


def _randomized(randomize: Any) -> tuple[_Factors, dict[str, tuple[float, float]]]:
    """What the `randomize` keyword draws per episode: (parameters, keywords).

    Per physical parameter, its factor's range and spread (low, high, s): a relative spread s
    is the range (1 − s, 1 + s), drawn as 1 + s·U(−1, 1); a [low, high] pair is a scale drawn
    as U(low, high), spread None. Per keyword of `RANDOMIZED_KEYWORDS`, its [low, high] (s).
    A spread alone scales every parameter but g and the arm's spring Ks1 (`UNSPREAD`).
    """
    names = [n for n in PendulumParams.field_names() if n != "g"]
    if randomize is None or randomize is False:
        return {}, {}
    if isinstance(randomize, Mapping):
        allowed = names + list(RANDOMIZED_KEYWORDS)
        unknown = _unknown(randomize, allowed)
        if unknown:
            raise ValueError(f"randomize names unknown parameter(s) {unknown}; allowed: {allowed}")
        spreads = {n: v for n, v in randomize.items() if n in names}
    elif is_real(randomize):
        randomize, spreads = {}, {n: randomize for n in names if n not in UNSPREAD}
    else:
        raise ValueError(
            f"randomize must be None, a relative spread ({REAL}) or a mapping "
            f"{{name: spread or [low, high]}}, "
            f"got {randomize!r}"
        )
    factors: dict[str, tuple[float, float, float | None]] = {}
    for n, s in spreads.items():
        if isinstance(s, (tuple, list)):
            low, high = check_range(f"randomize[{n!r}] (a scale [low, high])", s, 0.0, True)
            factors[n] = (low, high, None)
        elif real(f"randomize[{n!r}]", s, 0.0) >= 1.0:
            raise ValueError(f"randomize[{n!r}] is a relative spread and must be < 1, got {s!r}")
        elif s > 0:
            factors[n] = (1.0 - float(s), 1.0 + float(s), float(s))
    keywords = {}
    for n in (n for n in RANDOMIZED_KEYWORDS if n in randomize):
        if not isinstance(randomize[n], (tuple, list)):
            raise ValueError(f"randomize[{n!r}] must be a [low, high] pair of seconds, got {randomize[n]!r}")
        keywords[n] = check_range(f"randomize[{n!r}] (s)", randomize[n], 0.0, False)
    return factors, keywords


def reward_weight_values(weights: Any) -> list[float]:
    """The values of REWARD_WEIGHTS in order, overridden by the mapping `weights` (None: none).

    Raises
    ------
    ValueError
        For a name not in REWARD_WEIGHTS or a value that is not a number within ±MAX_REWARD_WEIGHT.
    """
    if weights is not None and not isinstance(weights, Mapping):
        raise ValueError(
            f"reward_weights must be None or a mapping {{name: weight}}; "
            f"allowed names: {list(REWARD_WEIGHTS)}"
        )
    weights = dict(weights or {})
    unknown = _unknown(weights, list(REWARD_WEIGHTS))
    if unknown:
        raise ValueError(f"unknown reward_weights name(s) {unknown}; allowed: {list(REWARD_WEIGHTS)}")
    merged = {**REWARD_WEIGHTS, **weights}
    bound = MAX_REWARD_WEIGHT
    return [real(f"reward_weights[{n!r}]", merged[n], -bound, high=bound) for n in REWARD_WEIGHTS]


#: Corners of the randomization box at which the substep bound is checked too.
SPREAD_CORNERS = 16


def _check_spread_substep(
    params: PendulumParams,
    factors: Mapping[str, tuple[float, ...]],
    h: float,
    motor: Mapping[str, float] | None,
) -> None:
    """Refuse randomized factors (``{name: (low, high, ...)}``) whose draws, with the back-EMF's
    damping of `motor` (None: none), may need a substep below `h`.

    Checked at the nominal set (by the caller) and at SPREAD_CORNERS corners of the
    box, drawn from a generator of its own (the env's stream is untouched): a sample,
    not a proof; a draw beyond it that ran away would end its episode (the guard).
    """
    if not factors:
        return
    corners = np.random.default_rng(0).choice([-1.0, 1.0], (SPREAD_CORNERS, len(factors)))
    values = params.as_dict()
    for signs in corners:
        ends = {n: values[n] * (f[1] if sign > 0 else f[0]) for sign, (n, f) in zip(signs, factors.items())}
        k = pack(with_back_emf({**values, **ends}, motor))
        if min_inertia_determinant(k) > 0 and h > (h_max := max_substep_packed(k, VELOCITY_BOUND)):
            raise ValueError(
                f"randomize can draw parameters that need an RK4 substep <= {h_max:.4g} s, but dt/substeps = "
                f"{h:.4g} s; allowed: more substeps or smaller spreads"
            )


def _check_spread_geometry(params: PendulumParams, factors: Mapping[str, tuple[float, ...]]) -> None:
    """Refuse randomized factors that can draw an impossible link (see [`geometry_errors`][rip_gym.model.params.geometry_errors])."""
    values = params.as_dict()
    ends = [{n: v * factors.get(n, (1.0, 1.0))[end] for n, v in values.items()} for end in (0, 1)]
    low = {n: min(a, b) for (n, a), b in zip(ends[0].items(), ends[1].values())}
    high = {n: max(a, b) for (n, a), b in zip(ends[0].items(), ends[1].values())}
    errors = geometry_errors(low, high)
    if errors:
        raise ValueError(
            f"randomize can draw impossible links ({'; '.join(errors)}); allowed: smaller spreads"
        )


def _drive_limit(torque_limit: Any, motor: Mapping[str, float] | None, voltage_limit: float | None) -> float:
    """The torque of action 1 (N·m): `torque_limit`, or with a motor the stall torque of the
    voltage limit, (k_t/R_m) V_limit; a ValueError for a torque_limit beside a motor."""
    limit = _positive("torque_limit", torque_limit)
    if motor is None:
        return limit
    if limit != TORQUE_LIMIT:
        raise ValueError(
            f"torque_limit={torque_limit!r} is the torque drive's; with motor the action is a voltage: "
            f"allowed: voltage_limit (V, default {VOLTAGE_LIMIT:g}) instead"
        )
    return motor_gain(motor) * voltage_limit


def _params(spec: Any) -> PendulumParams:
    """The plant's parameters, every refusal a ValueError that names the keyword."""
    try:
        return get_params(spec)
    except (TypeError, ValueError) as err:
        raise ValueError(f"params: {err}") from None


def check_settings(settings: Mapping[str, Any], also: Sequence[str] = ()) -> None:
    """Raise ValueError naming the allowed keywords (those of [`Simulator`][rip_gym.sim.simulator.Simulator] and
    `also`, the env's own) if `settings` has an unknown one.

    The envs pass their keywords through to [`Simulator`][rip_gym.sim.simulator.Simulator]; a misspelt one should
    say which exist rather than raise a bare TypeError.
    """
    allowed = list(inspect.signature(Simulator).parameters)[1:] + list(also)
    unknown = sorted(set(settings) - set(allowed))
    if unknown:
        raise ValueError(f"unknown env keyword(s) {unknown}; allowed: {allowed}")


class Simulator:
    """n independent rigs sharing one configuration (see the environment's docstring
    for the meaning of each keyword).

    Raises
    ------
    ValueError
        For an unknown keyword, or any keyword outside its allowed values; the
        message names what is allowed.
    """

    def __init__(
        self,
        num: int = 1,
        params: str | PendulumParams | Mapping[str, float] | None = "default",
        dt: float = 0.005,
        substeps: int = 2,
        torque_limit: float = TORQUE_LIMIT,
        encoder_counts: int | None | Sequence[int | None] = 1024,
        velocity_estimator: str = "washout",
        washout_cutoff: float = DEFAULT_WASHOUT_CUTOFF,
        angle_noise: float = 0.0,
        velocity_noise: float = 0.0,
        randomize: float | Mapping[str, float] | None = None,
        obs_mode: str = "trig",
        reward_weights: Mapping[str, float] | None = None,
        arm_limit: float | None = None,
        torque_bias: float = 0.0,
        torque_noise: float = 0.0,
        action_delay: float = 0.0,
        sensor_delay: float = 0.0,
        torque_lag: float = 0.0,
        pushes: Mapping[str, Any] | None = None,
        torque_response: float | None = None,
        torque_noise_mode: str = "arm",
        perturbations: Mapping[str, Any] | None = None,
        history: int | Mapping[str, int] | None = None,
        motor: str | Mapping[str, float] | None = None,
        voltage_limit: float | None = None,
    ) -> None:
        self.num = _positive("num_envs", num, integer=True)
        self.params = _params(params)
        self.motor = check_motor(motor)
        self.voltage_limit = check_voltage_limit(voltage_limit, self.motor)
        #: The parameters the plant integrates: `params`, with a motor its back-EMF's damping in Fv1
        #: (the torque-driven model of the voltage drive, whose torque per action is torque_limit).
        self.plant_params = PendulumParams(**with_back_emf(self.params.as_dict(), self.motor))
        self.dt = real("dt", dt, MIN_DT, high=MAX_DT)
        self.substeps = _positive("substeps", substeps, integer=True)
        self.max_substep = check_substep(self.plant_params, dt, self.substeps, VELOCITY_BOUND)
        self.torque_limit = _drive_limit(torque_limit, self.motor, self.voltage_limit)
        self.encoder_counts = _encoder_counts(encoder_counts)
        self.velocity_estimator = velocity_estimator
        estimator = _choice("velocity_estimator", velocity_estimator, ESTIMATORS)
        self.washout_cutoff = _positive("washout_cutoff", washout_cutoff)
        self.angle_noise = real("angle_noise", angle_noise, 0.0)
        if self.angle_noise > math.pi:  # beyond, a reading says nothing (and could wrap out of [-π, π))
            raise ValueError(
                f"angle_noise (the std of the reading's noise, rad) must be <= π, got {angle_noise!r}"
            )
        self.velocity_noise = real("velocity_noise", velocity_noise, 0.0)
        self.spreads, self.drawn = _randomized(randomize)
        _check_spread_geometry(self.params, self.spreads)
        _check_spread_substep(self.params, self.spreads, self.dt / self.substeps, self.motor)
        self.obs_mode = obs_mode
        mode = _choice("obs_mode", obs_mode, OBS_MODES)
        self.arm_limit = None if arm_limit is None else _positive("arm_limit", arm_limit)
        self.torque_bias = real("torque_bias", torque_bias)
        self.torque_noise = real("torque_noise", torque_noise, 0.0)
        self.pushes = check_pushes(pushes)
        self.perturbations = check_perturbations(perturbations)
        longest = self.drawn.get("action_delay", (0.0, 0.0))[1]
        act_floats, act_ints = actuator_config(
            self.dt, action_delay, torque_lag, self.pushes, self.torque_limit, torque_response,
            torque_noise_mode, self.perturbations, longest,
        )  # fmt: skip
        self._chain = bool(act_ints[I_CHAIN])
        if self._chain and self.drawn:
            raise ValueError(
                f"randomize draws {list(self.drawn)}, which DFKI's applied torque (torque_response, "
                "torque_noise_mode='command', perturbations) does not take; allowed: one of them"
            )
        self.action_delay, self.torque_lag = float(action_delay), float(torque_lag)
        for name in self.drawn:
            if getattr(self, name) != 0.0:
                raise ValueError(
                    f"{name} = {getattr(self, name):g} s and randomize[{name!r}] both set it; "
                    f"allowed: one of them (the episode's {name} is drawn from randomize's range)"
                )
        #: The longest action delay of an episode (s): the keyword's, or randomize's high end.
        self.longest_delay = max(self.action_delay, longest)
        self.sensor_delay, sensor_periods = _sensor_delay(sensor_delay, self.dt)
        sensed = observation_space(obs_mode)
        size = sensed.shape[0]
        commands, past = check_history(history)
        self.history = History(size, commands, past) if commands or past else None
        self.observation_space = sensed if self.history is None else self.history.space(sensed)
        on = self.action_delay > 0 or self.torque_lag > 0 or self.pushes is not None or self.drawn != {}
        effects = int(on or self._chain)
        # Without them the row holds no actuator: a narrower row is faster to step.
        obs_ring = W_ACT + actuator_slots(act_ints) if effects else W_ACT  # after the commands and pulses
        self._pulses = W_ACT + actuator_slots(act_ints) - PULSE * act_ints[I_PULSES]
        self.cfg = np.array(
            [self.dt, self.torque_limit, washout_pole(self.washout_cutoff, self.dt)]
            + reward_weight_values(reward_weights)
            + [math.inf if self.arm_limit is None else self.arm_limit, self.torque_bias]
            + act_floats
        )
        self.icfg = np.array(
            [self.substeps, *self.encoder_counts, estimator, mode, effects, sensor_periods, obs_ring, *act_ints],
            dtype=np.int64,
        )
        self.K = np.tile(self.plant_params.packed(), (self.num, 1))
        ring = (sensor_periods + 1) * size if sensor_periods else 0
        # With no effect on, the row ends before W_COUNT: as narrow as it was before them.
        self.W = np.zeros((self.num, obs_ring + ring if effects or sensor_periods else W_COUNT))
        self.obs = np.zeros((self.num, self.observation_space.shape[0]), dtype=np.float32)
        # What the sensors give, written by the kernels: the observation itself without a history.
        self._sensed = self.obs if self.history is None else np.zeros((self.num, size), dtype=np.float32)
        #: Per rig, the keywords its episode drew (``randomize``'s action_delay, torque_lag).
        self.episode_keywords: list[dict[str, float]] = [{} for _ in range(self.num)]
        # Per rig: angle noise (2, rad), velocity noise (2, rad/s), disturbance torque (N·m),
        # then the pushes' uniform draws.
        self.noise = np.zeros((self.num, 5 + PUSH_DRAWS))
        self._noise_std = np.array([self.angle_noise] * 2 + [self.velocity_noise] * 2 + [self.torque_noise])
        self._noisy = bool(self._noise_std.any())
        self._draws = self._noisy or self.pushes is not None
        #: Whether pushes or perturbations are on: the infos then report them.
        self.pushing = self.pushes is not None or self.perturbations is not None
        self._parallel = self.num >= PARALLEL_FROM
        self._check_first = self._draws or self._parallel  # see step()
        split = int(self.num * WORKER_SHARE)
        self._halves = (slice(split, self.num), slice(0, split))  # (this thread's, the worker's)
        self._pool: ThreadPoolExecutor | None = None

    def __getstate__(self) -> dict[str, Any]:
        # A thread pool neither copies nor pickles; a copy makes its own on first use.
        return {**self.__dict__, "_pool": None}

    def reset_rig(self, i: int, rng: np.random.Generator, state: Any = None) -> None:
        """Draw rig i's parameters (if randomized) and start (unless `state` is given).

        A `state` is checked before anything is drawn, so a refused one leaves `rng` as it was.
        """
        start = None if state is None else initial_state(state)
        if self.spreads:
            self.K[i] = self._draw_params(rng)
        if start is None:
            start = rng.uniform(-START_NOISE, START_NOISE, 4)
            start[1] -= np.pi / 2
        self._draw_noise(i, rng, pushes=False)
        reset_k(self.K[i], self.W[i], start, self.noise[i], self.cfg, self.icfg, self._sensed[i])
        if self.perturbations is not None:
            pulses = draw_perturbations(self.perturbations, rng)
            self.W[i, self._pulses : self.icfg[I_OBS_RING]] = pulses.ravel()
        if self.pushes is not None:
            low, high = self.pushes["rate"]
            self.W[i, W_ACT + A_PUSH_P] = push_chance(low + rng.uniform() * (high - low), self.dt)
        if self.drawn:
            drawn = {name: float(rng.uniform(*self.drawn[name])) for name in self.drawn}
            self.episode_keywords[i] = drawn
            delay, lag = (drawn.get(name, getattr(self, name)) for name in RANDOMIZED_KEYWORDS)
            self.W[i, W_ACT + A_DELAY : W_ACT + A_TAU + 1] = episode_actuator(self.dt, delay, lag)
        if self.history is not None:
            self.history.reset(self.obs, i, self._sensed[i])

    def check_episode(self, steps: int) -> None:
        """Raise ValueError if a delay is not shorter than an episode of `steps` periods."""
        length = steps * self.dt
        for name, delay in (("action_delay", self.longest_delay), ("sensor_delay", self.sensor_delay)):
            if delay >= length:
                raise ValueError(
                    f"{name} = {delay:g} s is not shorter than the episode ({steps} steps of {self.dt:g} s "
                    f"= {length:g} s); allowed: delays below the episode's length"
                )

    def push_torques(self) -> np.ndarray:
        """The mean push torques (n, 2) of the last period on the arm and the pendulum (N·m)."""
        return self.W[:, W_ACT + A_PUSH1 : W_ACT + A_PUSH1 + 2].copy()

    def step(
        self, actions: np.ndarray, rngs: Sequence[np.random.Generator], skip: np.ndarray | None = None
    ) -> None:
        """Advance every rig by dt under the normalized actions (n,), float64.

        No noise is drawn for the rigs marked in `skip` (n,) bool, which the caller is
        about to reset: their step is thrown away, and their generators must not move.
        A non-finite action raises ValueError before anything changes: the rigs and
        the generators `rngs` are left as they were.
        """
        # The kernel refuses non-finite actions before it steps; the noise is drawn
        # before the kernel runs, so with noise the actions are checked here first.
        if self._check_first:
            self._refuse_non_finite(actions, _first_bad(actions))
        if self._draws:
            for i, rng in enumerate(rngs):
                if skip is None or not skip[i]:
                    self._draw_noise(i, rng)
        if self._parallel:
            self._step_halves(actions)
        else:
            bad = step_serial_k(self.K, self.W, actions, self.noise, self.cfg, self.icfg, self._sensed)
            self._refuse_non_finite(actions, bad)
        if self.history is not None:
            self.history.advance(self.obs, actions, self._sensed)

    def _refuse_non_finite(self, actions: np.ndarray, bad: int) -> None:
        if bad >= 0:
            raise ValueError(
                f"action must be finite, in [-1, 1] (it saturates beyond), got {float(actions[bad])}"
                + (f" for sub-environment {bad}" if self.num > 1 else "")
            )

    def _step_halves(self, actions: np.ndarray) -> None:
        # One part on a worker thread, the other here. Both threads block rather than
        # spin while they wait, so a core taken by another process costs at most the
        # parallel gain (numba's OpenMP prange spun and ran 30x slower then).
        if self._pool is None:
            self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="rip-gym")
        first, second = (
            (self.K[h], self.W[h], actions[h], self.noise[h], self.cfg, self.icfg, self._sensed[h])
            for h in self._halves
        )
        other = self._pool.submit(step_serial_k, *second)
        step_serial_k(*first)
        other.result()

    def _draw_noise(self, i: int, rng: np.random.Generator, pushes: bool = True) -> None:
        if self._noisy:
            self.noise[i, :5] = rng.standard_normal(5) * self._noise_std
        if pushes and self.pushes is not None:
            self.noise[i, 5:] = rng.random(PUSH_DRAWS)

    def _draw_params(self, rng: np.random.Generator) -> np.ndarray:
        values = self.params.as_dict()
        for name, (low, high, spread) in self.spreads.items():
            values[name] *= rng.uniform(low, high) if spread is None else 1.0 + spread * rng.uniform(-1.0, 1.0)
        try:
            drawn = PendulumParams(**values)  # validated: a refusal names the spreads
            return pack(with_back_emf(drawn.as_dict(), self.motor))
        except ValueError as err:
            raise ValueError(
                f"randomize drew a non-physical parameter set ({err}); allowed: smaller spreads"
            ) from None


def _sensor_delay(delay: Any, dt: float) -> tuple[float, int]:
    """(delay in s, whole periods) of the ``sensor_delay`` keyword, or a ValueError."""
    seconds = real("sensor_delay (s)", delay, 0.0)
    periods = round(seconds / dt)
    if abs(seconds / dt - periods) > WHOLE or periods > MAX_SENSOR_PERIODS:
        raise ValueError(
            f"sensor_delay must be a whole number of periods of dt = {dt:g} s (0, {dt:g}, {2 * dt:g}, ...), "
            f"at most {MAX_SENSOR_PERIODS}; got {delay!r}"
        )
    return seconds, int(periods)


def initial_state(state: Any) -> np.ndarray:
    """A start state (θ1, θ2, θ̇1, θ̇2) as a new float64 array, or a ValueError."""
    try:
        s = np.array(state)
    except (TypeError, ValueError):  # ragged
        s = np.full(0, np.nan)
    s = s.astype(np.float64) if s.dtype.kind in "iuf" else np.full(0, np.nan)  # real numbers only
    bounds = (ANGLE_RANGE, ANGLE_RANGE, VELOCITY_BOUND, VELOCITY_BOUND)
    if s.shape != (4,) or not np.all(np.abs(s) <= bounds):  # NaN fails the comparison
        raise ValueError(
            f"options['state'] must be 4 finite numbers (theta1, theta2, dtheta1, dtheta2) in rad and "
            f"rad/s, the angles within ±{ANGLE_RANGE:g} rad and the speeds within ±{VELOCITY_BOUND:g} rad/s, "
            f"got {state!r}"
        )
    return s


def observation_space(obs_mode: str) -> spaces.Box:
    """The observation space of the layout `obs_mode` (``"angles"`` or ``"trig"``)."""
    v = VELOCITY_BOUND
    if obs_mode == "angles":
        high = np.array([np.pi, np.pi, v, v], dtype=np.float32)
    else:
        high = np.array([1, 1, 1, 1, v, v], dtype=np.float32)
    return spaces.Box(-high, high, dtype=np.float32)
