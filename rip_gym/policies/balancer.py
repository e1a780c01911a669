"""Layer 4: the linear balancer: discrete LQR with the steady-state Kalman filter of [`rip_gym.estimation.kalman`][].

Near the upright the paper replaces NMPC by "a full-order linear observer-based
balancer" (Jung & Wen, Sections 4-5). This is one: the model is the upright
linearization of the balancer's own parameter set (``rip_gym.model.dynamics.linearize``),
discretized with a zero-order hold at the env's ``dt``, which is exact for the env's
held torque. In error coordinates:

    x = (wrap(θ1 − θ1_ref), wrap(θ2 − π/2), θ̇1, θ̇2)
    x[k+1] = Ad x[k] + Bd u[k],   y[k] = C x[k] = (angles),   u[k] = −K x̂[k|k]

``K`` is the discrete LQR gain, ``x̂[k|k]`` the estimate of a current-form Kalman
filter, which uses the reading y[k] of the same sample, so no sample of delay is added
on top of the hold's half sample. The filter sees only the encoder angles and the
torque the balancer itself applied (saturated), never the env's velocity estimates;
those serve once, as the initial estimate at hand-over ([`LQRBalancer.initialize`][rip_gym.policies.balancer.LQRBalancer.initialize]).

The arm reference θ1_ref is the arm angle at capture, so the balancer holds the arm
where it caught the pendulum, whatever the arm's winding; angle errors are wrapped to
[−π, π), so a reading that jumps by 2π (the observation's angles are wrapped) changes
nothing.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import gymnasium as gym
import numba
import numpy as np

from rip_gym.estimation.kalman import (
    ACCELERATION_NOISE,
    filter_initialize_k,
    filter_predict_k,
    filter_update_k,
    observer_gain,
    quantization_std,
    upright_model,
)
from rip_gym.model.actuator import TORQUE_LIMIT
from rip_gym.model.dynamics import discretize, linearize
from rip_gym.model.linalg import lqr_gain
from rip_gym.model.params import PendulumParams, get_params
from rip_gym.policies.base import BatchPolicy

__all__ = [
    "STATE_MAX",
    "TORQUE_MAX",
    "LQRBalancer",
    "balancer_batch_k",
    "balancer_initialize_row_k",
    "balancer_reset_row_k",
    "balancer_row_k",
    "bryson_weights",
    "filter_step_k",
    "lagged_model",
]

#: Bryson's-rule maxima of (θ1, θ2, θ̇1, θ̇2) (rad, rad/s) for the state weight Q.
#: θ2: 0.05 rad, a sixth of the 0.3 rad capture region, so the pendulum is held near
#: the top; θ1: 2 rad and θ̇1: 10 rad/s, loose, because a swing-up hands over with
#: the arm moving (10-15 rad/s in the paper's figures) and an arm weighted harder takes
#: the torque that the pendulum needs: on the default plant with 10 % more m2, from
#: 0.3 rad with the pendulum moving away at 6 rad/s and the arm at 10 rad/s the other
#: way, (1, 0.05, 5, 5) overshoots to 1 rad and these weights to 0.5 rad;
#: θ̇2: 5 rad/s, which damps the catch without reacting to each encoder count.
STATE_MAX = (2.0, 0.05, 10.0, 5.0)
#: Bryson's-rule maximum torque (N·m) for R: the amplifier's limit, so that the optimal
#: feedback uses the authority there is and saturates only on a rough catch.
TORQUE_MAX = TORQUE_LIMIT


@numba.njit(cache=True)
def filter_step_k(Ad, Bd, M, K, prior, e1, e2, saturation, post, lag):
    """One sample of the balancer, compiled (a few µs less than NumPy per call).

    From the prediction ``prior`` (4,) and the measured angle errors e1, e2 (rad):
    writes the update x̂[k|k] into ``post`` ([`filter_update_k`][rip_gym.estimation.kalman.filter_update_k]), returns the
    saturated torque ``u = −K x̂[k|k]`` and overwrites ``prior`` with the next
    prediction ([`filter_predict_k`][rip_gym.estimation.kalman.filter_predict_k]). Told a lag, K has a fifth entry
    and Ad a fifth column, the lag's torque `lag` (N·m)'s gain and its share of the prediction.
    """
    filter_update_k(M, prior, e1, e2, post)
    u = 0.0
    for i in range(4):
        u -= K[i] * post[i]
    lagged = K.shape[0] > 4
    if lagged:
        u -= K[4] * lag
    u = min(max(u, -saturation), saturation)
    filter_predict_k(Ad, Bd, post, u, prior)
    if lagged:
        for i in range(4):
            prior[i] += Ad[i, 4] * lag
    return u


# The balancer's per-env rows, as its kernels unpack them: ``(prior, estimate, reference,
# last, ready)``, the filter's prediction and update (n, 4) in error coordinates, the arm
# reference θ1_ref (n,), the last torque (n,) and whether the filter has been started
# (n,); its constants: ``(Ad, Bd[:, 0], M, K[0], saturation)``.


@numba.njit(cache=True)
def balancer_reset_row_k(rows, i):
    """Env i forgets its estimate; its next sample starts the filter at its measurement."""
    _, estimate, reference, last, ready = rows
    ready[i] = False
    estimate[i, :] = 0.0
    reference[i] = 0.0
    last[i] = 0.0


@numba.njit(cache=True)
def balancer_initialize_row_k(rows, i, state):
    """Start env i's filter at the measured (θ1, θ2, θ̇1, θ̇2); its arm reference is θ1."""
    prior, _, reference, last, ready = rows
    reference[i] = state[0]
    filter_initialize_k(state, prior[i])
    last[i] = 0.0
    ready[i] = True


