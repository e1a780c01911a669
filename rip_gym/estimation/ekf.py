"""Layer 3: the extended Kalman filter on the Appendix-B model, with the arm's disturbance torque as a state.

The state is the model's Hamiltonian one and a torque on the arm:

    z = (θ1, θ2, p1, p2, d),   p = M(θ2) θ̇,   ṗ1 = u + d − Fv1 θ̇1,   ḋ = white noise

predicted over a sample by the controllers' RK4 map (`rip_gym.model.discrete.rk4_jacobian_k`,
viscous friction only) with its analytic Jacobian, the torque ``u`` that the plant held and
``d`` added to it. ``d`` stands for what the model leaves out on the arm, mostly the Coulomb
friction (about ±0.008 N·m): with ``disturbance_noise`` 0 (the default) it stays 0 and the
filter is a plain EKF of the four states. The encoders measure the two angles, a linear
output, so the update is the linear Kalman filter's with the innovation wrapped; the
covariance is updated in Joseph form, which keeps it symmetric and positive definite.

Noise, per sample of ``dt``: the torque's (``torque_noise`` N·m, through ∂z⁺/∂u), the
accelerations' (``acceleration_noise`` rad/s² on θ̈1, θ̈2, entering the momenta as
``M(θ2) dt a``, as the linear filter's enter the speeds) and the disturbance's random walk
(``disturbance_noise`` N·m/√s); the angles' (rad) of the encoders' rounding and the env's
noise ([`angle_noise_of`][rip_gym.estimation.kalman.angle_noise_of]).

An env starts at its measured row: the angles, the momenta of the env's velocity estimates,
``d = 0``, with standard deviations of the angles' noise, ``initial_velocity_std`` and
``initial_disturbance_std``. A filter whose estimate or covariance stops being finite starts
again at its next reading, and `ExtendedKalman.restarts` counts it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import gymnasium as gym
import numba
import numpy as np

from rip_gym.checks import real
from rip_gym.estimation.base import Estimator, env_sensing
from rip_gym.estimation.kalman import ACCELERATION_NOISE, angle_noise_of, positive_pair
from rip_gym.model.angles import wrap_k
from rip_gym.model.discrete import rk4_jacobian_k
from rip_gym.model.dynamics import mass_k, momentum_k, velocity_k, with_coulomb
from rip_gym.model.params import PendulumParams, get_params

__all__ = [
    "TORQUE_NOISE", "ExtendedKalman", "add_process_noise_k", "ekf_batch_k", "ekf_correct_k", "ekf_predict_k",
    "ekf_start_k", "ekf_update_k", "ekf_work_k",
]  # fmt: skip

#: Std (N·m) of the torque's noise a sample: the size of the arm's Coulomb friction, which
#: the model leaves out, so the filter does not trust its torque more than that.
TORQUE_NOISE = 0.008
#: The filter's state size: (θ1, θ2, p1, p2, d).
N = 5
# cfg, the filter's constants: dt, the angles' variances (2), the torque's variance, the
# accelerations' variances (2), the disturbance's variance a second, the initial velocity
# and disturbance variances.
DT, R1, R2, QU, QA1, QA2, QD, V0, D0 = range(9)


@numba.njit(cache=True)
def ekf_start_k(k, cfg, state, z, P):
    """z (5,), P (5, 5) ← the start at the measured (θ1, θ2, θ̇1, θ̇2)."""
    z[0] = wrap_k(state[0])
    z[1] = wrap_k(state[1])
    z[2], z[3] = momentum_k(k, state[1], state[2], state[3])
    z[4] = 0.0
    m11, m12, m22, _, _, _, _ = mass_k(k, state[1])
    P[:, :] = 0.0
    P[0, 0], P[1, 1], P[4, 4] = cfg[R1], cfg[R2], cfg[D0]
    # the momenta's covariance M (V0 I) Mᵀ
    P[2, 2] = cfg[V0] * (m11 * m11 + m12 * m12)
    P[2, 3] = P[3, 2] = cfg[V0] * (m11 * m12 + m12 * m22)
    P[3, 3] = cfg[V0] * (m12 * m12 + m22 * m22)


@numba.njit(cache=True)
def ekf_predict_k(k, cfg, z, P, u, work):
    """z, P ← the prediction over one sample with the torque u (N·m) held."""
    A, F, T, B, x, f, J, stage, dxs, dus, xi, _ = work
    dt = cfg[DT]
    rk4_jacobian_k(k, z[:4], u + z[4], dt, x, A, B, f, J, stage, dxs, dus, xi)
    # F = ∂z⁺/∂z: the map's Jacobian, with d entering as u does
    F[:, :] = 0.0
    for i in range(4):
        for j in range(4):
            F[i, j] = A[i, j]
        F[i, 4] = B[i]
    F[4, 4] = 1.0
    for i in range(4):
        z[i] = x[i]
    # T = F P, then P = T Fᵀ + Q
    for i in range(N):
        for j in range(N):
            acc = 0.0
            for m in range(N):
                acc += F[i, m] * P[m, j]
            T[i, j] = acc
    for i in range(N):
        for j in range(N):
            acc = 0.0
            for m in range(N):
                acc += T[i, m] * F[j, m]
            P[i, j] = acc + cfg[QU] * (B[i] if i < 4 else 0.0) * (B[j] if j < 4 else 0.0)
    add_process_noise_k(k, cfg, z, P)


@numba.njit(cache=True)
def add_process_noise_k(k, cfg, z, P):
    """P += the accelerations' noise a sample (through M(θ2) dt into the momenta) and the
    disturbance's random walk."""
    dt = cfg[DT]
    m11, m12, m22, _, _, _, _ = mass_k(k, z[1])
    dt2 = dt * dt
    P[2, 2] += dt2 * (m11 * m11 * cfg[QA1] + m12 * m12 * cfg[QA2])
    P[2, 3] += dt2 * (m11 * m12 * cfg[QA1] + m12 * m22 * cfg[QA2])
    P[3, 2] += dt2 * (m11 * m12 * cfg[QA1] + m12 * m22 * cfg[QA2])
    P[3, 3] += dt2 * (m12 * m12 * cfg[QA1] + m22 * m22 * cfg[QA2])
    P[4, 4] += cfg[QD] * dt


