"""Layer 3: the unscented Kalman filter on the Appendix-B model: the EKF's state, noise and update,
its prediction by sigma points instead of the Jacobian.

The state, the noise and the measurement are the EKF's ([`rip_gym.estimation.ekf`][]). The
prediction carries the sigma points of (z, w), the state and the torque's noise w, through
the controllers' RK4 map (`rip_gym.model.discrete.rk4_k`) with the torque ``u + d + w``,
and takes their mean and covariance; the accelerations' noise and the disturbance's random
walk are then added as the EKF adds them. The points are the symmetric set ``x̄ ± √n Lᵢ``
(n the size of (z, w), L the Cholesky factor of its covariance), each of weight 1/(2n): the
unscented transform with α = 1, β = 0, κ = 0 (the cubature rule), whose weights are all
positive, so the predicted covariance stays positive semi-definite. Angles are averaged as
deviations from the first point's, wrapped. The measurement is linear in the state (the two
angles), so the update is the EKF's, exactly.

With ``disturbance_noise`` 0 the disturbance is not a state (it stays 0), and with
``torque_noise`` 0 the torque's noise is not one: n is 4 to 6.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from rip_gym.estimation.ekf import (
    DT, N, QU, ExtendedKalman, add_process_noise_k, ekf_correct_k, ekf_start_k, ekf_work_k,
)  # fmt: skip
from rip_gym.model.angles import wrap_k
from rip_gym.model.discrete import rk4_k
from rip_gym.model.linalg import cholesky_k

__all__ = ["UnscentedKalman", "ukf_batch_k", "ukf_predict_k"]

#: The largest (z, w): five states and the torque's noise.
NA = N + 1


@numba.njit(cache=True)
def ukf_predict_k(k, cfg, z, P, u, nz, work):
    """z, P ← the prediction over one sample with the torque u (N·m) held; `nz` states (4, or 5
    with the disturbance). False if the covariance is not positive definite (z, P untouched)."""
    S, L, X, x = work
    na = nz + (1 if cfg[QU] > 0.0 else 0)
    S[:, :] = 0.0
    for i in range(nz):
        for j in range(nz):
            S[i, j] = P[i, j]
    if na > nz:
        S[nz, nz] = cfg[QU]
    if not cholesky_k(S, na, L):
        return False
    c = math.sqrt(float(na))
    for p in range(2 * na):
        sign = 1.0 if p < na else -1.0
        col = p % na
        for i in range(nz):
            x[i] = z[i] + sign * c * L[i, col]
        d = x[4] if nz > 4 else z[4]
        w = sign * c * L[nz, col] if na > nz else 0.0
        rk4_k(k, x, u + d + w, cfg[DT], X[p])
        X[p, 4] = d
    w = 1.0 / (2 * na)
    ref1, ref2 = X[0, 0], X[0, 1]
    for i in range(nz):
        acc = 0.0
        for p in range(2 * na):
            acc += w * (X[p, i] - (ref1 if i == 0 else ref2 if i == 1 else 0.0))
        z[i] = acc
    for p in range(2 * na):  # the deviations from the mean, angles wrapped
        X[p, 0] = wrap_k(X[p, 0] - ref1) - z[0]
        X[p, 1] = wrap_k(X[p, 1] - ref2) - z[1]
        for i in range(2, nz):
            X[p, i] -= z[i]
    z[0] = wrap_k(ref1 + z[0])
    z[1] = wrap_k(ref2 + z[1])
    P[:, :] = 0.0
    for i in range(nz):
        for j in range(nz):
            acc = 0.0
            for p in range(2 * na):
                acc += X[p, i] * X[p, j]
            P[i, j] = w * acc
    add_process_noise_k(k, cfg, z, P)
    return True


@numba.njit(cache=True, nogil=True)
def ukf_batch_k(k, cfg, nz, rows, last, measured, starts, out):
    """The estimates `out` (n, 4) of a batch, as [`rip_gym.estimation.ekf.ekf_batch_k`][] with
    the unscented prediction; a covariance that is no longer positive definite starts again."""
    z, P, ready, restarts, restarted = rows
    work = ekf_work_k()
    sigma = (np.empty((NA, NA)), np.zeros((NA, NA)), np.empty((2 * NA, N)), np.empty(N))
    for i in range(measured.shape[0]):
        if starts[i] or not ready[i]:
            ekf_start_k(k, cfg, measured[i], z[i], P[i])
            ready[i] = True
        elif not ukf_predict_k(k, cfg, z[i], P[i], last[i], nz, sigma):
            P[i, 0, 0] = np.nan  # the correction below starts it again and counts it
        restarted[i] = ekf_correct_k(k, cfg, measured[i], z[i], P[i], work, out[i]) == 1
        restarts[i] += restarted[i]


class UnscentedKalman(ExtendedKalman):
    """The unscented Kalman filter on the controllers' model (``"ukf"``).

    It takes the settings of [`ExtendedKalman`][rip_gym.estimation.ekf.ExtendedKalman], which it is but
    for the prediction (module docstring), and has its attributes.
    """

    name = "ukf"

    def _estimate(self, measured: np.ndarray, starts: np.ndarray, out: np.ndarray) -> None:
        nz = N if self.carries_disturbance else 4
        ukf_batch_k(self.k, self.cfg, nz, self._rows, self.last, measured, starts, out)
