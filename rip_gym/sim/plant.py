"""Layer 2: the simulated hardware: torque saturation, zero-order hold, RK4 substeps, Coulomb friction.

The plant integrates the full model (viscous and Coulomb friction) over one control
period ``dt`` in ``substeps`` fixed RK4 steps, the saturated torque held.

A negative friction coefficient (DFKI's model criterion sweeps them) is a torque along
the motion: negative damping, or |Fc| driving a moving joint on; a joint at rest with
Fc < 0 is never held.

Coulomb friction is integrated by splitting each substep: an RK4 step of the smooth
dynamics, then a friction impulse of at most ``Fc h`` on each joint, just large enough
to stop the joint if that suffices (stick) and of full size against the motion
otherwise (slip). This is the implicit (set-valued) Coulomb law used by time-stepping
contact simulators: a stuck joint stays exactly at rest until the other torques on it
exceed ``Fc``, a sliding joint never reverses under friction alone, and the scheme
neither chatters nor stiffens the step, whatever ``Fc``.

The substep h = dt/substeps must keep RK4 stable and accurate: [`max_substep`][rip_gym.sim.plant.max_substep]
gives the largest allowed for a parameter set, from the fastest eigenvalue of the
linearization over every pendulum angle and the speed range (see there).

A joint that is at rest when a substep begins (speed below `REST_SPEED`) and
would stick is held: the substep is integrated with that joint locked (its speed zero,
its angle unchanged), so that it neither creeps by the ½ (u/m) h² of the smooth step
nor kicks the other joint through the inertia coupling.
"""

from __future__ import annotations

import functools
import math

import numba
import numpy as np

from rip_gym.model.discrete import rk4_k
from rip_gym.model.dynamics import SPRING, mass_k, momenta, rhs_jacobian_k, velocities
from rip_gym.model.elementary import cos
from rip_gym.model.params import PendulumParams

__all__ = [
    "simulate",
    "plant_step_k",
    "coulomb_impulse_k",
    "VELOCITY_BOUND",
    "check_substep",
    "max_substep",
    "max_substep_packed",
    "REST_SPEED",
    "RK4_HALF_DISC",
    "SUBSTEP_MARGIN",
]

#: Radius of the largest half-disc of the left half-plane inside RK4's stability region
#: |1 + z + z²/2 + z³/6 + z⁴/24| <= 1: its boundary is nearest to 0 at 123° (2.6155),
#: against 2.785 on the negative real axis and 2.828 on the imaginary one.
RK4_HALF_DISC = 2.6155
#: Factor to spare against RK4's stability limit.
SUBSTEP_MARGIN = 2.0
#: Velocity estimates are clipped to ±VELOCITY_BOUND (rad/s) in the observation. It is
#: also the speed range of the plant: the substep bound holds up to it, and a step that
#: leaves it runs away (see RotaryInvertedPendulumEnv's docstring).
VELOCITY_BOUND = 100.0
#: Grid of the pendulum angle over which [`max_substep`][rip_gym.sim.plant.max_substep] takes the fastest eigenvalue.
_ANGLES = 48

#: A joint with Coulomb friction slower than this (rad/s) at the start of a substep is
#: at rest, and is held for the substep if its friction can hold it.
REST_SPEED = 1e-9


@numba.njit(cache=True, inline="always")
def _speed_and_stop_k(k, x, j):
    """Speed of joint j and the momentum change p_j -= stop that brings it to rest."""
    m11, m12, m22, _, _, _, _ = mass_k(k, x[1])
    det = m11 * m22 - m12 * m12
    if j == 0:
        w, inv_jj = (m22 * x[2] - m12 * x[3]) / det, m22 / det
    else:
        w, inv_jj = (m11 * x[3] - m12 * x[2]) / det, m11 / det
    return w, w / inv_jj