@numba.njit(cache=True)
def ekf_update_k(cfg, z, P, y1, y2, work):
    """z, P ← the update with the angles y1, y2 (rad): the Kalman gain of y = (θ1, θ2) + noise,
    the innovation wrapped, the covariance in Joseph form."""
    L, T, K = work[1], work[2], work[11]
    s00, s01, s11 = P[0, 0] + cfg[R1], P[0, 1], P[1, 1] + cfg[R2]
    det = s00 * s11 - s01 * s01
    n1 = wrap_k(y1 - z[0])
    n2 = wrap_k(y2 - z[1])
    for i in range(N):  # K = P Cᵀ S⁻¹
        K[i, 0] = (P[i, 0] * s11 - P[i, 1] * s01) / det
        K[i, 1] = (P[i, 1] * s00 - P[i, 0] * s01) / det
        z[i] += K[i, 0] * n1 + K[i, 1] * n2
    z[0] = wrap_k(z[0])
    z[1] = wrap_k(z[1])
    for i in range(N):  # L = I − K C
        for j in range(N):
            L[i, j] = (1.0 if i == j else 0.0) - (K[i, j] if j < 2 else 0.0)
    for i in range(N):  # T = L P
        for j in range(N):
            acc = 0.0
            for m in range(N):
                acc += L[i, m] * P[m, j]
            T[i, j] = acc
    for i in range(N):  # P = T Lᵀ + K R Kᵀ
        for j in range(N):
            acc = 0.0
            for m in range(N):
                acc += T[i, m] * L[j, m]
            P[i, j] = acc + K[i, 0] * cfg[R1] * K[j, 0] + K[i, 1] * cfg[R2] * K[j, 1]


@numba.njit(cache=True)
def _finite_k(z, P):
    for i in range(N):
        if not np.isfinite(z[i]):
            return False
        for j in range(N):
            if not np.isfinite(P[i, j]):
                return False
    return True


@numba.njit(cache=True)
def ekf_work_k():
    """The scratch arrays of [`ekf_predict_k`][rip_gym.estimation.ekf.ekf_predict_k] and [`ekf_update_k`][rip_gym.estimation.ekf.ekf_update_k]."""
    return (np.empty((4, 4)), np.empty((N, N)), np.empty((N, N)), np.empty(4), np.empty(4), np.empty(4),
            np.empty((4, 4)), np.empty((4, 4)), np.empty((4, 4, 4)), np.empty((4, 4)), np.empty(4),
            np.empty((N, 2)))  # fmt: skip


@numba.njit(cache=True)
def ekf_correct_k(k, cfg, state, z, P, work, out):
    """z, P ← the update with the measured row `state`, started again from it if no longer
    finite; `out` (4,) ← the estimate (θ1, θ2, θ̇1, θ̇2). Returns 1 for a restart, else 0."""
    ekf_update_k(cfg, z, P, state[0], state[1], work)
    restarted = 0
    if not _finite_k(z, P):
        ekf_start_k(k, cfg, state, z, P)
        ekf_update_k(cfg, z, P, state[0], state[1], work)
        restarted = 1
    out[0], out[1] = z[0], z[1]
    out[2], out[3] = velocity_k(k, z[1], z[2], z[3])
    return restarted


