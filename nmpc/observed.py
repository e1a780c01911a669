"""Plugin nmpc, layer 4: NMPC alone as the paper ran it, fed the linear observer's estimate near the top.

Section 4.2.3: "For the NMPC control system, the washout filter is used. When the
pendulum is near the vertical equilibrium, a full order linear observer is used." So in
Figures 3-6 the NMPC alone saw washout velocities during the swing-up and an
observer's estimate near the top. [`ObservedNMPCPolicy`][nmpc.observed.ObservedNMPCPolicy], the registry's
``"nmpc-alone"``, is that: the same NMPC ([`nmpc.receding.nmpc_row_k`][], the one of
[`NMPCPolicy`][nmpc.policy.NMPCPolicy]) fed

- outside the region, the measured state: encoder angles and the env's velocity
  estimates (washout by default);
- inside it, x̂[k|k] of the balancer's full-order observer, the current-form
  steady-state Kalman filter on the encoder angles of
  [`LQRBalancer`][rip_gym.policies.balancer.LQRBalancer] (its Ad, Bd, M; its LQR gain is
  not used). As at the balancer's hand-over the filter starts at the measured state on
  entry, takes each sample's angles ([`filter_update_k`][rip_gym.estimation.kalman.filter_update_k])
  and predicts with the torque the plant receives, the NMPC's saturated output
  ([`filter_predict_k`][rip_gym.estimation.kalman.filter_predict_k]).

The region is the balancer hand-over's, with its hysteresis
([`next_mode_k`][rip_gym.policies.hybrid.next_mode_k]): entered inside the capture region
(|wrap(θ2 − π/2)| < 0.3 rad and |θ̇2| < 30 rad/s by default), left when
|wrap(θ2 − π/2)| > release (0.6 rad), both on the measured state. Only the estimate
changes at the border: the NMPC keeps its input sequence.

The washout-only NMPC stays registered as ``"nmpc-alone-washout"``
([`NMPCPolicy`][nmpc.policy.NMPCPolicy]).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium as gym
import numba
import numpy as np

from nmpc.policy import PARALLEL_FROM, NMPCPolicy
from nmpc.receding import nmpc_reset_row_k, nmpc_row_k
from rip_gym.model.params import PendulumParams
from rip_gym.estimation.kalman import ACCELERATION_NOISE, filter_predict_k, filter_update_k, quantization_std
from rip_gym.policies.balancer import LQRBalancer, balancer_initialize_row_k, balancer_reset_row_k
from rip_gym.policies.base import BatchPolicy
from rip_gym.policies.hybrid import DEFAULT_CAPTURE, DEFAULT_RELEASE, CaptureRegion, hysteresis, next_mode_k

__all__ = ["ESTIMATES", "MEASURED", "OBSERVER", "ObservedNMPCPolicy", "observed_nmpc_batch_k"]

MEASURED = "measured"
OBSERVER = "observer"
#: The estimates fed to the NMPC by their codes (0: the measured state, the env's
#: velocity estimates, washout by default; 1: the observer's).
ESTIMATES = (MEASURED, OBSERVER)


@numba.njit(cache=True, nogil=True)
def observed_nmpc_batch_k(oconsts, modes, bconsts, brows, consts, rows, work, states, starts, torques, first, stride):
    """Torques of the envs first, first + stride, …: the NMPC fed the measured state or, inside
    the region, the observer's estimate; those in `starts` start afresh first.

    ``oconsts`` is ``(capture angle, rate, arm rate, release)``, ``modes`` (n,) int8 the
    codes of `ESTIMATES`; ``bconsts, brows`` are the balancer's, ``consts, rows,
    work`` the NMPC's.
    """
    angle, rate, arm_rate, release = oconsts
    Ad, Bd, M, _, saturation = bconsts
    prior, estimate, reference, last, _ = brows
    x = np.empty(4)
    for i in range(first, states.shape[0], stride):
        state = states[i]
        if starts[i]:
            nmpc_reset_row_k(rows, i)
            balancer_reset_row_k(brows, i)
            modes[i] = 0
        mode = next_mode_k(modes[i], state, angle, rate, arm_rate, release)
        if mode == 1 and modes[i] == 0:
            balancer_initialize_row_k(brows, i, state)
        modes[i] = mode
        if mode == 0:
            torques[i] = nmpc_row_k(consts, rows, work, i, state)
            continue
        filter_update_k(M, prior[i], state[0] - reference[i], state[1] - np.pi / 2, estimate[i])
        x[0] = reference[i] + estimate[i, 0]
        x[1] = np.pi / 2 + estimate[i, 1]
        x[2] = estimate[i, 2]
        x[3] = estimate[i, 3]
        u = nmpc_row_k(consts, rows, work, i, x)
        torques[i] = u
        last[i] = min(max(u, -saturation), saturation)
        filter_predict_k(Ad, Bd, estimate[i], last[i], prior[i])


class ObservedNMPCPolicy(BatchPolicy):
    """The paper's NMPC alone: measured velocities far from the top, the observer's estimate near it.

    Parameters
    ----------
    env : gym.Env
        A rip-gym env; dt, the torque limit and the observation layout are read from it.
    params : str, PendulumParams or mapping
        The model of the NMPC and of the observer (``rip_gym.model.params.get_params``).
    capture : CaptureRegion or mapping
        Where the observer's estimate takes over, on the measured state (default
        `DEFAULT_CAPTURE`, the balancer hand-over's).
    release : float
        Pendulum angle error (rad) beyond which the measured state is fed again; it
        must exceed the capture angle (the hysteresis).
    acceleration_noise : pair of floats
        The observer's process-noise standard deviations (rad/s²) on (θ̈1, θ̈2)
        ([`LQRBalancer`][rip_gym.policies.balancer.LQRBalancer]'s).
    angle_noise : float or pair of floats
        The observer's measurement-noise standard deviation (rad) of each angle; default
        a 1024-count encoder's rounding error.
    actuator : mapping, str or None
        The actuator it is told ([`rip_gym.policies.base.told_actuator`][]): the NMPC and the
        observer are fed the state predicted for the instant the command acts; None: not told.
    **nmpc
        Keywords of [`NMPCPolicy`][nmpc.policy.NMPCPolicy] (horizon, gamma, u_max, saturation, …).

    Attributes
    ----------
    nmpc : NMPCPolicy
        The NMPC; its rows hold each env's input sequence and diagnostics.
    observer : LQRBalancer
        The filter's owner (Ad, Bd, M, observer_poles); its rows hold each env's
        estimate, and its ``estimate`` is env 0's, its ``last_torque`` the torque the
        filter predicted with.
    mode : str
        ``"measured"`` or ``"observer"``: the estimate env 0's NMPC was fed in the last sample.
    modes : (n,) ndarray of str
        The same for each env of the batch.
    """

    parallel_from = PARALLEL_FROM

    def __init__(
        self,
        env: gym.Env,
        params: str | PendulumParams | Mapping[str, float] | None = "default",
        capture: CaptureRegion | Mapping[str, float] = DEFAULT_CAPTURE,
        release: float = DEFAULT_RELEASE,
        acceleration_noise: Sequence[float] = ACCELERATION_NOISE,
        angle_noise: float | Sequence[float] = quantization_std(1024),
        actuator: Mapping[str, float] | str | None = None,
        **nmpc: Any,
    ) -> None:
        super().__init__(env)
        self.capture, self.release = hysteresis(capture, release)
        self.nmpc = NMPCPolicy(env, params=params, actuator=actuator, **nmpc)
        # this policy predicts, for the NMPC and the observer both
        self.actuator, self._told, self.nmpc._told = self.nmpc.actuator, self.nmpc._told, None
        # The filter predicts with the torque the plant receives: the NMPC's saturated
        # output, within the env's limit too (LQRBalancer takes the smaller bound).
        self.observer = LQRBalancer(
            env, params=params, acceleration_noise=acceleration_noise, angle_noise=angle_noise,
            saturation=self.nmpc.saturation,
        )  # fmt: skip
        self._consts = (self.capture.angle, self.capture.rate, self.capture.arm_rate, self.release)
        self.reset()

    def _allocate(self, n: int) -> None:
        """Every env fed its measurement, with a fresh NMPC and observer."""
        super()._allocate(n)
        self._modes = np.zeros(n, dtype=np.int8)
        self.nmpc._allocate(n)
        self.observer._allocate(n)

    def _kernel_data(self, thread: int) -> tuple:
        return (self._consts, self._modes, *self.observer._kernel_data(thread), *self.nmpc._kernel_data(thread))

    def _compute(self, states: np.ndarray, starts: np.ndarray, torques: np.ndarray) -> None:
        self.run_split(observed_nmpc_batch_k, states, starts, torques)

    @property
    def mode(self) -> str:
        """The estimate fed to env 0's NMPC in the last sample, ``"measured"`` or ``"observer"``."""
        return ESTIMATES[self._modes[0]]

    @property
    def modes(self) -> np.ndarray:
        """Each env's [`mode`][nmpc.observed.ObservedNMPCPolicy.mode] (n,)."""
        return np.array(ESTIMATES)[self._modes]

    @property
    def last_solve_info(self) -> dict[str, float]:
        """Diagnostics of env 0's last NMPC sample ([`nmpc.policy.NMPCPolicy.last_solve_info`][])."""
        return self.nmpc.last_solve_info

    def __repr__(self) -> str:
        return (
            f"ObservedNMPCPolicy({self.nmpc!r}, capture={self.capture}, release={self.release}, "
            f"observer_poles={np.array2string(np.abs(self.observer.observer_poles), precision=4)})"
        )
