"""The simulated hardware: torque saturation, zero-order hold, RK4 substeps, Coulomb friction.

The plant integrates the full model (viscous and Coulomb friction) over one control
period ``dt`` in ``substeps`` fixed RK4 steps, the saturated torque held.

Coulomb friction is integrated by splitting each substep: an RK4 step of the smooth
dynamics, then a friction impulse of at most ``Fc h`` on each joint, just large enough
to stop the joint if that suffices (stick) and of full size against the motion
otherwise (slip). This is the implicit (set-valued) Coulomb law used by time-stepping
contact simulators: a stuck joint stays exactly at rest until the other torques on it
exceed ``Fc``, a sliding joint never reverses under friction alone, and the scheme
neither chatters nor stiffens the step, whatever ``Fc``.
"""

from __future__ import annotations

import numba
import numpy as np

from rip_gym.discrete import rk4_k
from rip_gym.dynamics import mass_k, momenta, velocities
from rip_gym.params import PendulumParams

__all__ = ["simulate", "plant_step_k", "coulomb_impulse_k"]


@numba.njit(cache=True, inline="always")
def coulomb_impulse_k(k, x, h):
    """Apply the Coulomb friction of one substep h to x = (θ1, θ2, p1, p2), in place."""
    for j in range(2):
        fc = k[9 + 2 * j]
        if fc <= 0.0:
            continue
        m11, m12, m22, _, _, _, _ = mass_k(k, x[1])
        det = m11 * m22 - m12 * m12
        if j == 0:
            w, inv_jj = (m22 * x[2] - m12 * x[3]) / det, m22 / det
        else:
            w, inv_jj = (m11 * x[3] - m12 * x[2]) / det, m11 / det
        stop = w / inv_jj  # the momentum change that brings joint j to rest
        limit = fc * h
        if abs(stop) <= limit:
            x[2 + j] -= stop
        else:
            x[2 + j] -= limit if w > 0.0 else -limit


@numba.njit(cache=True, inline="always")
def plant_step_k(k, x, u, dt, substeps, tmp):
    """Advance x = (θ1, θ2, p1, p2) in place by dt under the held torque u (N·m)."""
    h = dt / substeps
    for _ in range(substeps):
        rk4_k(k, x, u, h, tmp)
        x[:] = tmp
        coulomb_impulse_k(k, x, h)


@numba.njit(cache=True)
def simulate_k(k, x0, u, dt, substeps, X):
    """Plant trajectory X (M+1, 4) from x0 under the torques u (M,), already saturated."""
    tmp = np.empty(4)
    X[0] = x0
    x = x0.copy()
    for t in range(u.shape[0]):
        plant_step_k(k, x, u[t], dt, substeps, tmp)
        X[t + 1] = x


def simulate(
    state0: np.ndarray, torque: np.ndarray, params: PendulumParams, dt: float, substeps: int = 4
) -> np.ndarray:
    """Simulate the plant (Coulomb friction included) under a torque sequence.

    Parameters
    ----------
    state0 : (4,) array
        Initial (θ1, θ2, θ̇1, θ̇2).
    torque : (M,) array
        Applied torques (N·m), each held for ``dt``; not saturated here.
    params : PendulumParams
        The plant's parameters.
    dt : float
        Hold period (s).
    substeps : int
        RK4 steps per period.

    Returns
    -------
    (M+1, 4) ndarray
        The states (θ1, θ2, θ̇1, θ̇2) at the period boundaries.
    """
    torque = np.ascontiguousarray(torque, dtype=float).reshape(-1)
    X = np.empty((len(torque) + 1, 4))
    simulate_k(params.packed(), momenta(state0, params), torque, float(dt), int(substeps), X)
    return velocities(X, params)
