"""Layer 1: gradient-based end-point shooting on the discrete model, the Newton core of NMPC and ILC.

The discrete map ``x⁺ = F(x, u)`` of [`rip_gym.model.discrete`][] runs M steps from x0
under the inputs u (Hamiltonian state x = (θ1, θ2, p1, p2), viscous friction only);
``φ_M(x0, u)`` is its end state. Both controllers of Jung & Wen drive the end-point
error to zero by Newton steps on the inputs, from the same parts:

1. **End-point error** ``e = φ_M(x0, u) − x_d``, the arm's angle error wrapped to
   [−π, π) and, if asked, the pendulum's ([`endpoint_error_k`][rip_gym.model.shooting.endpoint_error_k]): the arm may end
   at any multiple of 2π and the pendulum may come up either way round.
2. **Exterior penalty** (eq. 7–10): ``h(u) = γ (|u| − u_max)²`` where
   ``|u| > u_max``, ``z = Σ h(u_i)``, and its row ``G = ∂z/∂u`` ([`penalty_k`][rip_gym.model.shooting.penalty_k]).
3. **Newton direction** ``d`` (the update is ``u + η d``): the minimum-norm solution of
   ``[∇φ; G] d = −[e; z]`` ([`direction_k`][rip_gym.model.shooting.direction_k]), a 5×n system solved through its
   5×5 normal equations ``(J Jᵀ) y = −r``, ``d = Jᵀ y``. The gradient ∇φ comes from
   the step Jacobians of `rip_gym.model.discrete.rollout_k` through
   `rip_gym.model.discrete.terminal_sensitivity_k`; on a basis ``u = Ψ λ`` it is
   ``(∂φ_M/∂u) Ψ`` and G becomes ``Ψᵀ G`` (ILC, ``ilc.openloop``).
4. **Armijo's rule** ([`armijo_rule`][rip_gym.model.shooting.armijo_rule]): halve η from a first step (1, or less to
   cap the input change: [`first_step`][rip_gym.model.shooting.first_step]) until the merit ``‖e‖² + z`` strictly
   decreases, down to a smallest step; none: η = 0, the inputs kept. [`newton_step_k`][rip_gym.model.shooting.newton_step_k]
   may weigh the error first ([`momentum_weight`][rip_gym.model.shooting.momentum_weight]; see "Merit" below).

[`newton_step_k`][rip_gym.model.shooting.newton_step_k] takes one such step on the pulse basis (the M inputs themselves
the unknowns), compiled: the NMPC's step every sample. [`horizon_steps`][rip_gym.model.shooting.horizon_steps] turns a
horizon in seconds into M.

Numerical safeguards of the direction (not in the paper, which assumes a non-singular
gradient):

* **Row equilibration.** The rows of J have very different scales (the squared norm
  of an angle row is 10⁴–10⁵ times that of a momentum row, and the penalty row
  vanishes when no input exceeds u_max), so the normal matrix is scaled to unit
  diagonal first. For a J of full row rank this changes nothing (the minimum-norm
  solution of ``J d = r`` and of ``D J d = D r`` are the same); it makes the damping
  below scale-free. A row whose squared norm is below ``ROW_DROP`` times the largest
  one (e.g. G when no input is beyond u_max, where also z = 0) is dropped.
* **Damping** (Levenberg-Marquardt / Tikhonov on the 5×5 normal equations): the
  equilibrated matrix gets ``+ δ I`` with ``δ = DEFAULT_DAMPING = 1e-9``, so its
  condition number is at most about 5/δ. In closed-loop NMPC swing-ups its smallest
  eigenvalue is about 2e-6 (near the top the unstable mode makes the angle and
  momentum rows nearly parallel), so δ moves the Newton step by a relative 5e-4 at
  worst; a (near-)singular direction gets a step of at most 1/(2√δ) times the scaled
  residual, which the line search can reject. If the Cholesky factorization still
  fails, δ grows ×100 (up to 8 times); a non-finite gradient or error gives d = 0.
  No NaN comes out.
* **Line search.** A trial whose merit is not finite counts as no decrease.

Merit. ``‖e‖² + z`` in the units of the error and of z. It is a descent function of
the direction: its derivative along d is ``−2‖e‖² − z < 0`` unless e = 0 and z = 0,
so for J of full row rank the halving ends at any point that is not a solution. (In
the Hamiltonian state of the NMPC the momenta are about 10⁻³ of the angles in size,
so the angle errors and the penalty dominate its line search; the Newton direction
itself aims at all four components.)

Weighted merit (beyond the paper; [`newton_step_k`][rip_gym.model.shooting.newton_step_k] with a 2×2 ``weight``):
``e_θ1² + e_θ2² + ‖W e_p‖² + z`` with ``W = τ M(θ_d)⁻¹`` ([`momentum_weight`][rip_gym.model.shooting.momentum_weight]): the
momentum errors turned into the rate errors they are at the target, θ̇ = M(θ_d)⁻¹ p, and
weighed like the angle a rate makes in τ seconds, as ILC's D = diag(1, 1, τ, τ) weighs
its rate errors. W is fixed, so the merit is a fixed quadratic form ``‖D e‖² + z`` and
the direction stays one of descent (derivative ``−2‖D e‖² − z``). Only the line search
changes: for a J of full row rank the minimum-norm direction of ``D J d = −D e`` is that
of ``J d = −e`` for any invertible D, and the equilibration already makes the solve
blind to the rows' scales, so weighing the direction too would change nothing but the
damping's effect.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numba
import numpy as np

from rip_gym.model.angles import wrap_k
from rip_gym.model.discrete import METHODS, euler_k, rk4_k, rollout_k, terminal_sensitivity_k
from rip_gym.model.prediction import lag_piece_k
from rip_gym.model.dynamics import velocity_k
from rip_gym.model.linalg import cholesky_k, cholesky_solve_k

__all__ = [
    "DEFAULT_DAMPING",
    "DEFAULT_MIN_STEP",
    "ROW_DROP",
    "STEP_FIELDS",
    "armijo_rule",
    "check_input_cap",
    "direction_k",
    "endpoint_error_k",
    "first_step",
    "horizon_steps",
    "lagged_inputs_k",
    "lagged_sensitivity_k",
    "momentum_weight",
    "newton_direction",
    "newton_step",
    "newton_step_k",
    "penalty",
    "penalty_k",
    "positive",
    "work_arrays",
]

#: Tikhonov damping δ of the equilibrated (unit-diagonal) 5×5 normal equations.
DEFAULT_DAMPING = 1e-9
#: Smallest Armijo step η tried (ten halvings of 1).
DEFAULT_MIN_STEP = 2.0**-10
#: A row of [∇φ; G] whose squared norm is below ROW_DROP × the largest is dropped.
ROW_DROP = 1e-20

#: Entries of the diagnostics vector written by [`newton_step_k`][rip_gym.model.shooting.newton_step_k].
STEP_FIELDS = (
    "error_norm",  # ‖e‖ of the current sequence, before the step
    "error_norm_after",  # ‖e‖ predicted with the updated sequence
    "merit",  # ‖e‖² + z (‖D e‖² + z if weighted) before the step
    "merit_after",  # the same after the step
    "step",  # accepted Armijo step η (0: no decrease found, sequence kept)
    "armijo_iterations",  # number of trial rollouts
    "penalty",  # z before the step
    "damping",  # δ finally used in the 5×5 solve (-1: no finite direction)
    "horizon",  # number of steps M of this solve
)


def positive(name: str, value: float) -> float:
    """`value` as a float, checked to be finite and > 0 (the settings of a shooting problem).

    Raises
    ------
    ValueError
        Naming `name`, if `value` is not a finite number > 0.
    """
    value = float(value)
    if not (math.isfinite(value) and value > 0.0):
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    return value


def horizon_steps(horizon: float, dt: float, name: str = "horizon") -> int:
    """Number of steps M = round(horizon / dt) of a horizon (s).

    Raises
    ------
    ValueError
        If dt or horizon is not finite and positive, or the horizon is shorter than dt.
    """
    dt = positive("dt", dt)
    horizon = positive(name, horizon)
    if horizon < dt * (1.0 - 1e-9):  # the tolerance forgives round-off in T = M·dt
        raise ValueError(f"{name}={horizon!r} s is shorter than one sample dt={dt!r} s")
    return int(round(horizon / dt))


def momentum_weight(k: np.ndarray, theta2: float, tau: float) -> np.ndarray:
    """W = τ M(θ2)⁻¹ (2, 2): momentum errors as the rate errors they are at θ2, weighed by τ (s).

    The ``weight`` of [`newton_step_k`][rip_gym.model.shooting.newton_step_k]'s weighted merit (module docstring), with θ2
    the target's pendulum angle.

    Raises
    ------
    ValueError
        If τ is not a finite number > 0.
    """
    tau = positive("velocity_weight", tau)
    columns = [velocity_k(np.asarray(k, float), float(theta2), *unit) for unit in ((1.0, 0.0), (0.0, 1.0))]
    return np.ascontiguousarray(tau * np.array(columns).T)


# --- compiled parts -------------------------------------------------------------------


@numba.njit(cache=True)
def endpoint_error_k(x, xd, wrap_pendulum, e):
    """e = x − xd, the arm angle error wrapped to [−π, π), the pendulum's if wrap_pendulum."""
    e[0] = wrap_k(x[0] - xd[0])
    e[1] = wrap_k(x[1] - xd[1]) if wrap_pendulum else x[1] - xd[1]
    e[2] = x[2] - xd[2]
    e[3] = x[3] - xd[3]