@numba.njit(cache=True, inline="always")
def coulomb_impulse_k(k, x, h):
    """Apply the Coulomb friction of one substep h to x = (θ1, θ2, p1, p2), in place."""
    for j in range(2):
        fc = k[9 + 2 * j]
        if fc == 0.0:
            continue
        w, stop = _speed_and_stop_k(k, x, j)
        limit = fc * h
        if abs(stop) <= limit:
            x[2 + j] -= stop
        elif w != 0.0:  # a negative Fc drives a moving joint on and leaves one at rest
            x[2 + j] -= limit if w > 0.0 else -limit


@numba.njit(cache=True, inline="always")
def _rk4_joint_k(th, p, m, force, gravity, spring, damping, h):
    """RK4 step h of one joint alone: θ̇ = p/m, ṗ = force + gravity cos θ − spring θ − damping p/m."""
    a1, b1 = p / m, force + gravity * cos(th) - spring * th - damping * p / m
    t2, q2 = th + 0.5 * h * a1, p + 0.5 * h * b1
    a2, b2 = q2 / m, force + gravity * cos(t2) - spring * t2 - damping * q2 / m
    t3, q3 = th + 0.5 * h * a2, p + 0.5 * h * b2
    a3, b3 = q3 / m, force + gravity * cos(t3) - spring * t3 - damping * q3 / m
    t4, q4 = th + h * a3, p + h * b3
    a4, b4 = q4 / m, force + gravity * cos(t4) - spring * t4 - damping * q4 / m
    return th + h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4), p + h / 6.0 * (b1 + 2.0 * b2 + 2.0 * b3 + b4)


@numba.njit(cache=True, inline="always")
def _coulomb_joint_k(p, limit):
    """A joint's momentum after a Coulomb impulse of at most `limit` (stick or slip)."""
    if abs(p) <= limit:
        return 0.0
    if p == 0.0:  # a negative limit (Fc < 0) leaves a joint at rest so
        return p
    return p - limit if p > 0.0 else p + limit


@numba.njit(cache=True, inline="always")
def _locked_step_k(k, x, u, h, lock0, lock1):
    """One RK4 substep h of x, in place, with joint 0 and/or joint 1 held at rest.

    With joint j held (w_j = 0) the other joint o moves alone, with inertia m_oo and
    p_o = m_oo w_o; the held joint's momentum is then p_j = m_jo w_o. The free
    joint's Coulomb impulse acts on that one-joint system.
    """
    if lock0 and lock1:
        x[2] = 0.0
        x[3] = 0.0
    elif lock0:  # arm held: the pendulum swings alone
        m22 = k[6]
        th, p = _rk4_joint_k(x[1], x[3], m22, 0.0, -k[7], 0.0, k[10], h)
        p = _coulomb_joint_k(p, k[11] * h)
        x[1], x[3] = th, p
        x[2] = mass_k(k, th)[1] * p / m22
    else:  # pendulum held: the arm turns alone with m11(θ2) fixed
        m11, m12, _, _, _, _, _ = mass_k(k, x[1])
        th, p = _rk4_joint_k(x[0], x[2], m11, u, 0.0, k[SPRING], k[8], h)
        p = _coulomb_joint_k(p, k[9] * h)
        x[0], x[2] = th, p
        x[3] = m12 * p / m11


@numba.njit(cache=True, inline="always")
def plant_step_k(k, x, u, dt, substeps, tmp):
    """Advance x = (θ1, θ2, p1, p2) in place by dt under the held torque u (N·m)."""
    h = dt / substeps
    for _ in range(substeps):
        # A joint at rest stays held if the trial step's friction impulse would stop it;
        # the speeds are computed only for joints with Coulomb friction (most steps skip).
        rest0 = k[9] > 0.0 and abs(_speed_and_stop_k(k, x, 0)[0]) <= REST_SPEED
        rest1 = k[11] > 0.0 and abs(_speed_and_stop_k(k, x, 1)[0]) <= REST_SPEED
        rk4_k(k, x, u, h, tmp)
        lock0 = rest0 and abs(_speed_and_stop_k(k, tmp, 0)[1]) <= k[9] * h
        lock1 = rest1 and abs(_speed_and_stop_k(k, tmp, 1)[1]) <= k[11] * h
        if lock0 or lock1:
            _locked_step_k(k, x, u, h, lock0, lock1)
        else:
            x[:] = tmp
            coulomb_impulse_k(k, x, h)


