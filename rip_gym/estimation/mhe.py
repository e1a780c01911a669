"""Layer 3: the moving-horizon estimator on the Appendix-B model, its arrival cost from the EKF.

Over the last K samples (``window``), the state z_a at the window's first sample a, in the
EKF's coordinates ([`rip_gym.estimation.ekf`][]: angles, momenta and the arm's disturbance
d), minimizes:

    ‖z_a − z̄_a‖²_(P̄_a⁻¹) + Σ_j ‖y_j − C z_j‖²_(R⁻¹),   z_(j+1) = F(z_j, u_j + d),   j = a … t

with z̄_a, P̄_a the EKF's prediction at a (the arrival cost), y_j the encoder angles, R the
EKF's measurement noise and F the controllers' RK4 map. Within the window the model is
trusted (single shooting: no process noise there, d constant), so the estimate is not the
EKF's; the process noise enters through the arrival cost.

With ``window_noise=True`` the window carries the EKF's process noise as well, four unknowns
w_j a sample: the accelerations' (into the momenta as M(θ2) dt w, G's dependence on θ2 left
out of the Jacobian), the torque's, and the disturbance's random walk, each weighted by the
EKF's variance (``‖w_j‖²_(Q⁻¹)`` added to the cost). That is the full-information problem
whose last state the EKF approximates, and on a model this close to linear over a window
the two agree: it costs some 120 times the EKF for the EKF's estimates
(``experiments/benchmark_estimation.py``).

Each sample takes ``iterations`` Gauss–Newton steps, warm-started from the last window's
solution carried one sample on, the sensitivities ∂z_j/∂(z_a, w) chained from the map's
analytic Jacobian (`rip_gym.model.discrete.rk4_jacobian_k`), the normal equations
solved by Cholesky. The estimate is z_t. When the window is full the EKF that gives the
arrival cost takes its oldest sample, so the filter runs K samples behind.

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
    DT, N, QA1, QA2, QD, QU, R1, R2, ExtendedKalman, ekf_predict_k, ekf_start_k, ekf_update_k, ekf_work_k,
)  # fmt: skip
from rip_gym.model.angles import wrap_k
from rip_gym.model.discrete import rk4_jacobian_k, rk4_k
from rip_gym.model.dynamics import mass_k, velocity_k
from rip_gym.model.linalg import cholesky_k, cholesky_solve_k

__all__ = ["MovingHorizon", "mhe_batch_k", "mhe_solve_k"]

#: Default window: 10 samples, 50 ms at the paper's 5 ms.
WINDOW = 10
#: Default Gauss–Newton steps a sample.
ITERATIONS = 2
#: The noise of a sample in the window: the two accelerations', the torque's and the
#: disturbance's step.
W = 4
# The precision of a noise of no variance: far beyond the measurements' (about 1e6 rad⁻²).
HELD = 1e30


@numba.njit(cache=True)
def _advance_k(k, cfg, z, u, w, x):
    """z ← F(z, u + d + w₃) + G (w₁, w₂) and d ← d + w₄, angles wrapped: w₁, w₂ (rad/s²) the
    accelerations' noise over the sample, into the momenta as M(θ2) dt w (as the EKF's), w₃
    (N·m) the torque's, w₄ (N·m) the disturbance's step; x (4,) scratch."""
    dt, w1, w2 = cfg[DT], w[0], w[1]
    m11, m12, m22, _, _, _, _ = mass_k(k, z[1])
    rk4_k(k, z, u + z[4] + w[2], dt, x)
    z[0], z[1] = wrap_k(x[0]), wrap_k(x[1])
    z[2] = x[2] + dt * (m11 * w1 + m12 * w2)
    z[3] = x[3] + dt * (m12 * w1 + m22 * w2)
    z[4] += w[3]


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
def _priors_k(cfg, nx, nw, prior, info, za, ws, H, g):
    """H, g ← the Hessian and gradient of the arrival cost and the noise's cost at (za, ws)."""
    nv = nx + W * nw
    H[:nv, :nv] = 0.0
    for i in range(nx):
        acc = 0.0
        for j in range(nx):
            dz = za[j] - prior[j]
            acc += info[i, j] * (wrap_k(dz) if j < 2 else dz)
            H[i, j] = info[i, j]
        g[i] = acc
    for s in range(nw):
        for m, q in enumerate((cfg[QA1], cfg[QA2], cfg[QU], cfg[QD] * cfg[DT])):
            precision = 1.0 / q if q > 0.0 else HELD  # a noise of no variance held at 0
            H[nx + W * s + m, nx + W * s + m] = precision
            g[nx + W * s + m] = ws[s, m] * precision


