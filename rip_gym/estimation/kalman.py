"""Layer 3: the linear observer: a steady-state Kalman filter on the encoder angles about the upright.

The balancer's filter ([`LQRBalancer`][rip_gym.policies.balancer.LQRBalancer], the paper's
"full-order linear observer"), and the estimator ``"kalman"`` for any policy. Its model
is the upright linearization of its parameter set, discretized with a zero-order hold at
the env's ``dt`` (exact for the env's held torque), in error coordinates:

    x = (wrap(θ1 − θ1_ref), wrap(θ2 − π/2), θ̇1, θ̇2)
    x̂[k|k]   = x̂[k|k−1] + M (y[k] − C x̂[k|k−1])      y: the two angles
    x̂[k+1|k] = Ad x̂[k|k] + Bd u[k]

The arm reference θ1_ref is the arm angle where the filter starts, and the innovation is
wrapped, so wrapped readings and arm windings change nothing. Far from the upright the
linear model is wrong, and so is the estimate: the filter is a balancer's, used elsewhere
to show what the nonlinear ones ([`rip_gym.estimation.ekf`][]) gain.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import gymnasium as gym
import numba
import numpy as np

from rip_gym.estimation.base import Estimator, env_sensing
from rip_gym.model import linalg
from rip_gym.model.angles import wrap_k
from rip_gym.model.dynamics import discretize, linearize
from rip_gym.model.params import PendulumParams, get_params

__all__ = [
    "ACCELERATION_NOISE",
    "MEASURED",
    "KalmanEstimator",
    "angle_noise_of",
    "filter_initialize_k",
    "filter_predict_k",
    "filter_update_k",
    "kalman_batch_k",
    "kalman_gain",
    "observer_gain",
    "positive_pair",
    "quantization_std",
    "upright_model",
    "velocity_noise_input",
]

#: Output matrix: the encoders measure the two angles, nothing else.
MEASURED = np.eye(2, 4)


#: Process noise of the filter: standard deviations (rad/s²) of white accelerations on
#: (θ̈1, θ̈2). They stand for what the model leaves out: Coulomb friction (0.008 N·m
#: is 5 rad/s² on the arm and 13 rad/s² on the pendulum through B) and parameter error
#: (10 % of the pendulum's gravity term at 0.1 rad is 3 rad/s²). Larger values give a
#: faster, noisier filter.
ACCELERATION_NOISE = (10.0, 20.0)


@numba.njit(cache=True)
def filter_update_k(M, prior, e1, e2, post):
    """The filter's measurement update: x̂[k|k] into ``post`` from the prediction ``prior`` (4,)
    and the measured angle errors e1, e2 (rad)."""
    # The innovation is wrapped, so wrapped readings and arm windings cancel out.
    n1 = wrap_k(e1 - prior[0])
    n2 = wrap_k(e2 - prior[1])
    for i in range(4):
        post[i] = prior[i] + M[i, 0] * n1 + M[i, 1] * n2
    post[0] = wrap_k(post[0])
    post[1] = wrap_k(post[1])


@numba.njit(cache=True)
def filter_predict_k(Ad, Bd, post, u, prior):
    """The filter's time update: ``prior`` ← x̂[k+1|k] = Ad x̂[k|k] + Bd u for the applied torque u (N·m)."""
    for i in range(4):
        acc = Bd[i] * u
        for j in range(4):
            acc += Ad[i, j] * post[j]
        prior[i] = acc


@numba.njit(cache=True)
def filter_initialize_k(state, prior):
    """``prior`` (4,) ← the measured (θ1, θ2, θ̇1, θ̇2) in error coordinates, the arm reference its θ1."""
    prior[0] = 0.0
    prior[1] = wrap_k(state[1] - np.pi / 2)
    prior[2] = state[2]
    prior[3] = state[3]