@numba.njit(cache=True)
def balancer_row_k(consts, rows, i, state):
    """Env i's torque (N·m) from the angles of its measured state; a fresh filter starts there."""
    Ad, Bd, M, K, saturation = consts
    prior, estimate, reference, last, ready = rows
    if not ready[i]:
        balancer_initialize_row_k(rows, i, state)
    # a balancer told a lag is given its torque at the instant the command acts, as a fifth entry
    lag = state[4] if state.shape[0] > 4 else 0.0
    e1, e2 = state[0] - reference[i], state[1] - np.pi / 2
    u = filter_step_k(Ad, Bd, M, K, prior[i], e1, e2, saturation, estimate[i], lag)
    last[i] = u
    return u


@numba.njit(cache=True, nogil=True)
def balancer_batch_k(consts, rows, states, starts, torques, first, stride):
    """Torques of the envs first, first + stride, … of a batch; those in `starts` reset first."""
    for i in range(first, states.shape[0], stride):
        if starts[i]:
            balancer_reset_row_k(rows, i)
        torques[i] = balancer_row_k(consts, rows, i, states[i])


def bryson_weights(state_max: Sequence[float], torque_max: float) -> tuple[np.ndarray, np.ndarray]:
    """LQR weights by Bryson's rule: ``Q = diag(1/x_max²)``, ``R = [[1/u_max²]]``.

    Parameters
    ----------
    state_max : sequence of 4 floats
        Largest acceptable excursion of each state variable (rad, rad/s).
    torque_max : float
        Largest acceptable torque (N·m).

    Returns
    -------
    Q : (4, 4) ndarray
    R : (1, 1) ndarray

    Raises
    ------
    ValueError
        If a maximum is not finite and positive, or `state_max` has not 4 entries.
    """
    x_max = np.asarray(state_max, dtype=float)
    if x_max.shape != (4,) or not np.all(np.isfinite(x_max) & (x_max > 0)):
        raise ValueError(f"state_max must be 4 finite numbers > 0 (θ1, θ2, θ̇1, θ̇2), got {state_max!r}")
    if not (math.isfinite(torque_max) and torque_max > 0):
        raise ValueError(f"torque_max must be a finite number > 0, got {torque_max!r}")
    return np.diag(1.0 / (x_max * x_max)), np.array([[1.0 / (torque_max * torque_max)]])


def lagged_model(A: np.ndarray, B: np.ndarray, dt: float, lag: float) -> tuple[np.ndarray, np.ndarray]:
    """The discrete model (5, 5), (5, 1) of ``ẋ = A x + B u_a`` driven through a first-order
    lag ``τ u̇_a = u − u_a``, τ = `lag` (s) > 0, its torque u_a the fifth state.

    The zero-order hold of the command u, exact for the env's lag ([`rip_gym.sim.actuator`][]).
    """
    A5, B5 = np.zeros((5, 5)), np.zeros((5, 1))
    A5[:4, :4], A5[:4, 4:], A5[4, 4], B5[4, 0] = A, B, -1.0 / lag, 1.0 / lag
    return discretize(A5, B5, dt)