@numba.njit(cache=True)
def penalty_k(u, gamma, umax, G):
    """z = Σ γ (|u_i| − umax)₊²; writes ∂z/∂u into G (pass an empty G to skip it)."""
    z = 0.0
    grad = G.shape[0] > 0
    for i in range(u.shape[0]):
        excess = abs(u[i]) - umax
        if excess > 0.0:
            z += gamma * excess * excess
            if grad:
                G[i] = 2.0 * gamma * excess * (1.0 if u[i] > 0.0 else -1.0)
        elif grad:
            G[i] = 0.0
    return z


@numba.njit(cache=True)
def _cholesky_solve_k(N, r, y):
    """Solve N y = r for a symmetric positive definite N (n ≤ 5) in place; False if not SPD."""
    n = N.shape[0]
    L = np.zeros((5, 5))
    if not cholesky_k(N, n, L):
        return False
    cholesky_solve_k(L, n, r, y)
    return True


@numba.njit(cache=True, inline="always")
def _normal_equations_k(S, G, N):
    """N (5, 5) = J Jᵀ of J = [S; G], S (4, n) and G (n,)."""
    n = S.shape[1]
    for i in range(5):
        for j in range(i, 5):
            acc = 0.0
            for t in range(n):
                a = S[i, t] if i < 4 else G[t]
                b = S[j, t] if j < 4 else G[t]
                acc += a * b
            N[i, j] = acc
            N[j, i] = acc


