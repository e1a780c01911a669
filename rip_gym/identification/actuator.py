"""Layer 5, identification: the actuator between a logged command and the plant, its delay and lag, simulated as the env runs them.

A rig's log holds the command of each sample (``u[k]``, issued at ``t[k]``), not the
torque that reached the arm. What lies between is the env's actuator
([`rip_gym.sim.actuator`][]): a delay d (the torque applied in [t, t + dt) is the
command of t − d, switching inside the period when d is not whole periods) and a
first-order lag τ (the plant gets each piece's exact mean torque). The windows of
[`identify`][rip_gym.identification.fit.identify]'s stage 2 are simulated here through
that very kernel ([`actuate_k`][rip_gym.sim.actuator.actuate_k]), its command ring loaded
with the commands before each window and its lag with the state they left, so that the
fit inverts exactly what the env does.

What a record of commands and angles determines. A delay of the measurement
(``sensor_delay``) and one of the command (``action_delay``) give the same record: the
plant is time-invariant, so delaying its input by s delays its output by s. Only their
sum is determined, and it is fitted as ``action_delay``, ``sensor_delay`` written as 0.
A delay and a lag differ in how they treat fast commands (a lag attenuates them, a delay
does not); at low frequency both are a shift of the torque by the same time, so an
excitation without fast content leaves only d + τ well determined: the standard errors
of the two grow (the estimates correlate, near −1 for the default excitation); beyond
`INDISTINCT`, identify says so.
"""

from __future__ import annotations

import dataclasses
import math

import numba
import numpy as np

from rip_gym.model.dynamics import momentum_k
from rip_gym.sim.actuator import (
    A_FIXED,
    A_LAG,
    F_FRACTION,
    F_LAG,
    I_DELAY,
    I_RING,
    PUSH_DRAWS,
    actuate_k,
    actuator_config,
    commands_k,
    lagged_k,
    reset_actuator_k,
)

__all__ = [
    "ACTUATOR_SCALE",
    "ActuatorFit",
    "INDISTINCT",
    "START_DELAYS",
    "START_LAGS",
    "applied_torque",
    "config",
    "simulate_windows",
]

#: The unit (s) of the fit's actuator unknowns: a delay or lag of some milliseconds is a
#: change of order 1 in them, as a base parameter's change by its size is.
ACTUATOR_SCALE = 0.01
#: The grid of (delay, lag) pairs (s) on which the linear stage's equation error picks the
#: start of stage 2, which finds the rest.
START_DELAYS = np.arange(0.0, 0.0501, 0.005)
START_LAGS = np.arange(0.0, 0.0601, 0.01)
#: A standard error (s) of the delay or the lag above this says that the data do not tell
#: the two apart (a correlation near −1 alone does not: 8 s of the default excitation gave
#: −0.97 for a delay and a lag of 10 ms each, both within 0.1 ms). The standard errors are
#: the local curvature's, which the friction's ripples sharpen: 8 s of commands in
#: 0.1-0.25 Hz gave 0.53 and 0.63 ms for errors of 0.70 and 0.32 ms.
INDISTINCT = 5e-4


@dataclasses.dataclass(frozen=True)
class ActuatorFit:
    """The actuator identified: its delay and lag, their standard errors and correlation.

    Attributes
    ----------
    delay, lag : float
        The fitted delay (s, command to plant and measurement together) and lag (s).
    delay_std, lag_std : float
        Their standard errors (s).
    correlation : float
        Of the two estimates.
    """

    delay: float
    lag: float
    delay_std: float
    lag_std: float
    correlation: float

    @property
    def delay_lag(self) -> tuple[float, float]:
        """(delay, lag) in s."""
        return self.delay, self.lag

    @property
    def told_apart(self) -> bool:
        """Whether the data tell the delay from the lag (both standard errors within `INDISTINCT`)."""
        return max(self.delay_std, self.lag_std) <= INDISTINCT

    @property
    def total_std(self) -> float:
        """The standard error (s) of delay + lag, what the data determine best."""
        d, g = self.delay_std, self.lag_std
        variance = d * d + g * g + 2 * self.correlation * d * g  # products: IEEE-rounded on every machine
        return math.sqrt(max(variance, 0.0))

    def section(self) -> dict[str, float]:
        """The params file's ``"actuator"`` section: the delay as ``action_delay``, since a
        record does not tell ``sensor_delay`` from it (written as 0)."""
        return {"action_delay": self.delay, "torque_lag": self.lag, "sensor_delay": 0.0}

    def section_std(self) -> dict[str, float | None]:
        """The ``"actuator_std"`` section; ``sensor_delay``'s is None (not determined)."""
        return {"action_delay": self.delay_std, "torque_lag": self.lag_std, "sensor_delay": None}


