"""Layer 1: the commands in flight: the state at the instant a command will act (a Smith predictor).

A policy told its actuator ([`rip_gym.model.actuator`][]) knows that the command it issues
at t_k acts only from t_k + d (``action_delay`` d), through a first-order lag
(``torque_lag`` τ), and that its observation is ``sensor_delay`` s periods old. It keeps
its own commands (a ring per env, `told_rows`) and predicts, with its model and those
commands, the state at t_k + d from its estimate of the state at t_{k−s}: the state its
command acts on, and the lag's torque then. The arithmetic is the simulated actuator's
([`rip_gym.sim.actuator`][], which uses `delay_periods` and `lag_piece_k` from here): with
d = m dt + f dt, period j holds the command of j − m − 1 for its first f dt and that of
j − m for the rest; each RK4 substep of dt / substeps that holds the switch is split there,
and each piece gets the lag's exact mean torque. With the env's plant and substeps, no
Coulomb friction (the controllers' model has none) and no noise, the prediction is the
env's own state at t_k + d to rounding (``tests/test_prediction.py``).

The command a policy keeps is the torque the env applies: its normalized action rounded
to float32 as the env receives it, clipped to [−1, 1], times the torque limit.

Per-env rows ``(hist, counts, ats, lags)``: the ring of commands (n, R), the commands
issued since the episode's start (n,), the period ``at`` whose start the lag's state
refers to (n,) and that state (n,, N·m); constants ``(tc, ti)``: ``tc = (dt, f, τ,
torque limit)``, ``ti = (m, s, substeps, R)``, from [`told_config`][rip_gym.model.prediction.told_config].
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numba
import numpy as np

from rip_gym.model.discrete import rk4_k
from rip_gym.model.dynamics import momentum_k, velocity_k
from rip_gym.model.elementary import exp

__all__ = [
    "MAX_DELAY_PERIODS",
    "WHOLE",
    "delay_periods",
    "lag_piece_k",
    "told_applied_batch_k",
    "told_batch_k",
    "told_config",
    "told_predict_row_k",
    "told_push_batch_k",
    "told_rows",
]

#: Largest delay in periods: the command ring is one float per period.
MAX_DELAY_PERIODS = 1_000_000
#: A delay within this share of a period of a whole number of periods is that number: 0.015 s
#: at dt = 5 ms is 2.9999999999999996 periods in floats, and means 3.
WHOLE = 1e-9


def delay_periods(action_delay: float, dt: float) -> tuple[int, float]:
    """(m, f): the delay as m whole periods and a fraction f of one (-1, 0.0 for none).

    Raises
    ------
    ValueError
        For a delay of more than `MAX_DELAY_PERIODS` periods.
    """
    if action_delay == 0.0:
        return -1, 0.0
    periods = action_delay / dt
    if periods > MAX_DELAY_PERIODS:
        raise ValueError(
            f"action_delay = {action_delay:g} s is {periods:.4g} periods of dt = {dt:g} s; "
            f"allowed: at most {MAX_DELAY_PERIODS} periods"
        )
    whole = round(periods)
    if abs(periods - whole) <= WHOLE:
        return whole, 0.0
    return math.floor(periods), periods - math.floor(periods)


@numba.njit(cache=True, inline="always")
def lag_piece_k(u, command, length, tau):
    """(mean torque, end torque) of the lag from torque u under `command` held for `length` s.

    τ u̇ = command − u: the mean is command + (u − command)(1 − e^(−L/τ))·τ/L, the end
    command + (u − command) e^(−L/τ); without a lag (τ <= 0) the command itself.
    """
    if tau <= 0.0:
        return command, u
    x = length / tau
    e = exp(-x)
    # (1 − e^(−x))/x, by its series where the subtraction would cancel
    g = 1.0 - x * (0.5 - x * (1.0 / 6.0 - x * (1.0 / 24.0 - x / 120.0))) if x < 1e-2 else (1.0 - e) / x
    return command + (u - command) * g, command + (u - command) * e


@numba.njit(cache=True, inline="always")
def _piece_k(k, x, lag, command, length, tau, move, tmp):
    """One piece of a substep: the lag's state at its end; x moved over it if `move`."""
    mean, lag = lag_piece_k(lag, command, length, tau)
    if move:
        rk4_k(k, x, mean, length, tmp)
        x[:] = tmp
    return lag


@numba.njit(cache=True)
def _period_k(k, x, lag, early, late, switch, end, h, substeps, tau, move, tmp):
    """The first `end` s of a period (the switch at `switch`), as the simulated actuator runs it."""
    for j in range(substeps):
        t0, t1 = j * h, (j + 1) * h
        if t0 >= end:
            break
        if t0 < switch < t1:  # the late command arrives inside this substep
            lag = _piece_k(k, x, lag, early, switch - t0, tau, move, tmp)
            if switch >= end:
                break
            lag = _piece_k(k, x, lag, late, t1 - switch, tau, move, tmp)
        else:
            lag = _piece_k(k, x, lag, early if t1 <= switch else late, h, tau, move, tmp)
    return lag


@numba.njit(cache=True, inline="always")
def _command_k(hist, j, ring):
    """The command issued at sample j (0 N·m before the first: nothing has arrived)."""
    return hist[j % ring] if j >= 0 else 0.0