@numba.njit(cache=True, nogil=True)
def ekf_batch_k(k, cfg, rows, last, measured, starts, out):
    """The estimates `out` (n, 4) of a batch: each env predicts with its last torque and takes its
    angles; one in `starts` (or not started, or no longer finite) starts at its measured row."""
    z, P, ready, restarts, restarted = rows
    work = ekf_work_k()
    for i in range(measured.shape[0]):
        if starts[i] or not ready[i]:
            ekf_start_k(k, cfg, measured[i], z[i], P[i])
            ready[i] = True
        else:
            ekf_predict_k(k, cfg, z[i], P[i], last[i], work)
        restarted[i] = ekf_correct_k(k, cfg, measured[i], z[i], P[i], work, out[i]) == 1
        restarts[i] += restarted[i]


class ExtendedKalman(Estimator):
    """The extended Kalman filter on the controllers' model (``"ekf"``).

    Parameters
    ----------
    env : gym.Env
        A rip-gym env or rig: its ``dt`` and its encoders' counts and noise.
    params : str, PendulumParams or mapping
        The model's parameters (``rip_gym.model.params.get_params``).
    acceleration_noise : pair of floats
        Process noise (rad/s²) on (θ̈1, θ̈2), as the linear filter's
        (`ACCELERATION_NOISE`).
    torque_noise : float
        Std (N·m) of the torque's noise a sample (`TORQUE_NOISE`).
    disturbance_noise : float
        Random walk (N·m/√s) of the arm's disturbance torque; 0 (default): no disturbance state.
    angle_noise : float, pair of floats or None
        Measurement-noise std (rad) of each angle; None: the env's encoders'
        ([`angle_noise_of`][rip_gym.estimation.kalman.angle_noise_of]).
    initial_velocity_std, initial_disturbance_std : float
        Std (rad/s, N·m) of the start's velocities and disturbance.
    coulomb_width : float or None
        The model carries the Coulomb friction of `params`, its sign smoothed over ± this
        many rad/s ([`rip_gym.model.dynamics.with_coulomb`][]); None (default): viscous only.

    Attributes
    ----------
    carries_disturbance : bool
        Whether d is estimated (``disturbance_noise`` > 0) or stays 0.

    Raises
    ------
    ValueError
        For a noise that is negative or not finite, or an angle noise that is not > 0
        (a covariance that is not positive definite).
    """

    name = "ekf"

    def __init__(
        self,
        env: gym.Env,
        params: str | PendulumParams | Mapping[str, float] | None = "default",
        acceleration_noise: Sequence[float] = ACCELERATION_NOISE,
        torque_noise: float = TORQUE_NOISE,
        disturbance_noise: float = 0.0,
        angle_noise: float | Sequence[float] | None = None,
        initial_velocity_std: float = 5.0,
        initial_disturbance_std: float = 0.01,
        coulomb_width: float | None = None,
    ) -> None:
        self.params = get_params(params)
        self.k = self.params.packed() if coulomb_width is None else with_coulomb(self.params.packed(), coulomb_width)
        dt = env_sensing(env)[0]
        accel = positive_pair("acceleration_noise", acceleration_noise)
        angle = angle_noise_of(env, angle_noise)
        torque, disturbance, v0, d0 = (
            real(name, value, 0.0) for name, value in (
                ("torque_noise", torque_noise), ("disturbance_noise", disturbance_noise),
                ("initial_velocity_std", initial_velocity_std), ("initial_disturbance_std", initial_disturbance_std),
            )
        )  # fmt: skip
        self.carries_disturbance = disturbance > 0
        d0 = d0 if self.carries_disturbance else 0.0  # no disturbance state: d stays 0
        self.cfg = np.array([dt, *(angle * angle), torque * torque, *(accel * accel), disturbance * disturbance,
                             v0 * v0, d0 * d0])  # fmt: skip
        super().__init__(dt)

    def _allocate(self, n: int) -> None:
        super()._allocate(n)
        self._rows = (np.zeros((n, N)), np.zeros((n, N, N)), np.zeros(n, dtype=bool), self.restarts,
                      self.restarted)  # fmt: skip

    def _estimate(self, measured: np.ndarray, starts: np.ndarray, out: np.ndarray) -> None:
        ekf_batch_k(self.k, self.cfg, self._rows, self.last, measured, starts, out)

    @property
    def disturbance(self) -> np.ndarray:
        """Each env's estimate of the arm's disturbance torque d (N·m) (n,)."""
        return self._rows[0][:, 4].copy()

    @property
    def covariance(self) -> np.ndarray:
        """Each env's covariance of (θ1, θ2, p1, p2, d) after the last update (n, 5, 5)."""
        return self._rows[1].copy()