@numba.njit(cache=True)
def direction_k(S, G, e, z, damping, d):
    """Minimum-norm d with [S; G] d = −[e; z], equilibrated and damped (module docstring).

    S is ∂e/∂(unknowns) (4, n), G the penalty gradient (n,). Returns the damping δ
    used, or −1.0 if no finite direction exists (then d = 0).
    """
    N = np.empty((5, 5))
    _normal_equations_k(S, G, N)
    r = np.empty(5)
    r[:4] = e
    r[4] = z
    big = 0.0
    for i in range(5):
        if not (math.isfinite(N[i, i]) and math.isfinite(r[i])):
            d[:] = 0.0
            return -1.0
        big = max(big, N[i, i])
    scale = np.zeros(5)
    for i in range(5):
        if N[i, i] > ROW_DROP * big and N[i, i] > 0.0:
            scale[i] = 1.0 / math.sqrt(N[i, i])
    Ns = np.empty((5, 5))
    rs = np.empty(5)
    y = np.empty(5)
    delta = damping
    for _ in range(8):
        for i in range(5):
            rs[i] = -scale[i] * r[i]
            for j in range(5):
                Ns[i, j] = scale[i] * N[i, j] * scale[j]
            Ns[i, i] += delta
        if _cholesky_solve_k(Ns, rs, y):
            break
        delta *= 100.0
    else:
        d[:] = 0.0
        return -1.0
    for i in range(5):
        y[i] *= scale[i]  # back to the unscaled multipliers: d = Jᵀ D y
    for t in range(S.shape[1]):
        d[t] = y[0] * S[0, t] + y[1] * S[1, t] + y[2] * S[2, t] + y[3] * S[3, t] + y[4] * G[t]
    return delta