@numba.njit(cache=True, nogil=True)
def kalman_batch_k(consts, rows, last, measured, starts, out):
    """The estimates `out` (n, 4) of a batch: each env predicts with its last torque, then takes
    its angles; an env in `starts` (or not started) starts at its measured row instead."""
    Ad, Bd, M = consts
    prior, post, reference, ready = rows
    for i in range(measured.shape[0]):
        state = measured[i]
        if starts[i] or not ready[i]:
            reference[i] = state[0]
            filter_initialize_k(state, prior[i])
            ready[i] = True
        else:
            filter_predict_k(Ad, Bd, post[i], last[i], prior[i])
        filter_update_k(M, prior[i], state[0] - reference[i], state[1] - np.pi / 2, post[i])
        out[i, 0] = wrap_k(reference[i] + post[i, 0])
        out[i, 1] = wrap_k(np.pi / 2 + post[i, 1])
        out[i, 2] = post[i, 2]
        out[i, 3] = post[i, 3]


def upright_model(params: PendulumParams, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Discrete upright linearization: ``Ad, Bd = upright_model(params, dt)``.

    Parameters
    ----------
    params : PendulumParams
        The model's parameters (Coulomb friction is not in the linear model).
    dt : float
        Sampling time (s); the torque is held over each sample (zero-order hold).

    Returns
    -------
    Ad : (4, 4) ndarray
    Bd : (4, 1) ndarray
        ``δx[k+1] = Ad δx[k] + Bd u[k]`` in (θ1, θ2, θ̇1, θ̇2) about upright at rest.
    """
    return discretize(*linearize(params, np.pi / 2), dt)


def velocity_noise_input(dt: float) -> np.ndarray:
    """Process-noise input G (4, 2): white accelerations enter the speeds, ``dt`` per sample."""
    G = np.zeros((4, 2))
    G[2, 0] = G[3, 1] = dt
    return G


def quantization_std(counts: int) -> float:
    """Standard deviation (rad) of an encoder's rounding error, uniform over one count."""
    if counts < 1:
        raise ValueError(f"counts must be a positive integer, got {counts!r}")
    return 2.0 * np.pi / counts / math.sqrt(12.0)


def kalman_gain(
    Ad: np.ndarray, G: np.ndarray, C: np.ndarray, QN: np.ndarray, RN: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Steady-state Kalman filter in current form: ``M, P, E = kalman_gain(...)``.

    For ``x[k+1] = Ad x[k] + Bd u[k] + G w[k]``, ``y[k] = C x[k] + v[k]`` with
    covariances ``E[w wᵀ] = QN``, ``E[v vᵀ] = RN``, the filter is:

        x̂[k|k]   = x̂[k|k−1] + M (y[k] − C x̂[k|k−1])
        x̂[k+1|k] = Ad x̂[k|k] + Bd u[k]

    Returns
    -------
    M : (4, 2) ndarray
        Measurement-update gain ``P Cᵀ (C P Cᵀ + RN)⁻¹``; the predictor-form gain of
        ``control.dlqe`` is ``L = Ad M``.
    P : (4, 4) ndarray
        Steady-state covariance of the prediction error x − x̂[k|k−1].
    E : (4,) ndarray
        Eigenvalues of the error dynamics, of ``Ad − Ad M C`` (those of
        ``(I − M C) Ad``, the update error's, are the same; from LAPACK, for reading only).

    Notes
    -----
    P is ``control.dlqe``'s, the dual Riccati equation's solution, computed in a fixed
    order of operations ([`rip_gym.model.linalg`][]) as [`lqr_gain`][rip_gym.model.linalg.lqr_gain]'s.
    """
    Ad, G, C, QN, RN = (np.asarray(m, dtype=float) for m in (Ad, G, C, QN, RN))
    P = linalg.dare(Ad.T, C.T, linalg.matmul(G, linalg.matmul(QN, G.T)), RN)
    CP = linalg.matmul(C, P)
    M = linalg.solve(linalg.matmul(CP, C.T) + RN, CP).T  # P Cᵀ (C P Cᵀ + RN)⁻¹, P symmetric
    # portable: the poles are for reading
    return M, P, np.linalg.eigvals(Ad - linalg.matmul(Ad, linalg.matmul(M, C)))


def positive_pair(name: str, value: float | Sequence[float]) -> np.ndarray:
    """`value`, one number for both or two, as a float array (2,).

    Raises
    ------
    ValueError
        Unless both are finite and > 0.
    """
    v = np.broadcast_to(np.asarray(value, dtype=float), (2,)).copy()
    if not np.all(np.isfinite(v) & (v > 0)):
        raise ValueError(f"{name} must be one or two finite numbers > 0, got {value!r}")
    return v


def angle_noise_of(env: gym.Env, angle_noise: float | Sequence[float] | None = None) -> np.ndarray:
    """Measurement-noise std (rad) of each angle: `angle_noise` if given (checked by
    [`positive_pair`][rip_gym.estimation.kalman.positive_pair]), else that of `env`'s encoders: the rounding of a count
    ([`quantization_std`][rip_gym.estimation.kalman.quantization_std]) and the env's angle noise, added as variances; an ideal
    encoder without noise is given the rounding of a 1024-count one, so a filter still trusts
    its model a little."""
    if angle_noise is not None:
        return positive_pair("angle_noise", angle_noise)
    _, counts, noise = env_sensing(env)
    rounding = np.array([quantization_std(c) if c > 0 else 0.0 for c in counts])
    std = np.sqrt(rounding * rounding + noise * noise)
    return np.where(std > 0, std, quantization_std(1024))


def observer_gain(
    Ad: np.ndarray, dt: float, acceleration_noise: Sequence[float], angle_noise: float | Sequence[float]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The linear observer's gain from its noise: ``M, P, E = observer_gain(Ad, dt, acceleration_noise, angle_noise)``.

    [`kalman_gain`][rip_gym.estimation.kalman.kalman_gain] of white accelerations (rad/s², [`velocity_noise_input`][rip_gym.estimation.kalman.velocity_noise_input]) and of
    the encoders' angle noise (rad), each one number for both joints or two.

    Raises
    ------
    ValueError
        Unless every noise is finite and > 0.
    """
    accel = positive_pair("acceleration_noise", acceleration_noise)
    angle = positive_pair("angle_noise", angle_noise)
    QN, RN = np.diag(accel * accel), np.diag(angle * angle)
    return kalman_gain(Ad, velocity_noise_input(dt), MEASURED, QN, RN)


class KalmanEstimator(Estimator):
    """The linear observer as an estimator for any policy (``"kalman"``).

    Parameters
    ----------
    env : gym.Env
        A rip-gym env or rig: its ``dt`` and its encoders' counts and noise.
    params : str, PendulumParams or mapping
        The model's parameters (``rip_gym.model.params.get_params``).
    acceleration_noise : pair of floats
        Process noise (rad/s²) on (θ̈1, θ̈2); see `ACCELERATION_NOISE`.
    angle_noise : float, pair of floats or None
        Measurement-noise std (rad) of each angle; None: [`angle_noise_of`][rip_gym.estimation.kalman.angle_noise_of] the env.

    Attributes
    ----------
    Ad, Bd, M, P, observer_poles : ndarray
        The model, the gain, the prediction-error covariance and the error dynamics'
        eigenvalues ([`kalman_gain`][rip_gym.estimation.kalman.kalman_gain]).
    """

    name = "kalman"

    def __init__(
        self,
        env: gym.Env,
        params: str | PendulumParams | Mapping[str, float] | None = "default",
        acceleration_noise: Sequence[float] = ACCELERATION_NOISE,
        angle_noise: float | Sequence[float] | None = None,
    ) -> None:
        self.params = get_params(params)
        dt = env_sensing(env)[0]
        self.Ad, Bd = (np.ascontiguousarray(m) for m in upright_model(self.params, dt))
        self.Bd = np.ascontiguousarray(Bd[:, 0])
        M, self.P, self.observer_poles = observer_gain(
            self.Ad, dt, acceleration_noise, angle_noise_of(env, angle_noise)
        )
        self.M = np.ascontiguousarray(M)
        super().__init__(dt)

    def _allocate(self, n: int) -> None:
        super()._allocate(n)
        self._rows = (np.zeros((n, 4)), np.zeros((n, 4)), np.zeros(n), np.zeros(n, dtype=bool))

    def _estimate(self, measured: np.ndarray, starts: np.ndarray, out: np.ndarray) -> None:
        kalman_batch_k((self.Ad, self.Bd, self.M), self._rows, self.last, measured, starts, out)