@numba.njit(cache=True)
def _chain_k(k, cfg, nx, nw, s, u, ws, x, Psi, scratch):
    """x ← its next sample, and Ψ = ∂x/∂(z_a, w) with it (row 4: d's): Ψ ← A Ψ + B (∂d + ∂w₃) +
    G ∂(w₁, w₂), ∂d ← ∂d + ∂w₄."""
    Fn, xo, A, B, f, J, stage, dxs, dus, xi = scratch
    dt, nv = cfg[DT], nx + W * nw
    m11, m12, m22, _, _, _, _ = mass_k(k, x[1])
    rk4_jacobian_k(k, x[:4], u + x[4] + (ws[s, 2] if nw else 0.0), dt, xo, A, B, f, J, stage, dxs, dus, xi)
    for i in range(4):
        for j in range(nv):
            acc = B[i] * Psi[4, j]
            for m in range(4):
                acc += A[i, m] * Psi[m, j]
            Fn[i, j] = acc
    Psi[:4, :nv] = Fn[:, :nv]
    x[:4] = xo
    if nw:
        c = nx + W * s
        x[2] += dt * (m11 * ws[s, 0] + m12 * ws[s, 1])
        x[3] += dt * (m12 * ws[s, 0] + m22 * ws[s, 1])
        Psi[2, c], Psi[2, c + 1] = Psi[2, c] + dt * m11, Psi[2, c + 1] + dt * m12
        Psi[3, c], Psi[3, c + 1] = Psi[3, c] + dt * m12, Psi[3, c + 1] + dt * m22
        for i in range(4):
            Psi[i, c + 2] += B[i]
        Psi[4, c + 3] = 1.0
        x[4] += ws[s, 3]


@numba.njit(cache=True)
def mhe_solve_k(k, cfg, nx, noisy, iterations, prior, info, ys, us, ws, count, za, scratch):
    """za, ws ← `iterations` Gauss–Newton steps on the window's cost (module docstring) from
    them; `info` is P̄⁻¹ (nx, nx). False if the normal equations are not positive definite."""
    H, g, L, Psi, x = scratch[:5]
    nw = count - 1 if noisy else 0
    nv = nx + W * nw
    for _ in range(iterations):
        _priors_k(cfg, nx, nw, prior, info, za, ws, H, g)
        x[:] = za
        Psi[:, :nv] = 0.0
        for i in range(nx):
            Psi[i, i] = 1.0
        for s in range(count):
            if s > 0:
                _chain_k(k, cfg, nx, nw, s - 1, us[s - 1], ws, x, Psi, scratch[5:])
            r1 = wrap_k(ys[s, 0] - x[0]) / cfg[R1]
            r2 = wrap_k(ys[s, 1] - x[1]) / cfg[R2]
            for i in range(nv):  # H += Ψ₁ᵀ Ψ₁ / R1 + Ψ₂ᵀ Ψ₂ / R2, g −= Ψᵀ R⁻¹ r
                g[i] -= Psi[0, i] * r1 + Psi[1, i] * r2
                for j in range(nv):
                    H[i, j] += Psi[0, i] * Psi[0, j] / cfg[R1] + Psi[1, i] * Psi[1, j] / cfg[R2]
        if not cholesky_k(H, nv, L):
            return False
        cholesky_solve_k(L, nv, g, g)
        for i in range(nx):
            za[i] -= g[i]
        za[0], za[1] = wrap_k(za[0]), wrap_k(za[1])
        for s in range(nw):
            for m in range(W):
                ws[s, m] -= g[nx + W * s + m]
    return True


@numba.njit(cache=True)
def _slide_k(k, cfg, prior, Pp, za, ys, us, ws, count, work, x):
    """The window's oldest sample goes to the arrival cost's EKF, and za one sample on with it."""
    ekf_update_k(cfg, prior, Pp, ys[0, 0], ys[0, 1], work)
    ekf_predict_k(k, cfg, prior, Pp, us[0], work)
    _advance_k(k, cfg, za, us[0], ws[0], x)
    for s in range(count - 1):
        ys[s, 0], ys[s, 1], us[s] = ys[s + 1, 0], ys[s + 1, 1], us[s + 1]
        ws[s, :] = ws[s + 1, :]


@numba.njit(cache=True)
def _scratch_k(window):
    """The scratch arrays of [`mhe_solve_k`][rip_gym.estimation.mhe.mhe_solve_k] for a window of `window` samples."""
    nv = N + W * (window - 1)
    return (np.empty((nv, nv)), np.empty(nv), np.zeros((nv, nv)), np.empty((N, nv)), np.empty(N),
            np.empty((4, nv)), np.empty(4), np.empty((4, 4)), np.empty(4), np.empty(4), np.empty((4, 4)),
            np.empty((4, 4)), np.empty((4, 4, 4)), np.empty((4, 4)), np.empty(4))  # fmt: skip