def armijo_rule(trial: Callable[..., float]) -> Callable[..., tuple[float, float, int]]:
    """Armijo's halving rule around a trial merit, ``search(args, merit, first, min_step)``.

    The search tries η = first, first/2, … down to `min_step` (> 0) and stops at the
    first η whose ``trial(η, args)`` is below `merit` (a NaN is no decrease). It returns
    ``(η, trial merit, trials)``, or ``(0.0, merit, trials)`` if no step decreased the
    merit. Around a Python `trial` it is plain Python (ILC); ``numba.njit(inline="always")``
    of it around an inlinable compiled one is compiled into its caller (the NMPC's
    [`newton_step_k`][rip_gym.model.shooting.newton_step_k], whose cache holds it): a compiled function cannot take
    another as an argument and still be cached, so the rule is a factory.

    Parameters
    ----------
    trial : callable
        ``trial(η, args) -> float``, the merit of the step η; `args` is the search's
        tuple, the data of the trial (numba inlines a call on a tuple, not on ``*args``).
    """

    def search(
        args: tuple[Any, ...], merit: float, first: float, min_step: float
    ) -> tuple[float, float, int]:
        eta = first
        trials = 0
        while eta >= min_step:
            trials += 1
            value = trial(eta, args)
            if value < merit:  # False for NaN
                return eta, value, trials
            eta *= 0.5
        return 0.0, merit, trials

    return search


def check_input_cap(name: str, max_change: float | None) -> float | None:
    """`max_change`, a cap (N·m) of [`first_step`][rip_gym.model.shooting.first_step], checked to be > 0 or None (no cap)."""
    if max_change is not None and not max_change > 0:
        raise ValueError(f"{name} must be > 0 N·m or None, got {max_change!r}")
    return max_change


def first_step(change: np.ndarray, max_change: float | None) -> float:
    """The first trial η: 1, or less so that the input change η·`change` is at most `max_change` (N·m).

    Parameters
    ----------
    change : array
        The change of the inputs along the direction (N·m per unit step), e.g. Ψ d.
    max_change : float or None
        Cap on max |η·change|; None: no cap.
    """
    if max_change is None:
        return 1.0
    largest = float(np.max(np.abs(change)))
    return min(1.0, max_change / largest) if largest > 0 else 1.0


@numba.njit(cache=True)
def lagged_inputs_k(u, lag, tau, dt, applied):
    """The torques `applied` (M,) that the commands u (M,) give through a first-order lag τ (s)
    from the torque `lag` (N·m): each period's exact mean ([`rip_gym.model.prediction.lag_piece_k`][])."""
    for t in range(u.shape[0]):
        applied[t], lag = lag_piece_k(lag, u[t], dt, tau)


@numba.njit(cache=True)
def lagged_sensitivity_k(S, tau, dt):
    """∂x_M/∂u (4, M) of the commands, in place, from S = ∂x_M/∂ū of the applied torques ū.

    Through the lag, ū_j = (1 − g) u_j + g ℓ_j and ℓ_{j+1} = e ℓ_j + (1 − e) u_j (e = e^(−dt/τ),
    g its mean's share), so ∂ū_j/∂u_i = 1 − g at i = j and g (1 − e) e^(j−1−i) for i < j:
    a backward sweep.
    """
    g, e = lag_piece_k(1.0, 0.0, dt, tau)
    later = np.zeros(4)  # Σ_{j>i} e^(j−1−i) S[:, j]
    for i in range(S.shape[1] - 1, -1, -1):
        for r in range(4):
            s = S[r, i]
            S[r, i] = (1.0 - g) * s + g * (1.0 - e) * later[r]
            later[r] = s + e * later[r]


@numba.njit(cache=True)
def _end_state_k(k, x0, u, dt, method, x):
    """x = φ_M(x0, u), the end of the horizon: a trial needs neither the path nor Jacobians."""
    a = x0.copy()
    b = np.empty(4)
    for t in range(u.shape[0]):
        if method == 0:
            euler_k(k, a, u[t], dt, b)
        else:
            rk4_k(k, a, u[t], dt, b)
        a, b = b, a
    x[:] = a


@numba.njit(inline="always")
def _merit_error_k(e, weight):
    """The error's part of the merit: ‖e‖², or ``e_θ1² + e_θ2² + ‖W e_p‖²`` for a 2×2 weight W
    (an empty weight: plain)."""
    if weight.shape[0] == 0:
        return e[0] ** 2 + e[1] ** 2 + e[2] ** 2 + e[3] ** 2
    r1 = weight[0, 0] * e[2] + weight[0, 1] * e[3]
    r2 = weight[1, 0] * e[2] + weight[1, 1] * e[3]
    return e[0] ** 2 + e[1] ** 2 + r1 * r1 + r2 * r2


