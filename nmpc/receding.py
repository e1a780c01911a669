"""Plugin nmpc, layer 1: one receding-horizon sample of the paper's NMPC (Section 3), compiled.

Everything here is a function of arrays; [`nmpc.policy`][] wraps it for the env. The
internal model is the discrete map ``x⁺ = F(x, u)`` of [`rip_gym.model.discrete`][]
(Euler, the paper's finite difference, by default) on the Hamiltonian state
x = (θ1, θ2, p1, p2), with viscous friction only. With the pulse basis the M inputs of
the horizon are the unknowns, and each sample ([`nmpc_step_k`][nmpc.receding.nmpc_step_k])

1. turns the measured (θ1, θ2, θ̇1, θ̇2) into x_k with the model's M(θ2);
2. takes one Newton step with Armijo halving on the input sequence toward the
   predicted end-point error ``e = φ_M(x_k, u) − x_d`` = 0 with the exterior penalty
   ``γ (|u| − u_max)²`` ([`rip_gym.model.shooting.newton_step_k`][]; its module
   docstring has the safeguards). Section 3 asks the predicted error to decrease
   strictly at every step, so if no step down to ``min_step`` decreases the merit the
   sequence is kept (η = 0); Section 2's "until the minimum step size is reached" is the
   ILC rule. Beyond the paper, the pendulum may aim at the upright nearest to its
   measured angle, unwrapped, instead of any upright (`BRANCHES`);
3. applies the first input, saturated, and shifts: the sequence drops its first element
   and appends the equilibrium input u_d ([`shift_k`][nmpc.receding.shift_k], [`equilibrium_input`][nmpc.receding.equilibrium_input]).

[`nmpc_row_k`][nmpc.receding.nmpc_row_k] takes that sample for one env of a batch, each env with its own
input sequence and diagnostics and each thread with its own work arrays;
[`nmpc_batch_k`][nmpc.receding.nmpc_batch_k] for every env of a batch in one call.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from rip_gym.model import linalg
from rip_gym.model.angles import wrap_k
from rip_gym.model.discrete import METHODS, rollout_k
from rip_gym.model.dynamics import momentum_k
from rip_gym.model.shooting import STEP_FIELDS, newton_step_k

__all__ = [
    "BRANCHES",
    "CFG_FIELDS",
    "ICFG_FIELDS",
    "INFO_FIELDS",
    "equilibrium_input",
    "nmpc_batch_k",
    "nmpc_reset_row_k",
    "nmpc_row_k",
    "nmpc_step_k",
    "shift_k",
]

#: Entries of the diagnostics vector of [`nmpc_step_k`][nmpc.receding.nmpc_step_k]: those of the Newton step,
#: then the applied (saturated) first input (N·m).
INFO_FIELDS = (*STEP_FIELDS, "torque")
_TORQUE = len(STEP_FIELDS)
#: Layout of the float configuration vector of [`nmpc_step_k`][nmpc.receding.nmpc_step_k].
CFG_FIELDS = ("dt", "gamma", "u_max", "saturation", "damping", "min_step", "u_d", "torque_lag")
#: Layout of its integer configuration vector.
ICFG_FIELDS = ("method", "steps", "branch")
#: Pendulum target branches: "endpoint" wraps the predicted end angle's error (the
#: pendulum may end at any upright, also after more turns); "current" aims at the
#: upright nearest to the measured angle, unwrapped, so a plan with an extra turn
#: has an error of 2π.
BRANCHES = {"endpoint": 0, "current": 1}


@numba.njit(cache=True)
def shift_k(u, ud):
    """Drop the first element of u and append ud, in place (u ← Γ u + Φ u_d, eq. 15)."""
    for t in range(u.shape[0] - 1):
        u[t] = u[t + 1]
    u[u.shape[0] - 1] = ud


@numba.njit(cache=True)
def nmpc_step_k(k, cfg, icfg, xd, weight, state, u, X, A, B, S, W, info):
    """One NMPC sample: measured (θ1, θ2, θ̇1, θ̇2) → applied torque; u updated and shifted.

    ``cfg`` and ``icfg`` hold `CFG_FIELDS` and `ICFG_FIELDS` (two arrays,
    since numba unboxes every argument on every call). The Newton step works on the
    first m = icfg[1] entries of u (the active horizon, with work arrays sized for m);
    then the whole of u is shifted, so entries beyond m pass through unchanged.
    ``weight`` is the merit's ([`rip_gym.model.shooting.newton_step_k`][]: empty for
    the plain ``‖e‖² + z``, W (2, 2) for the weighted one). ``info`` gets `INFO_FIELDS`. Returns NaN, with u untouched, if the state is
    not finite.
    """
    for i in range(4):
        if not math.isfinite(state[i]):
            info[_TORQUE] = np.nan
            return np.nan
    x0 = np.empty(4)
    x0[0] = state[0]
    x0[1] = state[1]
    x0[2], x0[3] = momentum_k(k, state[1], state[2], state[3])
    target = xd.copy()
    wrap_pendulum = icfg[2] == 0
    if not wrap_pendulum:
        target[1] = x0[1] - wrap_k(x0[1] - xd[1])
    m = icfg[1]
    # told a lag, the state has the lag's torque at the horizon's start as a fifth entry
    lag = np.empty(0)
    if cfg[7] > 0.0 and state.shape[0] > 4:
        lag = np.array([state[4], cfg[7]])
    newton_step_k(
        k, x0, u[:m], cfg[0], icfg[0], target, wrap_pendulum, cfg[1], cfg[2], cfg[4], cfg[5], weight,
        X, A, B, S, W, info, lag,
    )
    torque = min(max(u[0], -cfg[3]), cfg[3])
    shift_k(u, cfg[6])
    info[_TORQUE] = torque
    return torque


# A batch's per-env rows, as the kernels below unpack them: ``(U, info)``, the input
# sequences (n, M) and the diagnostics (n, len(INFO_FIELDS)); its constants: ``(k, cfg,
# icfg, icfg_near, xd, near_threshold, weight)``, with the integer configurations of the
# full horizon and of the short one near the top and the merit's weight; a thread's work arrays: ``(full, near)``,
# the arrays of [`nmpc_step_k`][nmpc.receding.nmpc_step_k] for each of the two horizons.


@numba.njit(cache=True)
def nmpc_reset_row_k(rows, i):
    """Env i starts afresh: a zero input sequence (the paper's initial guess), no diagnostics."""
    U, info = rows
    U[i, :] = 0.0
    info[i, :] = np.nan


@numba.njit(cache=True)
def nmpc_row_k(consts, rows, work, i, state):
    """One NMPC sample of env i ([`nmpc_step_k`][nmpc.receding.nmpc_step_k]): the short horizon within near_threshold of the target."""
    k, cfg, icfg, icfg_near, xd, near, weight = consts
    U, info = rows
    short = icfg_near[1] != icfg[1] and abs(wrap_k(state[1] - xd[1])) < near
    X, A, B, S, W = work[1] if short else work[0]
    return nmpc_step_k(k, cfg, icfg_near if short else icfg, xd, weight, state, U[i], X, A, B, S, W, info[i])


@numba.njit(cache=True, nogil=True)
def nmpc_batch_k(consts, rows, work, states, starts, torques, first, stride):
    """Torques of the envs first, first + stride, …; those in `starts` start afresh first."""
    for i in range(first, states.shape[0], stride):
        if starts[i]:
            nmpc_reset_row_k(rows, i)
        torques[i] = nmpc_row_k(consts, rows, work, i, states[i])


def equilibrium_input(
    k: np.ndarray, xd: np.ndarray, dt: float, method: str = "euler", iterations: int = 20
) -> tuple[float, float]:
    """Equilibrium input u_d of the discrete map, from ``F(x_d, u_d) = x_d`` (eq. 13).

    Gauss-Newton on ``r(u) = F(x_d, u) − x_d`` in the least-squares sense (for the
    Euler map, affine in u, one iteration is exact).

    Parameters
    ----------
    k : (13,) array
        Packed model parameters.
    xd : (4,) array
        Target (θ1, θ2, p1, p2).
    dt : float
        Sample time (s).
    method : {"euler", "rk4"}
    iterations : int
        Upper bound on Gauss-Newton iterations.

    Returns
    -------
    ud : float
        Equilibrium input (N·m).
    residual : float
        ‖F(x_d, u_d) − x_d‖; about 0 when x_d is an equilibrium of the model.
    """
    k, xd = np.asarray(k, float), np.asarray(xd, float)
    code = METHODS[method]
    X, A, B = np.empty((2, 4)), np.empty((1, 4, 4)), np.empty((1, 4))
    ud = np.zeros(1)
    for _ in range(iterations):
        rollout_k(k, xd, ud, float(dt), code, X, A, B)
        r = X[1] - xd
        step = float(np.sum(B[0] * r)) / float(np.sum(B[0] * B[0]))
        ud[0] -= step
        if abs(step) <= 1e-15 * max(1.0, abs(ud[0])):
            break
    rollout_k(k, xd, ud, float(dt), code, X, A[:0], B[:0])
    return float(ud[0]), linalg.norm(X[1] - xd)
