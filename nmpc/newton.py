"""Plugin nmpc, layer 1: the compiled core of the paper's NMPC (Jung & Wen, Section 3): one Newton step a sample.

Everything here is a function of arrays; :mod:`nmpc.policy` wraps it for the env.
The internal model is the discrete map ``x⁺ = F(x, u)`` of :mod:`rip_gym.model.discrete`
(Euler, the paper's finite difference, by default) on the Hamiltonian state
x = (θ1, θ2, p1, p2), with viscous friction only. With the pulse basis the M inputs
of the horizon are the unknowns, and each sample takes one step of

1. **Predicted error** ``e = φ_M(x_k, u) − x_d``, with the two angle errors wrapped to
   [−π, π) (:func:`endpoint_error_k`): the arm may end at any multiple of 2π and the
   pendulum may come up either way round. (Beyond the paper, :func:`nmpc_step_k` can
   instead aim the pendulum at the upright nearest to its measured angle, unwrapped;
   see :data:`BRANCHES`.)
2. **Exterior penalty** (ILC, eq. 7–10, on the pulse basis): ``h(u) = γ (|u| − u_max)²``
   where ``|u| > u_max``, ``z = Σ h(u_i)``, ``G = ∂z/∂u`` (:func:`penalty_k`).
3. **Newton direction** ``d`` (the update is ``v = u + η d``): the minimum-norm solution
   of ``[∇_u φ_M; G] d = −[e; z]`` (:func:`direction_k`), a 5×M system solved through
   its 5×5 normal equations ``(J Jᵀ) y = −r``, ``d = Jᵀ y``.
4. **Armijo halving** of η from 1 until the merit ``‖e‖² + z`` strictly decreases
   (:func:`newton_step_k`).
5. **Apply and shift** (:func:`nmpc_step_k`): the first input, saturated, goes to the
   plant; the sequence drops its first element and appends the equilibrium input u_d
   (:func:`shift_k`, :func:`equilibrium_input`).

Numerical safeguards (not in the paper, which assumes a non-singular gradient):

* **Row equilibration.** The rows of J have very different scales (the squared norm
  of an angle row is 10⁴–10⁵ times that of a momentum row, and the penalty row
  vanishes when no input exceeds u_max), so the normal matrix is scaled to unit
  diagonal first. For a J of full row
  rank this changes nothing (the minimum-norm solution of ``J d = r`` and of
  ``D J d = D r`` are the same); it makes the damping below scale-free. A row whose
  squared norm is below ``ROW_DROP`` times the largest one (e.g. G when no input is
  beyond u_max, where also z = 0) is dropped.
* **Damping** (Levenberg-Marquardt / Tikhonov on the 5×5 normal equations): the
  equilibrated matrix gets ``+ δ I`` with ``δ = DEFAULT_DAMPING = 1e-9``, so its
  condition number is at most about 5/δ. In closed-loop swing-ups its smallest
  eigenvalue is about 2e-6 (near the top the unstable mode makes the angle and
  momentum rows nearly parallel), so δ moves the Newton step by a relative 5e-4 at
  worst; a (near-)singular direction gets a step of at most 1/(2√δ) times the scaled
  residual, which the line search can reject. If the Cholesky factorization still
  fails, δ grows ×100 (up to 8 times); a non-finite gradient or error gives d = 0.
  No NaN comes out.
* **Line search.** A trial whose merit is not finite counts as no decrease. If no
  step down to ``min_step`` (default 2⁻¹⁰) decreases the merit, the sequence is kept
  (η = 0): Section 3 asks the predicted error to decrease strictly at every step
  (Section 2's "until the minimum step size is reached" is the ILC rule).

Merit. ``‖e‖² + z`` in the units of the Hamiltonian state (rad², momenta in
kg·m²/s) and of z. The momenta are about 10⁻³ of the angles in size, so the angle
errors and the penalty dominate the line search; the Newton direction itself aims at
all four components. It is a descent direction of the merit: the derivative along d
is ``−2‖e‖² − z < 0`` unless e = 0 and z = 0, so for J of full row rank the halving
ends at any point that is not a solution.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from rip_gym.model.discrete import METHODS, euler_k, rk4_k, rollout_k, terminal_sensitivity_k
from rip_gym.model.dynamics import mass_k

__all__ = [
    "DEFAULT_DAMPING",
    "DEFAULT_MIN_STEP",
    "ROW_DROP",
    "INFO_FIELDS",
    "wrap_k",
    "endpoint_error_k",
    "penalty_k",
    "direction_k",
    "terminal_state_k",
    "newton_step_k",
    "shift_k",
    "nmpc_step_k",
    "CFG_FIELDS",
    "ICFG_FIELDS",
    "BRANCHES",
    "penalty",
    "newton_direction",
    "newton_step",
    "equilibrium_input",
    "hamiltonian_target",
]

#: Tikhonov damping δ of the equilibrated (unit-diagonal) 5×5 normal equations.
DEFAULT_DAMPING = 1e-9
#: Smallest Armijo step η tried (ten halvings of 1).
DEFAULT_MIN_STEP = 2.0**-10
#: A row of [∇φ; G] whose squared norm is below ROW_DROP × the largest is dropped.
ROW_DROP = 1e-20

#: Entries of the diagnostics vector written by :func:`newton_step_k` / :func:`nmpc_step_k`.
INFO_FIELDS = (
    "torque",  # applied (saturated) first input, N·m
    "error_norm",  # ‖e‖ of the current sequence, before the step
    "error_norm_after",  # ‖e‖ predicted with the updated sequence
    "merit",  # ‖e‖² + z before the step
    "merit_after",  # ‖e‖² + z after the step
    "step",  # accepted Armijo step η (0: no decrease found, sequence kept)
    "armijo_iterations",  # number of trial rollouts
    "penalty",  # z before the step
    "damping",  # δ finally used in the 5×5 solve (-1: no finite direction)
    "horizon",  # number of steps M of this solve
)
_N_INFO = len(INFO_FIELDS)


@numba.njit(cache=True)
def wrap_k(a):
    """Angle a wrapped to [−π, π)."""
    return (a + np.pi) % (2.0 * np.pi) - np.pi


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
    for j in range(n):
        acc = N[j, j]
        for m in range(j):
            acc -= L[j, m] * L[j, m]
        if not acc > 0.0:  # also catches NaN
            return False
        L[j, j] = math.sqrt(acc)
        for i in range(j + 1, n):
            acc = N[i, j]
            for m in range(j):
                acc -= L[i, m] * L[j, m]
            L[i, j] = acc / L[j, j]
    for i in range(n):  # L w = r
        acc = r[i]
        for m in range(i):
            acc -= L[i, m] * y[m]
        y[i] = acc / L[i, i]
    for i in range(n - 1, -1, -1):  # Lᵀ y = w
        acc = y[i]
        for m in range(i + 1, n):
            acc -= L[m, i] * y[m]
        y[i] = acc / L[i, i]
    return True


@numba.njit(cache=True)
def direction_k(S, G, e, z, damping, d):
    """Minimum-norm d with [S; G] d = −[e; z], equilibrated and damped (module docstring).

    S is ∂x_M/∂u (4, M), G the penalty gradient (M,). Returns the damping δ used,
    or −1.0 if no finite direction exists (then d = 0).
    """
    M = S.shape[1]
    N = np.empty((5, 5))
    for i in range(5):
        for j in range(i, 5):
            acc = 0.0
            for t in range(M):
                a = S[i, t] if i < 4 else G[t]
                b = S[j, t] if j < 4 else G[t]
                acc += a * b
            N[i, j] = acc
            N[j, i] = acc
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
    for t in range(M):
        d[t] = y[0] * S[0, t] + y[1] * S[1, t] + y[2] * S[2, t] + y[3] * S[3, t] + y[4] * G[t]
    return delta


@numba.njit(cache=True)
def terminal_state_k(k, x0, u, dt, method, x):
    """x = φ_M(x0, u), the end of the horizon, without storing the path or Jacobians."""
    a = x0.copy()
    b = np.empty(4)
    for t in range(u.shape[0]):
        if method == 0:
            euler_k(k, a, u[t], dt, b)
        else:
            rk4_k(k, a, u[t], dt, b)
        a, b = b, a
    x[:] = a


@numba.njit(cache=True)
def newton_step_k(k, x0, u, dt, method, xd, wrap_pendulum, gamma, umax, damping, min_step, X, A, B, S, W, info):
    """One damped Newton step with Armijo halving on the sequence u (M,), in place.

    Parameters
    ----------
    k : packed model parameters (12,)
    x0 : initial state (θ1, θ2, p1, p2)
    u : input sequence (M,), updated to v = u + η d
    dt, method : sample time (s) and integrator code (0 Euler, 1 RK4)
    xd : target state (4,)
    wrap_pendulum : wrap the pendulum's angle error (see :func:`endpoint_error_k`)
    gamma, umax : penalty weight and threshold (N·m)
    damping, min_step : δ of :func:`direction_k` and the smallest η tried
    X, A, B, S, W : work arrays (M+1, 4), (M, 4, 4), (M, 4), (4, M), (3, M)
    info : diagnostics (len(INFO_FIELDS),), entries 1–9 written here
    """
    M = u.shape[0]
    G, d, trial = W[0], W[1], W[2]
    e = np.empty(4)
    rollout_k(k, x0, u, dt, method, X, A, B)
    terminal_sensitivity_k(A, B, S)
    endpoint_error_k(X[M], xd, wrap_pendulum, e)
    z = penalty_k(u, gamma, umax, G)
    ee = e[0] ** 2 + e[1] ** 2 + e[2] ** 2 + e[3] ** 2
    merit = ee + z
    delta = direction_k(S, G, e, z, damping, d)
    info[1] = math.sqrt(ee)
    info[3] = merit
    info[7] = z
    info[8] = delta
    info[9] = M
    no_grad = np.empty(0)
    xM = np.empty(4)
    eta = 1.0
    trials = 0
    best = merit
    while delta > 0.0 and eta >= min_step:
        trials += 1
        for t in range(M):
            trial[t] = u[t] + eta * d[t]
        terminal_state_k(k, x0, trial, dt, method, xM)
        endpoint_error_k(xM, xd, wrap_pendulum, e)
        zt = penalty_k(trial, gamma, umax, no_grad)
        eet = e[0] ** 2 + e[1] ** 2 + e[2] ** 2 + e[3] ** 2
        mt = eet + zt
        if mt < merit:  # False for NaN: a blown-up trial is no decrease
            best = mt
            info[2] = math.sqrt(eet)
            u[:] = trial
            break
        eta *= 0.5
    else:
        eta = 0.0
        info[2] = info[1]
    info[4] = best
    info[5] = eta
    info[6] = trials


@numba.njit(cache=True)
def shift_k(u, ud):
    """Drop the first element of u and append ud, in place (u ← Γ u + Φ u_d, eq. 15)."""
    for t in range(u.shape[0] - 1):
        u[t] = u[t + 1]
    u[u.shape[0] - 1] = ud


#: Layout of the float configuration vector of :func:`nmpc_step_k`.
CFG_FIELDS = ("dt", "gamma", "u_max", "saturation", "damping", "min_step", "u_d")
#: Layout of its integer configuration vector.
ICFG_FIELDS = ("method", "steps", "branch")
#: Pendulum target branches: "endpoint" wraps the predicted end angle's error (the
#: pendulum may end at any upright, also after more turns); "current" aims at the
#: upright nearest to the measured angle, unwrapped, so a plan with an extra turn
#: has an error of 2π.
BRANCHES = {"endpoint": 0, "current": 1}


@numba.njit(cache=True)
def nmpc_step_k(k, cfg, icfg, xd, state, u, X, A, B, S, W, info):
    """One NMPC sample: measured (θ1, θ2, θ̇1, θ̇2) → applied torque; u updated and shifted.

    ``cfg`` and ``icfg`` hold :data:`CFG_FIELDS` and :data:`ICFG_FIELDS` (two arrays,
    since numba unboxes every argument on every call). The Newton step works on the
    first m = icfg[1] entries of u (the active horizon, with work arrays sized for m);
    then the whole of u is shifted, so entries beyond m pass through unchanged.
    Returns NaN, with u untouched, if the state is not finite.
    """
    for i in range(4):
        if not math.isfinite(state[i]):
            info[0] = np.nan
            return np.nan
    m11, m12, m22, _, _, _, _ = mass_k(k, state[1])
    x0 = np.empty(4)
    x0[0] = state[0]
    x0[1] = state[1]
    x0[2] = m11 * state[2] + m12 * state[3]  # p = M(θ2) θ̇
    x0[3] = m12 * state[2] + m22 * state[3]
    target = xd.copy()
    wrap_pendulum = icfg[2] == 0
    if not wrap_pendulum:
        target[1] = x0[1] - wrap_k(x0[1] - xd[1])
    m = icfg[1]
    newton_step_k(
        k, x0, u[:m], cfg[0], icfg[0], target, wrap_pendulum, cfg[1], cfg[2], cfg[4], cfg[5],
        X, A, B, S, W, info,
    )
    torque = min(max(u[0], -cfg[3]), cfg[3])
    shift_k(u, cfg[6])
    info[0] = torque
    return torque


# ---------------------------------------------------------------------------------------
# Python helpers (not on the hot path): tests, the policy's set-up, diagnostics.


def hamiltonian_target(state: np.ndarray, k: np.ndarray) -> np.ndarray:
    """Target (θ1, θ2, p1, p2) of a target (θ1, θ2, θ̇1, θ̇2); p = M(θ2) θ̇."""
    s = np.asarray(state, dtype=float)
    m11, m12, m22, *_ = mass_k(np.asarray(k, float), float(s[1]))
    return np.array([s[0], s[1], m11 * s[2] + m12 * s[3], m12 * s[2] + m22 * s[3]])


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
    """Minimum-norm solution d of ``[S; G] d = −[e; z]`` with the safeguards of :func:`direction_k`.

    Parameters
    ----------
    S : (4, M) array
        ∂φ_M/∂u.
    G : (M,) array
        Penalty gradient ∂z/∂u.
    e : (4,) array
        Predicted end-point error.
    z : float
        Penalty value.
    damping : float
        δ of the equilibrated normal equations.

    Returns
    -------
    d : (M,) ndarray
        Direction (the update is u + η d); zero if none is finite.
    delta : float
        Damping finally used, or −1 if no finite direction exists.
    """
    S = np.ascontiguousarray(S, dtype=float)
    d = np.empty(S.shape[1])
    delta = direction_k(S, np.ascontiguousarray(G, dtype=float), np.asarray(e, float), float(z), float(damping), d)
    return d, float(delta)


def equilibrium_input(
    k: np.ndarray, xd: np.ndarray, dt: float, method: str = "euler", iterations: int = 20
) -> tuple[float, float]:
    """Equilibrium input u_d of the discrete map, from ``F(x_d, u_d) = x_d`` (eq. 13).

    Gauss-Newton on ``r(u) = F(x_d, u) − x_d`` in the least-squares sense (for the
    Euler map, affine in u, one iteration is exact).

    Parameters
    ----------
    k : (12,) array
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
        step = float(B[0] @ r) / float(B[0] @ B[0])
        ud[0] -= step
        if abs(step) <= 1e-15 * max(1.0, abs(ud[0])):
            break
    rollout_k(k, xd, ud, float(dt), code, X, A[:0], B[:0])
    return float(ud[0]), float(np.linalg.norm(X[1] - xd))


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
) -> tuple[np.ndarray, dict[str, float]]:
    """One Newton step with Armijo halving (:func:`newton_step_k`) on a copy of u.

    Parameters
    ----------
    k : (12,) array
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
        Penalty weight and threshold (N·m).
    method : {"euler", "rk4"}
    wrap_pendulum : bool
        Wrap the pendulum angle error to [−π, π).
    damping, min_step : float
        See :func:`direction_k` and the module docstring.

    Returns
    -------
    v : (M,) ndarray
        The updated sequence (equal to u if no step decreased the merit).
    info : dict
        :data:`INFO_FIELDS` by name (``torque`` is NaN: nothing is applied here).
    """
    v = np.array(u, dtype=float).reshape(-1)
    M = len(v)
    info = np.full(_N_INFO, np.nan)
    newton_step_k(
        np.asarray(k, float), np.asarray(x0, float), v, float(dt), METHODS[method],
        np.asarray(xd, float), bool(wrap_pendulum), float(gamma), float(u_max),
        float(damping), float(min_step), np.empty((M + 1, 4)), np.empty((M, 4, 4)),
        np.empty((M, 4)), np.empty((4, M)), np.empty((3, M)), info,
    )  # fmt: skip
    return v, dict(zip(INFO_FIELDS, info.tolist()))