@numba.njit(inline="always")
def _trial_merit_k(eta, args):
    """Merit of the pulse sequence u + η d; the sequence is left in trial, its error in e."""
    k, x0, u, d, dt, method, xd, wrap_pendulum, gamma, umax, weight, xM, trial, e, lag, applied = args
    for t in range(u.shape[0]):
        trial[t] = u[t] + eta * d[t]
    if lag.shape[0] > 0:
        lagged_inputs_k(trial, lag[0], lag[1], dt, applied)
        _end_state_k(k, x0, applied, dt, method, xM)
    else:
        _end_state_k(k, x0, trial, dt, method, xM)
    endpoint_error_k(xM, xd, wrap_pendulum, e)
    return _merit_error_k(e, weight) + penalty_k(trial, gamma, umax, trial[:0])


_armijo_k = numba.njit(inline="always")(armijo_rule(_trial_merit_k))


@numba.njit(cache=True)
def newton_step_k(
    k, x0, u, dt, method, xd, wrap_pendulum, gamma, umax, damping, min_step, weight, X, A, B, S, W, info, lag
):
    """One damped Newton step with Armijo halving on the sequence u (M,), in place.

    Parameters
    ----------
    k : packed model parameters (13,)
    x0 : initial state (θ1, θ2, p1, p2)
    u : input sequence (M,), updated to v = u + η d
    dt, method : sample time (s) and integrator code (0 Euler, 1 RK4)
    xd : target state (4,)
    wrap_pendulum : wrap the pendulum's angle error (see [`endpoint_error_k`][rip_gym.model.shooting.endpoint_error_k])
    gamma, umax : penalty weight and threshold (N·m)
    damping, min_step : δ of [`direction_k`][rip_gym.model.shooting.direction_k] and the smallest η tried
    weight : the merit's: empty (0, 0) for ‖e‖² + z, or W (2, 2) ([`momentum_weight`][rip_gym.model.shooting.momentum_weight])
    X, A, B, S, W : work arrays (M+1, 4), (M, 4, 4), (M, 4), (4, M), (3, M): [`work_arrays`][rip_gym.model.shooting.work_arrays]
    info : diagnostics, `STEP_FIELDS` written to its first entries
    lag : empty (0,), or (ℓ0, τ): the commands u act through a first-order lag τ (s) whose torque
        is ℓ0 (N·m) at the horizon's start ([`lagged_inputs_k`][rip_gym.model.shooting.lagged_inputs_k]); the
        penalty stays on the commands
    """
    M = u.shape[0]
    G, d, trial = W[0], W[1], W[2]
    e = np.empty(4)
    lagged = lag.shape[0] > 0
    applied = np.empty(M if lagged else 0)
    if lagged:
        lagged_inputs_k(u, lag[0], lag[1], dt, applied)
        rollout_k(k, x0, applied, dt, method, X, A, B)
        terminal_sensitivity_k(A, B, S)
        lagged_sensitivity_k(S, lag[1], dt)
    else:
        rollout_k(k, x0, u, dt, method, X, A, B)
        terminal_sensitivity_k(A, B, S)
    endpoint_error_k(X[M], xd, wrap_pendulum, e)
    z = penalty_k(u, gamma, umax, G)
    ee = e[0] ** 2 + e[1] ** 2 + e[2] ** 2 + e[3] ** 2
    merit = _merit_error_k(e, weight) + z
    delta = direction_k(S, G, e, z, damping, d)
    info[0] = math.sqrt(ee)
    info[2] = merit
    info[6] = z
    info[7] = delta
    info[8] = M
    eta, best, trials = 0.0, merit, 0
    if delta > 0.0:
        args = (k, x0, u, d, dt, method, xd, wrap_pendulum, gamma, umax, weight, np.empty(4), trial, e, lag, applied)
        eta, best, trials = _armijo_k(args, merit, 1.0, min_step)
    if eta > 0.0:
        u[:] = trial  # the search stopped at the accepted trial: its inputs and error
        info[1] = math.sqrt(e[0] ** 2 + e[1] ** 2 + e[2] ** 2 + e[3] ** 2)
    else:
        info[1] = info[0]
    info[3] = best
    info[4] = eta
    info[5] = trials


# --- Python wrappers (not on the hot path): ILC, tests, diagnostics -------------------