@numba.njit(cache=True)
def _advance_k(tc, ti, rows, i):
    """Bring env i's lag state up to the instant of its estimate, t_{k−s} (t_0 until then)."""
    hist, counts, ats, lags = rows
    m, ring = ti[0], ti[3]
    dt, switch, tau = tc[0], tc[1] * tc[0], tc[2]
    h = dt / ti[2]
    start = max(counts[i] - ti[1], 0)
    none = np.empty(0)
    while ats[i] < start:
        j = ats[i]
        early, late = _command_k(hist[i], j - m - 1, ring), _command_k(hist[i], j - m, ring)
        lags[i] = _period_k(none, none, lags[i], early, late, switch, dt, h, ti[2], tau, False, none)
        ats[i] += 1


@numba.njit(cache=True)
def told_predict_row_k(k, tc, ti, rows, i, state, out, tmp):
    """Env i's state (θ1, θ2, θ̇1, θ̇2) at the instant its next command acts, into out[:4],
    from its estimate `state` of t_{k−s}; out[4] gets the lag's torque (N·m) then."""
    _advance_k(tc, ti, rows, i)
    hist, counts, ats, lags = rows
    m, ring = ti[0], ti[3]
    dt, switch, tau = tc[0], tc[1] * tc[0], tc[2]
    h = dt / ti[2]
    x = np.empty(4)
    x[0], x[1] = state[0], state[1]
    x[2], x[3] = momentum_k(k, state[1], state[2], state[3])
    lag = lags[i]
    now = counts[i]
    for j in range(ats[i], now + m):
        early, late = _command_k(hist[i], j - m - 1, ring), _command_k(hist[i], j - m, ring)
        lag = _period_k(k, x, lag, early, late, switch, dt, h, ti[2], tau, True, tmp)
    # the period in which the command arrives, up to its arrival
    last = _command_k(hist[i], now - 1, ring)
    lag = _period_k(k, x, lag, last, 0.0, switch, switch, h, ti[2], tau, True, tmp)
    out[0], out[1] = x[0], x[1]
    out[2], out[3] = velocity_k(k, x[1], x[2], x[3])
    out[4] = lag


@numba.njit(cache=True)
def _reset_row_k(rows, i):
    hist, counts, ats, lags = rows
    hist[i, :] = 0.0
    counts[i] = 0
    ats[i] = 0
    lags[i] = 0.0


@numba.njit(cache=True, nogil=True)
def told_batch_k(k, tc, ti, rows, states, starts, out):
    """`told_predict_row_k` for every env of a batch (n, 4) into out (n, 5); those in `starts` forget first."""
    tmp = np.empty(4)
    for i in range(states.shape[0]):
        if starts[i]:
            _reset_row_k(rows, i)
        told_predict_row_k(k, tc, ti, rows, i, states[i], out[i], tmp)


@numba.njit(cache=True, nogil=True)
def told_push_batch_k(tc, ti, rows, torques):
    """Keep each env's command (N·m) as the env will apply it: float32 of torque / limit, clipped, × limit."""
    hist, counts, _, _ = rows
    limit, ring = tc[3], ti[3]
    for i in range(torques.shape[0]):
        a = float(np.float32(torques[i] / limit))
        hist[i, counts[i] % ring] = min(max(a, -1.0), 1.0) * limit
        counts[i] += 1


@numba.njit(cache=True, nogil=True)
def told_applied_batch_k(tc, ti, rows, out):
    """out[i]: the mean torque (N·m) env i's plant holds over the period that starts at its
    estimate's instant, t_{k−s} to t_{k−s+1}, from the commands kept so far: what an
    estimator's model of the plant is to be given (0 before the first). Called once after
    each push, it carries each row's lag state to that period's end (by the next sample the
    period's early command has left the ring)."""
    hist, counts, _, lags = rows
    m, ring = ti[0], ti[3]
    dt, switch, tau = tc[0], tc[1] * tc[0], tc[2]
    for i in range(out.shape[0]):
        j = counts[i] - 1 - ti[1]
        if j < 0:  # the estimate is still of the start: nothing has acted
            out[i] = 0.0
            continue
        early, late = _command_k(hist[i], j - m - 1, ring), _command_k(hist[i], j - m, ring)
        first, lag = lag_piece_k(lags[i], early, switch, tau)
        rest, lags[i] = lag_piece_k(lag, late, dt - switch, tau)
        out[i] = (first * switch + rest * (dt - switch)) / dt


def told_config(
    actuator: Mapping[str, float], dt: float, substeps: int, torque_limit: float
) -> tuple[np.ndarray, np.ndarray]:
    """The constants ``(tc, ti)`` of a told actuator (`ACTUATOR_KEYS` of [`rip_gym.model.actuator`][], checked there).

    Raises
    ------
    ValueError
        For a delay beyond `MAX_DELAY_PERIODS` periods, or a sensor delay that is not a
        whole number of periods of `dt` (the env's rule).
    """
    m, f = delay_periods(actuator["action_delay"], dt)
    periods = actuator["sensor_delay"] / dt
    s = round(periods)
    if abs(periods - s) > WHOLE:
        raise ValueError(
            f"actuator sensor_delay must be a whole number of periods of dt = {dt:g} s "
            f"(0, {dt:g}, {2 * dt:g}, ...); got {actuator['sensor_delay']!r}"
        )
    m = max(m, 0)
    tc = np.array([dt, f, actuator["torque_lag"], torque_limit])
    # the ring holds the commands from k − s − m − 1 on, and this sample's
    ti = np.array([m, s, substeps, s + m + 2], dtype=np.int64)
    return tc, ti


def told_rows(ti: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Fresh rows of n envs for the constants `ti` (nothing issued yet)."""
    return np.zeros((n, int(ti[3]))), np.zeros(n, dtype=np.int64), np.zeros(n, dtype=np.int64), np.zeros(n)
