"""Layer 3: the moving-horizon estimator on the Appendix-B model, its arrival cost from the EKF.

Over the last K samples (``window``), the state z_a at the window's first sample a, in the
EKF's coordinates (:mod:`rip_gym.estimation.ekf`: angles, momenta and the arm's disturbance
d), minimizes::

    ‖z_a − z̄_a‖²_(P̄_a⁻¹) + Σ_j ‖y_j − C z_j‖²_(R⁻¹),   z_(j+1) = F(z_j, u_j + d),   j = a … t

with z̄_a, P̄_a the EKF's prediction at a (the arrival cost), y_j the encoder angles, R
the EKF's measurement noise and F the controllers' RK4 map. Within the window the model is
trusted (no process noise: single shooting, which the disturbance state makes less
brittle), so its mean is not the EKF's; its noise enters through the arrival cost. Each
sample takes ``iterations`` Gauss–Newton steps, warm-started from the last window's z_a
carried one sample on, the sensitivities ∂z_j/∂z_a chained from the map's analytic Jacobian
(:func:`rip_gym.model.discrete.rk4_jacobian_k`), the normal equations solved by Cholesky.
The estimate is z_t. When the window is full the EKF that gives the arrival cost takes its
oldest sample, so the filter runs K samples behind.

With a window of one sample the cost is the EKF's update written as a least-squares problem,
and one Gauss–Newton step solves it: the MHE is then the EKF (``tests/test_estimation.py``).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numba
import numpy as np

from rip_gym.checks import real
from rip_gym.estimation.base import Estimator
from rip_gym.estimation.ekf import (
    DT, N, R1, R2, ExtendedKalman, ekf_predict_k, ekf_start_k, ekf_update_k, ekf_work_k,
)  # fmt: skip
from rip_gym.model.angles import wrap_k
from rip_gym.model.discrete import rk4_jacobian_k, rk4_k
from rip_gym.model.dynamics import velocity_k
from rip_gym.model.linalg import cholesky_k, cholesky_solve_k

__all__ = ["MovingHorizon", "mhe_batch_k", "mhe_solve_k"]

#: Default window: 10 samples, 50 ms at the paper's 5 ms.
WINDOW = 10
#: Default Gauss–Newton steps a sample.
ITERATIONS = 2


@numba.njit(cache=True)
def _advance_k(k, dt, z, u, x):
    """z ← F(z, u + d), angles wrapped; x (4,) scratch."""
    rk4_k(k, z, u + z[4], dt, x)
    z[0], z[1], z[2], z[3] = wrap_k(x[0]), wrap_k(x[1]), x[2], x[3]


@numba.njit(cache=True)
def _information_k(P, nx, L, I):
    """I[:nx, :nx] ← P[:nx, :nx]⁻¹; False if P is not positive definite."""
    if not cholesky_k(P, nx, L):
        return False
    e = np.empty(nx)
    for c in range(nx):
        e[:] = 0.0
        e[c] = 1.0
        cholesky_solve_k(L, nx, e, e)
        for r in range(nx):
            I[r, c] = e[r]
    return True


@numba.njit(cache=True)
def mhe_solve_k(k, cfg, nx, iterations, prior, info, ys, us, count, za, scratch):
    """za ← `iterations` Gauss–Newton steps on the window's cost (module docstring) from za;
    `info` is P̄⁻¹ (nx, nx). False if the normal equations are not positive definite."""
    H, g, L, Phi, T, F, x, A, B, f, J, stage, dxs, dus, xi = scratch
    dt = cfg[DT]
    for _ in range(iterations):
        for i in range(nx):  # the arrival cost's terms
            acc = 0.0
            for j in range(nx):
                dz = za[j] - prior[j]
                acc += info[i, j] * (wrap_k(dz) if j < 2 else dz)
                H[i, j] = info[i, j]
            g[i] = acc
        x[:] = za
        Phi[:, :] = 0.0
        for i in range(nx):
            Phi[i, i] = 1.0
        for s in range(count):
            if s > 0:  # x ← F(x), Φ ← ∂F/∂z Φ
                rk4_jacobian_k(k, x[:4], us[s - 1] + x[4], dt, T[0, :4], A, B, f, J, stage, dxs, dus, xi)
                x[:4] = T[0, :4]
                for i in range(4):
                    for j in range(nx):
                        acc = B[i] * Phi[4, j] if nx > 4 else 0.0
                        for m in range(4):
                            acc += A[i, m] * Phi[m, j]
                        F[i, j] = acc
                Phi[:4, :nx] = F[:4, :nx]
            r1 = wrap_k(ys[s, 0] - x[0]) / cfg[R1]
            r2 = wrap_k(ys[s, 1] - x[1]) / cfg[R2]
            for i in range(nx):  # H += Φ₁ᵀ Φ₁ / R1 + Φ₂ᵀ Φ₂ / R2, g −= Φᵀ R⁻¹ r
                g[i] -= Phi[0, i] * r1 + Phi[1, i] * r2
                for j in range(nx):
                    H[i, j] += Phi[0, i] * Phi[0, j] / cfg[R1] + Phi[1, i] * Phi[1, j] / cfg[R2]
        if not cholesky_k(H, nx, L):
            return False
        cholesky_solve_k(L, nx, g, g)
        for i in range(nx):
            za[i] -= g[i]
        za[0], za[1] = wrap_k(za[0]), wrap_k(za[1])
    return True


@numba.njit(cache=True)
def _slide_k(k, cfg, prior, Pp, za, ys, us, count, work, x):
    """The window's oldest sample goes to the arrival cost's EKF, and za one sample on with it."""
    ekf_update_k(cfg, prior, Pp, ys[0, 0], ys[0, 1], work)
    ekf_predict_k(k, cfg, prior, Pp, us[0], work)
    _advance_k(k, cfg[DT], za, us[0], x)
    for s in range(count - 1):
        ys[s, 0], ys[s, 1], us[s] = ys[s + 1, 0], ys[s + 1, 1], us[s + 1]


@numba.njit(cache=True, nogil=True)
def mhe_batch_k(k, cfg, nx, iterations, rows, last, measured, starts, out):
    """The estimates `out` (n, 4) of a batch: each env's window takes its last torque and its
    angles and is solved again; one in `starts` (or not started, or no longer finite) starts at
    its measured row, its window that one sample."""
    prior, Pp, za, ys, us, count, ready, restarts = rows
    window = ys.shape[1]
    work = ekf_work_k()
    I5, L5 = np.empty((N, N)), np.zeros((N, N))
    scratch = (np.empty((N, N)), np.empty(N), np.zeros((N, N)), np.empty((N, N)), np.empty((1, N)),
               np.empty((N, N)), np.empty(N), np.empty((4, 4)), np.empty(4), np.empty(4), np.empty((4, 4)),
               np.empty((4, 4)), np.empty((4, 4, 4)), np.empty((4, 4)), np.empty(4))  # fmt: skip
    x = np.empty(4)
    for i in range(measured.shape[0]):
        state = measured[i]
        for attempt in range(2):
            if attempt or starts[i] or not ready[i]:
                ekf_start_k(k, cfg, state, prior[i], Pp[i])
                za[i, :] = prior[i]
                count[i], ready[i] = 0, True
            else:
                us[i, count[i] - 1] = last[i]
                if count[i] == window:
                    _slide_k(k, cfg, prior[i], Pp[i], za[i], ys[i], us[i], count[i], work, x)
                    count[i] -= 1
            ys[i, count[i], 0], ys[i, count[i], 1] = state[0], state[1]
            count[i] += 1
            solved = _information_k(Pp[i], nx, L5, I5) and mhe_solve_k(
                k, cfg, nx, iterations, prior[i], I5, ys[i], us[i], count[i], za[i], scratch
            )
            if solved and np.all(np.isfinite(za[i])) and np.all(np.isfinite(Pp[i])):
                break
            restarts[i] += 1
        z = za[i].copy()
        for s in range(count[i] - 1):
            _advance_k(k, cfg[DT], z, us[i, s], x)
        out[i, 0], out[i, 1] = z[0], z[1]
        out[i, 2], out[i, 3] = velocity_k(k, z[1], z[2], z[3])


class MovingHorizon(ExtendedKalman):
    """The moving-horizon estimator on the controllers' model (``"mhe"``).

    A window whose problem is not positive definite or whose estimate is not finite starts
    again at its reading, and :attr:`restarts` counts it.

    Parameters
    ----------
    env : gym.Env
        A rip-gym env or rig: its ``dt`` and its encoders' counts and noise.
    window : int
        Samples K in the window (:data:`WINDOW`); 1 makes it the EKF.
    iterations : int
        Gauss–Newton steps a sample (:data:`ITERATIONS`).
    **settings
        The keywords of :class:`~rip_gym.estimation.ekf.ExtendedKalman` (``params``,
        ``acceleration_noise``, ``disturbance_noise``, ...): its arrival cost's filter, and
        the model and the measurement noise of the window.

    Raises
    ------
    ValueError
        For the EKF's bad settings, or a window or iteration count that is not an integer ≥ 1.
    """

    name = "mhe"

    def __init__(self, env: gym.Env, *, window: int = WINDOW, iterations: int = ITERATIONS,
                 **settings: Any) -> None:
        self.window = real("window", window, 1, integer=True)
        self.iterations = real("iterations", iterations, 1, integer=True)
        super().__init__(env, **settings)

    def _allocate(self, n: int) -> None:
        Estimator._allocate(self, n)  # not the EKF's rows: the window's
        K = self.window
        self._rows = (np.zeros((n, N)), np.zeros((n, N, N)), np.zeros((n, N)), np.zeros((n, K, 2)),
                      np.zeros((n, K)), np.zeros(n, dtype=np.int64), np.zeros(n, dtype=bool),
                      np.zeros(n, dtype=np.int64))  # fmt: skip
        self.restarts = self._rows[7]

    def _estimate(self, measured: np.ndarray, starts: np.ndarray, out: np.ndarray) -> None:
        nx = N if self.carries_disturbance else 4
        mhe_batch_k(self.k, self.cfg, nx, self.iterations, self._rows, self.last, measured, starts, out)

    @property
    def disturbance(self) -> np.ndarray:
        """Each env's estimate of the arm's disturbance torque d (N·m) over its window (n,)."""
        return self._rows[2][:, 4].copy()

    @property
    def covariance(self) -> np.ndarray:
        """Each env's arrival-cost covariance P̄ at its window's first sample (n, 5, 5)."""
        return self._rows[1].copy()