@numba.njit(cache=True)
def _jacobians_k(k, speed, J):
    """J[i] = ∂ẋ/∂x over θ2 on a grid of _ANGLES and both speeds in {−speed, 0, speed}."""
    f = np.empty(4)
    i = 0
    for a in range(_ANGLES):
        th2 = 2.0 * np.pi * a / _ANGLES
        m11, m12, m22, _, _, _, _ = mass_k(k, th2)
        for w1 in (-speed, 0.0, speed):
            for w2 in (-speed, 0.0, speed):
                rhs_jacobian_k(k, 0.0, th2, m11 * w1 + m12 * w2, m12 * w1 + m22 * w2, 0.0, f, J[i])
                i += 1


def max_substep(params: PendulumParams, speed: float) -> float:
    """Largest RK4 substep (s) for the plant `params` at joint speeds up to `speed` (rad/s).

    h_max = RK4_HALF_DISC / (SUBSTEP_MARGIN · ρ), ρ the largest |λ| of the
    linearization ∂ẋ/∂x (in the integrated coordinates θ, p; input and Coulomb
    friction do not enter it) over θ2 on a grid of 48 angles and (θ̇1, θ̇2) in
    {−speed, 0, speed}². Every hλ then lies within half of RK4's stability region,
    and the fastest growing modes (upright gravity, fast spin) are followed to about
    1% a substep (|hλ| <= 1.31: RK4's amplification against e^{hλ}). ρ grows about
    linearly with the speed (Coriolis terms): for the default set 19/s at rest and
    253/s at 100 rad/s, where it sits at the speed corners, so the corners and a
    coarse angle grid find it (a 360 × 21² grid agrees to 0.02%).
    """
    return max_substep_packed(params.packed(), speed)


def max_substep_packed(packed: np.ndarray, speed: float) -> float:
    """[`max_substep`][rip_gym.sim.plant.max_substep] of a packed parameter vector (13,)."""
    return _max_substep(tuple(packed.tolist()), float(speed))


@functools.lru_cache(maxsize=256)
def _max_substep(packed: tuple[float, ...], speed: float) -> float:
    J = np.empty((_ANGLES * 9, 4, 4))
    _jacobians_k(np.array(packed), speed, J)
    # portable: it only bounds the substep a user may ask for
    rho = np.abs(np.linalg.eigvals(J)).max()
    return RK4_HALF_DISC / (SUBSTEP_MARGIN * rho)


def check_substep(params: PendulumParams, dt: float, substeps: int, speed: float) -> float:
    """The largest allowed RK4 substep ([`max_substep`][rip_gym.sim.plant.max_substep] at `speed`); a ValueError naming
    it and the substeps needed if dt/substeps exceeds it."""
    h_max = max_substep(params, speed)
    if dt / substeps > h_max:
        raise ValueError(
            f"the RK4 substep dt/substeps = {dt:g}/{substeps} = {dt / substeps:.4g} s is longer than "
            f"the largest allowed, {h_max:.4g} s for these params (RK4 stable with a factor "
            f"{SUBSTEP_MARGIN:g} to spare at speeds up to {speed:g} rad/s); "
            f"allowed: substeps >= {math.ceil(dt / h_max)} for dt={dt:g}"
        )
    return h_max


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
    state0: np.ndarray, torque: np.ndarray, params: PendulumParams, dt: float, substeps: int = 2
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

    Raises
    ------
    ValueError
        If dt/substeps exceeds the RK4 bound of the env ([`check_substep`][rip_gym.sim.plant.check_substep] at
        `VELOCITY_BOUND`), where the trajectory could grow without limit.
    """
    check_substep(params, float(dt), int(substeps), VELOCITY_BOUND)
    torque = np.ascontiguousarray(torque, dtype=float).reshape(-1)
    X = np.empty((len(torque) + 1, 4))
    simulate_k(params.packed(), momenta(state0, params), torque, float(dt), int(substeps), X)
    return velocities(X, params)