def config(dt: float, delay: float, lag: float) -> tuple[np.ndarray, np.ndarray]:
    """The float and int configuration of [`actuate_k`][rip_gym.sim.actuator.actuate_k] for a
    delay and a lag (s) at a sampling period dt (s), without pushes."""
    floats, ints = actuator_config(dt, delay, lag, None)
    return np.array(floats), np.array(ints, dtype=np.int64)


@numba.njit(cache=True)
def _applied_k(u, f, n, dt, lag, mean):
    """lag[j]: the actuator's torque at the start of sample j; mean[j]: the mean torque it
    applies over [t[j], t[j + 1]); from rest at sample 0 (the reset), the commands `u`."""
    a = np.empty(A_FIXED + n[I_RING])
    reset_actuator_k(a, f, n)
    switch = f[F_FRACTION] * dt
    for j in range(u.shape[0]):
        lag[j] = a[A_LAG]
        early, late = commands_k(a, u[j], j, n)
        first = lagged_k(a, early, switch, f[F_LAG]) * switch
        mean[j] = (first + lagged_k(a, late, dt - switch, f[F_LAG]) * (dt - switch)) / dt


def applied_torque(u: np.ndarray, dt: float, delay: float, lag: float) -> tuple[np.ndarray, np.ndarray]:
    """The lag's state at each sample and the mean torque applied over each period (N·m)
    when the commands `u` (N·m, from a reset) pass a delay and a lag (s)."""
    f, n = config(dt, delay, lag)
    lagged, mean = np.empty(len(u)), np.empty(len(u))
    _applied_k(np.asarray(u, dtype=float), f, n, dt, lagged, mean)
    return lagged, mean


@numba.njit(cache=True)
def _simulate_k(k, x0, u, starts, first, lag0, length, dt, substeps, f, n, out):
    """out[w, j] = (θ1, θ2) j samples after starts[w], from the state x0[w] = (θ1, θ2, θ̇1,
    θ̇2) there, under the commands u[starts[w] + j] through the actuator: its ring holds
    the commands before the window (none before its run's first sample, first[w]), its
    lag the state lag0[w]."""
    x = np.empty(4)
    tmp = np.empty(4)
    ring = n[I_RING]
    a = np.empty(A_FIXED + ring)
    draws = np.zeros(PUSH_DRAWS)
    for w in range(starts.shape[0]):
        reset_actuator_k(a, f, n)
        a[A_LAG] = lag0[w]
        count = starts[w] - first[w]
        if n[I_DELAY] >= 0:
            for back in range(1, ring):
                c = count - back
                a[A_FIXED + c % ring] = u[first[w] + c] if c >= 0 else 0.0
        x[0], x[1] = x0[w, 0], x0[w, 1]
        x[2], x[3] = momentum_k(k, x0[w, 1], x0[w, 2], x0[w, 3])
        for j in range(length):
            out[w, j, 0], out[w, j, 1] = x[0], x[1]
            if j + 1 < length:
                actuate_k(k, x, u[starts[w] + j], 0.0, 0.0, a, f, n, draws, dt, substeps, count + j, tmp)


def simulate_windows(
    k: np.ndarray,
    x0: np.ndarray,
    u: np.ndarray,
    starts: np.ndarray,
    first: np.ndarray,
    length: int,
    dt: float,
    substeps: int,
    delay: float,
    lag: float,
) -> np.ndarray:
    """Angles (windows, length, 2) of windows simulated through a delay and a lag (s).

    Parameters
    ----------
    k : ndarray
        The plant's packed coefficients.
    x0 : (windows, 4) ndarray
        The state (θ1, θ2, θ̇1, θ̇2) at each window's start.
    u : ndarray
        The commands (N·m) of all runs, concatenated.
    starts, first : (windows,) int ndarrays
        Each window's first sample in `u`, and its run's.
    length, dt, substeps
        Samples a window, the sampling period (s) and the RK4 steps of a period.
    """
    f, n = config(dt, delay, lag)
    lag0 = np.empty(len(starts))
    for run in np.unique(first):
        stop = _run_end(first, run, len(u))
        lagged = applied_torque(u[run:stop], dt, delay, lag)[0]
        mine = first == run
        lag0[mine] = lagged[starts[mine] - run]
    out = np.empty((len(starts), length, 2))
    _simulate_k(k, x0, u, starts, first, lag0, length, dt, substeps, f, n, out)
    return out


def _run_end(first: np.ndarray, run: int, total: int) -> int:
    """Where the run that starts at sample `run` of the concatenated commands ends."""
    later = first[first > run]
    return int(later.min()) if later.size else total
