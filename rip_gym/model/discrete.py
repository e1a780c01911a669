"""Layer 1: discrete-time maps of the controllers' model, with analytic Jacobians.

``x⁺ = F(x, u)`` over one sample ``dt`` with the input held, for the Hamiltonian state
x = (θ1, θ2, p1, p2) and viscous friction only (the controllers' model has no Coulomb
friction, as in the paper). Two integrators:

``"euler"``
    The paper's finite difference ``x⁺ = x + dt f(x) + dt g u``.
``"rk4"``
    Classical Runge-Kutta, its Jacobian propagated through the four stages.

[`rollout`][rip_gym.model.discrete.rollout] runs a horizon with the Jacobians ``A_k = ∂x_{k+1}/∂x_k`` and
``B_k = ∂x_{k+1}/∂u_k``, and [`terminal_sensitivity`][rip_gym.model.discrete.terminal_sensitivity] turns them into
``∂x_M/∂u`` (4, M): the gradient of NMPC and ILC. These are the hot loop of both,
compiled with numba; ``k`` is always ``params.packed()``.
"""

from __future__ import annotations

import numba
import numpy as np

from rip_gym.model.dynamics import rhs_jacobian_k, rhs_k

__all__ = ["METHODS", "step", "rollout", "terminal_sensitivity"]

METHODS = {"euler": 0, "rk4": 1}


@numba.njit(cache=True, inline="always")
def euler_k(k, x, u, dt, out):
    f = rhs_k(k, x[0], x[1], x[2], x[3], u)
    for i in range(4):
        out[i] = x[i] + dt * f[i]


@numba.njit(cache=True, inline="always")
def rk4_k(k, x, u, dt, out):
    a = rhs_k(k, x[0], x[1], x[2], x[3], u)
    h = 0.5 * dt
    b = rhs_k(k, x[0] + h * a[0], x[1] + h * a[1], x[2] + h * a[2], x[3] + h * a[3], u)
    c = rhs_k(k, x[0] + h * b[0], x[1] + h * b[1], x[2] + h * b[2], x[3] + h * b[3], u)
    d = rhs_k(k, x[0] + dt * c[0], x[1] + dt * c[1], x[2] + dt * c[2], x[3] + dt * c[3], u)
    for i in range(4):
        out[i] = x[i] + dt / 6.0 * (a[i] + 2.0 * b[i] + 2.0 * c[i] + d[i])


@numba.njit(cache=True)
def _euler_jac_k(k, x, u, dt, out, A, B, f, J):
    rhs_jacobian_k(k, x[0], x[1], x[2], x[3], u, f, J)
    for i in range(4):
        out[i] = x[i] + dt * f[i]
        for j in range(4):
            A[i, j] = dt * J[i, j] + (1.0 if i == j else 0.0)
        B[i] = 0.0
    B[2] = dt


@numba.njit(cache=True)
def rk4_jacobian_k(k, x, u, dt, out, A, B, f, J, stage, dxs, dus, xi):
    """RK4 step and its Jacobian: stage i has Dx_i = J_i (I + c_i dt Dx_{i-1}).

    Work arrays (allocated once per rollout, not per step): stage derivatives
    (4, 4), their x-derivatives dxs (4, 4, 4) and u-derivatives dus (4, 4), xi (4,).
    """
    coef = (0.0, 0.5, 0.5, 1.0)
    for s in range(4):
        for i in range(4):
            xi[i] = x[i] + (coef[s] * dt * stage[s - 1, i] if s > 0 else 0.0)
        rhs_jacobian_k(k, xi[0], xi[1], xi[2], xi[3], u, f, J)
        for i in range(4):
            stage[s, i] = f[i]
            du = 1.0 if i == 2 else 0.0
            for j in range(4):
                dx_prev = 0.0
                du_prev = 0.0
                if s > 0:
                    for m in range(4):
                        dx_prev += J[i, m] * dxs[s - 1, m, j]
                    dx_prev *= coef[s] * dt
                dxs[s, i, j] = J[i, j] + dx_prev
            if s > 0:
                for m in range(4):
                    du_prev += J[i, m] * dus[s - 1, m]
                du += coef[s] * dt * du_prev
            dus[s, i] = du
    w = (1.0, 2.0, 2.0, 1.0)
    for i in range(4):
        out[i] = x[i]
        B[i] = 0.0
        for j in range(4):
            A[i, j] = 1.0 if i == j else 0.0
        for s in range(4):
            out[i] += dt / 6.0 * w[s] * stage[s, i]
            B[i] += dt / 6.0 * w[s] * dus[s, i]
            for j in range(4):
                A[i, j] += dt / 6.0 * w[s] * dxs[s, i, j]