def work_arrays(M: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The work arrays X, A, B, S, W of [`newton_step_k`][rip_gym.model.shooting.newton_step_k] for a horizon of M steps."""
    return np.empty((M + 1, 4)), np.empty((M, 4, 4)), np.empty((M, 4)), np.empty((4, M)), np.empty((3, M))


def penalty(u: np.ndarray, gamma: float, u_max: float) -> tuple[float, np.ndarray]:
    """Exterior penalty z = Σ γ (|u_i| − u_max)₊² and its gradient ∂z/∂u.

    Parameters
    ----------
    u : (M,) array
        Input sequence (N·m).
    gamma, u_max : float
        Weight and threshold (N·m) of the penalty.

    Returns
    -------
    z : float
    G : (M,) ndarray
    """
    u = np.ascontiguousarray(u, dtype=float)
    G = np.empty_like(u)
    return float(penalty_k(u, float(gamma), float(u_max), G)), G


def newton_direction(
    S: np.ndarray, G: np.ndarray, e: np.ndarray, z: float, damping: float = DEFAULT_DAMPING
) -> tuple[np.ndarray, float]:
    """Minimum-norm solution d of ``[S; G] d = −[e; z]`` with the safeguards of [`direction_k`][rip_gym.model.shooting.direction_k].

    Parameters
    ----------
    S : (4, n) array
        ∂e/∂(unknowns): ∂φ_M/∂u on the pulse basis, or the gradient on another basis.
    G : (n,) array
        Penalty gradient with respect to the same unknowns.
    e : (4,) array
        End-point error.
    z : float
        Penalty value.
    damping : float
        δ of the equilibrated normal equations.

    Returns
    -------
    d : (n,) ndarray
        Direction (the update is + η d); zero if none is finite.
    delta : float
        Damping finally used, or −1 if no finite direction exists.
    """
    S = np.ascontiguousarray(S, dtype=float)
    d = np.empty(S.shape[1])
    G, e = np.ascontiguousarray(G, dtype=float), np.asarray(e, dtype=float)
    delta = direction_k(S, G, e, float(z), float(damping), d)
    return d, float(delta)


def newton_step(
    k: np.ndarray,
    x0: np.ndarray,
    u: np.ndarray,
    dt: float,
    xd: np.ndarray,
    gamma: float = 0.45,
    u_max: float = 0.1,
    method: str = "euler",
    wrap_pendulum: bool = True,
    damping: float = DEFAULT_DAMPING,
    min_step: float = DEFAULT_MIN_STEP,
    weight: np.ndarray | None = None,
    lag: tuple[float, float] | None = None,
) -> tuple[np.ndarray, dict[str, float]]:
    """One Newton step with Armijo halving ([`newton_step_k`][rip_gym.model.shooting.newton_step_k]) on a copy of u.

    Parameters
    ----------
    k : (13,) array
        Packed model parameters.
    x0 : (4,) array
        Initial Hamiltonian state (θ1, θ2, p1, p2).
    u : (M,) array
        Input sequence (N·m).
    dt : float
        Sample time (s).
    xd : (4,) array
        Target Hamiltonian state.
    gamma, u_max : float
        Penalty weight and threshold (N·m); the defaults are the paper's NMPC values.
    method : {"euler", "rk4"}
    wrap_pendulum : bool
        Wrap the pendulum angle error to [−π, π).
    damping, min_step : float
        See [`direction_k`][rip_gym.model.shooting.direction_k] and the module docstring.
    weight : (2, 2) array or None
        W of the weighted merit ([`momentum_weight`][rip_gym.model.shooting.momentum_weight]); None: the plain ``‖e‖² + z``.
    lag : (ℓ0, τ) or None
        The commands act through a first-order lag τ (s) from the torque ℓ0 (N·m); None: at once.

    Returns
    -------
    v : (M,) ndarray
        The updated sequence (equal to u if no step decreased the merit).
    info : dict
        `STEP_FIELDS` by name.
    """
    v = np.array(u, dtype=float).reshape(-1)
    info = np.full(len(STEP_FIELDS), np.nan)
    newton_step_k(
        np.asarray(k, float), np.asarray(x0, float), v, float(dt), METHODS[method],
        np.asarray(xd, float), bool(wrap_pendulum), float(gamma), float(u_max),
        float(damping), float(min_step), _weight(weight), *work_arrays(len(v)), info,
        np.empty(0) if lag is None else np.array(lag, dtype=float),
    )  # fmt: skip
    return v, dict(zip(STEP_FIELDS, info.tolist()))


def _weight(weight: np.ndarray | None) -> np.ndarray:
    """The ``weight`` argument of [`newton_step_k`][rip_gym.model.shooting.newton_step_k]: empty for the plain merit, else W (2, 2)."""
    if weight is None:
        return np.empty((0, 0))
    w = np.ascontiguousarray(weight, dtype=float)
    if w.shape != (2, 2) or not np.all(np.isfinite(w)):
        raise ValueError(f"weight must be None or a finite (2, 2) array, got {weight!r}")
    return w