class LQRBalancer(BatchPolicy):
    """Discrete LQR with a current-form Kalman filter on the encoder angles.

    Parameters
    ----------
    env : gym.Env
        A rip-gym env; ``dt``, the torque limit and the observation layout are read
        from it (the gains are designed at its ``dt``).
    params : str, PendulumParams or mapping
        The balancer's model (``rip_gym.model.params.get_params``), independent of the
        plant's: a plant that differs is a model mismatch.
    state_max, torque_max : sequence of 4 floats, float
        Bryson's-rule maxima for Q and R (defaults `STATE_MAX`,
        `TORQUE_MAX`; see there why).
    acceleration_noise : pair of floats
        Process-noise standard deviations (rad/s²) on (θ̈1, θ̈2); see
        `ACCELERATION_NOISE`.
    angle_noise : float or pair of floats
        Measurement-noise standard deviation (rad) of each angle; default the rounding
        error of a 1024-count encoder, 1.8e-3 rad.
    saturation : float or None
        Bound (N·m) on the balancer's torque; None: the env's torque limit. The filter
        is fed the saturated torque, which is what the plant receives.
    actuator : mapping, str or None
        The actuator it is told ([`rip_gym.policies.base.told_actuator`][]); None: not told.
        Told, it balances the state predicted for the instant its command acts (the optimal
        feedback of the delay-augmented system is the undelayed gain on that prediction),
        and a lag τ is a fifth state of its model and of the LQR design
        ([`lagged_model`][rip_gym.policies.balancer.lagged_model]), the lag's torque then
        given by the prediction.

    Attributes
    ----------
    Ad, Bd : ndarray
        The discrete model (4, 4), (4, 1); told a lag, (5, 5), (5, 1) with the lag's torque
        the fifth state.
    K, S, closed_loop_poles : ndarray
        LQR gain (1, 4) (told a lag (1, 5)), Riccati solution and eigenvalues of ``Ad − Bd K``.
    M, P, observer_poles : ndarray
        Filter gain (4, 2), prediction-error covariance and error-dynamics eigenvalues.
    """

    def __init__(
        self,
        env: gym.Env,
        params: str | PendulumParams | Mapping[str, float] | None = "default",
        state_max: Sequence[float] = STATE_MAX,
        torque_max: float = TORQUE_MAX,
        acceleration_noise: Sequence[float] = ACCELERATION_NOISE,
        angle_noise: float | Sequence[float] = quantization_std(1024),
        saturation: float | None = None,
        actuator: Mapping[str, float] | str | None = None,
    ) -> None:
        super().__init__(env)
        self.params = get_params(params)
        self.tell(env, actuator, self.params)
        self.saturation = (
            self.torque_limit if saturation is None else min(float(saturation), self.torque_limit)
        )
        if not self.saturation > 0:
            raise ValueError(f"saturation must be > 0 N·m, got {saturation!r}")
        # C-contiguous copies, so that the compiled kernel has one signature to cache.
        self.Ad, self.Bd = (np.ascontiguousarray(m) for m in upright_model(self.params, self.dt))
        M, self.P, self.observer_poles = observer_gain(self.Ad, self.dt, acceleration_noise, angle_noise)
        self.M = np.ascontiguousarray(M)
        Q, R = bryson_weights(state_max, torque_max)
        lag = 0.0 if self.actuator is None else self.actuator["torque_lag"]
        if lag > 0.0:  # the lag's torque is a state the weights leave free
            self.Ad, self.Bd = lagged_model(*linearize(self.params, np.pi / 2), self.dt, lag)
            Q = np.pad(Q, (0, 1))
        self.K, self.S, self.closed_loop_poles = lqr_gain(self.Ad, self.Bd, Q, R)
        # the filter's rows; told a lag, the lag's column is Ad's fifth
        filter_Ad = np.ascontiguousarray(self.Ad[:4])
        self._consts = (filter_Ad, self.Bd[:4, 0].copy(), self.M, self.K[0].copy(), self.saturation)
        self.reset()

    def _allocate(self, n: int) -> None:
        super()._allocate(n)
        self._rows = (np.zeros((n, 4)), np.zeros((n, 4)), np.zeros(n), np.zeros(n), np.zeros(n, dtype=bool))

    def _kernel_data(self, thread: int) -> tuple:
        return self._consts, self._rows

    def _compute(self, states: np.ndarray, starts: np.ndarray, torques: np.ndarray) -> None:
        self.run_split(balancer_batch_k, states, starts, torques)

    def initialize(self, state: np.ndarray) -> None:
        """Start the filter at a measured state, at hand-over; the arm reference is its θ1.

        Parameters
        ----------
        state : (4,) array_like
            Measured (θ1, θ2, θ̇1, θ̇2) of env 0 (the single env). Its velocities (the
            env's estimates) are used only here, as the initial estimate; from then on
            the filter reads angles.
        """
        balancer_initialize_row_k(self._rows, 0, _state(state))

    @property
    def _prior(self) -> np.ndarray:
        """The filter's prediction x̂[k+1|k] (4,) of env 0, in error coordinates."""
        return self._rows[0][0]

    @property
    def _estimate(self) -> np.ndarray:
        """The filter's update x̂[k|k] (4,) of env 0, in error coordinates."""
        return self._rows[1][0]

    @property
    def arm_reference(self) -> float:
        """θ1_ref (rad) of env 0: its arm angle at the start of the filter."""
        return float(self._rows[2][0])

    @property
    def last_torque(self) -> float:
        """Env 0's torque (N·m) of the last sample (0 before any)."""
        return float(self._rows[3][0])

    @property
    def estimate(self) -> np.ndarray:
        """Filtered (θ1, θ2, θ̇1, θ̇2) of env 0 after the last sample; θ1 within π of the arm reference."""
        return self._estimate + np.array([self.arm_reference, np.pi / 2, 0.0, 0.0])

    def __repr__(self) -> str:
        return f"LQRBalancer(dt={self.dt}, K={np.array2string(self.K[0], precision=4)}, params={self.params!r})"


def _state(state: np.ndarray) -> np.ndarray:
    s = np.asarray(state, dtype=np.float64)
    if s.shape != (4,) or not np.all(np.isfinite(s)):
        raise ValueError(f"state must be 4 finite numbers (θ1, θ2, θ̇1, θ̇2), got {state!r}")
    return s