@numba.njit(cache=True)
def rollout_k(k, x0, u, dt, method, X, A, B):
    """Fill X (M+1, 4) from x0 under inputs u (M,); with A (M, 4, 4), B (M, 4)
    of size M also the Jacobians (pass empty arrays to skip them)."""
    f = np.empty(4)
    J = np.empty((4, 4))
    stage, dxs, dus, xi = np.empty((4, 4)), np.empty((4, 4, 4)), np.empty((4, 4)), np.empty(4)
    X[0, :] = x0
    jac = A.shape[0] > 0
    for t in range(u.shape[0]):
        if jac and method == 0:
            _euler_jac_k(k, X[t], u[t], dt, X[t + 1], A[t], B[t], f, J)
        elif jac:
            rk4_jacobian_k(k, X[t], u[t], dt, X[t + 1], A[t], B[t], f, J, stage, dxs, dus, xi)
        elif method == 0:
            euler_k(k, X[t], u[t], dt, X[t + 1])
        else:
            rk4_k(k, X[t], u[t], dt, X[t + 1])


@numba.njit(cache=True)
def terminal_sensitivity_k(A, B, out):
    """out (4, M) = ∂x_M/∂u_t = A_{M-1} ⋯ A_{t+1} B_t, by a backward sweep."""
    M = B.shape[0]
    S = np.eye(4)
    tmp = np.empty((4, 4))
    for t in range(M - 1, -1, -1):
        for i in range(4):
            acc = 0.0
            for j in range(4):
                acc += S[i, j] * B[t, j]
            out[i, t] = acc
        for i in range(4):
            for j in range(4):
                acc = 0.0
                for m in range(4):
                    acc += S[i, m] * A[t, m, j]
                tmp[i, j] = acc
        S[:, :] = tmp


def _method_code(method: str) -> int:
    if method not in METHODS:
        raise ValueError(f"unknown integration method {method!r}; allowed: {sorted(METHODS)}")
    return METHODS[method]


def step(
    x: np.ndarray, u: float, k: np.ndarray, dt: float, method: str = "rk4"
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One step of the discrete model with its Jacobians.

    Parameters
    ----------
    x : (4,) array
        State (θ1, θ2, p1, p2).
    u : float
        Torque (N·m), held over the step.
    k : (13,) array
        Packed model parameters, ``params.packed()``.
    dt : float
        Step (s).
    method : {"euler", "rk4"}

    Returns
    -------
    x_next : (4,) ndarray
    A : (4, 4) ndarray
        ∂x_next/∂x.
    B : (4,) ndarray
        ∂x_next/∂u.
    """
    X, A, B = rollout(x, np.array([u], dtype=float), k, dt, method, jacobians=True)
    return X[1], A[0], B[0]


def rollout(
    x0: np.ndarray,
    u: np.ndarray,
    k: np.ndarray,
    dt: float,
    method: str = "euler",
    jacobians: bool = True,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Simulate the discrete model over a horizon.

    Parameters
    ----------
    x0 : (4,) array
        Initial state (θ1, θ2, p1, p2).
    u : (M,) array
        Inputs (N·m), each held for ``dt``.
    k : (13,) array
        Packed model parameters, ``params.packed()``.
    dt : float
        Sample time (s), > 0.
    method : {"euler", "rk4"}
    jacobians : bool
        Whether to compute A and B; if not, they come back with length 0.

    Returns
    -------
    X : (M+1, 4) ndarray
        States x_0 … x_M.
    A : (M, 4, 4) ndarray
        ∂x_{t+1}/∂x_t.
    B : (M, 4) ndarray
        ∂x_{t+1}/∂u_t.
    """
    u = np.ascontiguousarray(u, dtype=float).reshape(-1)
    m = len(u) if jacobians else 0
    X = np.empty((len(u) + 1, 4))
    A, B = np.empty((m, 4, 4)), np.empty((m, 4))
    rollout_k(np.asarray(k, float), np.asarray(x0, float), u, float(dt), _method_code(method), X, A, B)
    return X, A, B


def terminal_sensitivity(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """∂x_M/∂u (4, M) from the step Jacobians of [`rollout`][rip_gym.model.discrete.rollout]."""
    out = np.empty((4, B.shape[0]))
    terminal_sensitivity_k(np.ascontiguousarray(A), np.ascontiguousarray(B), out)
    return out