@numba.njit(cache=True, nogil=True)
def mhe_batch_k(k, cfg, nx, noisy, iterations, rows, last, measured, starts, out):
    """The estimates `out` (n, 4) of a batch: each env's window takes its last torque and its
    angles and is solved again; one in `starts` (or not started, or no longer finite) starts at
    its measured row, its window that one sample."""
    prior, Pp, za, ys, us, ws, count, ready, restarts, restarted = rows
    window = ys.shape[1]
    work, scratch = ekf_work_k(), _scratch_k(window)
    I5, L5 = np.empty((N, N)), np.zeros((N, N))
    x = np.empty(4)
    for i in range(measured.shape[0]):
        state, restarted[i] = measured[i], False
        for attempt in range(2):
            if attempt or starts[i] or not ready[i]:
                ekf_start_k(k, cfg, state, prior[i], Pp[i])
                za[i, :] = prior[i]
                count[i], ready[i] = 0, True
            else:
                us[i, count[i] - 1] = last[i]
                if count[i] == window:
                    _slide_k(k, cfg, prior[i], Pp[i], za[i], ys[i], us[i], ws[i], count[i], work, x)
                    count[i] -= 1
                ws[i, count[i] - 1, :] = 0.0  # the new sample's noise
            ys[i, count[i], 0], ys[i, count[i], 1] = state[0], state[1]
            count[i] += 1
            solved = _information_k(Pp[i], nx, L5, I5) and mhe_solve_k(
                k, cfg, nx, noisy, iterations, prior[i], I5, ys[i], us[i], ws[i], count[i], za[i], scratch
            )
            if solved and np.all(np.isfinite(za[i])) and np.all(np.isfinite(Pp[i])):
                break
            restarts[i] += 1
            restarted[i] = True
        z = za[i].copy()
        for s in range(count[i] - 1):
            _advance_k(k, cfg, z, us[i, s], ws[i, s], x)
        out[i, 0], out[i, 1] = z[0], z[1]
        out[i, 2], out[i, 3] = velocity_k(k, z[1], z[2], z[3])


class MovingHorizon(ExtendedKalman):
    """The moving-horizon estimator on the controllers' model (``"mhe"``).

    A window whose problem is not positive definite or whose estimate is not finite starts
    again at its reading, and `restarts` counts it.

    Parameters
    ----------
    env : gym.Env
        A rip-gym env or rig: its ``dt`` and its encoders' counts and noise.
    window : int
        Samples K in the window (`WINDOW`); 1 makes it the EKF.
    iterations : int
        Gauss–Newton steps a sample (`ITERATIONS`).
    window_noise : bool
        Whether the window carries the EKF's process noise, four unknowns a sample (module
        docstring); False (the default) trusts the model within the window (single
        shooting: z_a alone is solved for).
    **settings
        The keywords of [`ExtendedKalman`][rip_gym.estimation.ekf.ExtendedKalman] (``params``,
        ``acceleration_noise``, ``disturbance_noise``, ...): its arrival cost's filter, and
        the model and the measurement noise of the window.

    Raises
    ------
    ValueError
        For the EKF's bad settings, a window or iteration count that is not an integer ≥ 1, or
        a `window_noise` that is not a bool.
    """

    name = "mhe"

    def __init__(self, env: gym.Env, *, window: int = WINDOW, iterations: int = ITERATIONS,
                 window_noise: bool = False, **settings: Any) -> None:
        self.window = real("window", window, 1, integer=True)
        self.iterations = real("iterations", iterations, 1, integer=True)
        if not isinstance(window_noise, (bool, np.bool_)):
            raise ValueError(f"window_noise must be True or False, got {window_noise!r}")
        self.window_noise = bool(window_noise)
        super().__init__(env, **settings)

    def _allocate(self, n: int) -> None:
        Estimator._allocate(self, n)  # not the EKF's rows: the window's
        K = self.window
        self._rows = (np.zeros((n, N)), np.zeros((n, N, N)), np.zeros((n, N)), np.zeros((n, K, 2)),
                      np.zeros((n, K)), np.zeros((n, K, W)), np.zeros(n, dtype=np.int64),
                      np.zeros(n, dtype=bool), self.restarts, self.restarted)  # fmt: skip

    def _estimate(self, measured: np.ndarray, starts: np.ndarray, out: np.ndarray) -> None:
        nx = N if self.carries_disturbance else 4
        mhe_batch_k(self.k, self.cfg, nx, self.window_noise, self.iterations, self._rows, self.last, measured,
                    starts, out)  # fmt: skip

    @property
    def disturbance(self) -> np.ndarray:
        """Each env's estimate of the arm's disturbance torque d (N·m) over its window (n,)."""
        return self._rows[2][:, 4].copy()

    @property
    def covariance(self) -> np.ndarray:
        """Each env's arrival-cost covariance P̄ at its window's first sample (n, 5, 5)."""
        return self._rows[1].copy()
