"""Plugin ilc, layer 4: playback of a learned feedforward as rip-gym policies.

[`ILCPolicy`][ilc.playback.ILCPolicy]
    Plays the input u_0 … u_{M−1} (N·m) by step count, one per ``act``, then holds 0.
    Alone, or as the swing-up of [`rip_gym.policies.hybrid.HybridPolicy`][], which
    hands over to the balancer as soon as the pendulum enters the capture region.
    (HybridPolicy resets its swing-up when the balancer lets go, which restarts the
    playback; [`ILCHybridPolicy`][ilc.playback.ILCHybridPolicy] does not.)
[`ILCHybridPolicy`][ilc.playback.ILCHybridPolicy]
    The learning's trial policy: the playback, open loop, for all of its M samples;
    from then on the hand-over of HybridPolicy between holding 0 and the
    [`LQRBalancer`][rip_gym.policies.balancer.LQRBalancer]. The learning measures the
    open-loop end state at sample M, so the balancer must not act before it; playing
    a learned input the same way reproduces the conditions it was learned under.

[`ilc.policy.make_ilc_policy`][] builds the latter for an env, learning it there
first or from a run file; it is the registry's ``"ilc"``.

Both take a batch of envs, each with its own playback clock; the hybrid's playback and
hand-over are one compiled call per sample ([`ilc_hybrid_k`][ilc.playback.ilc_hybrid_k]).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numba
import numpy as np

from rip_gym.model.params import PendulumParams
from rip_gym.policies.balancer import LQRBalancer
from rip_gym.policies.base import BatchPolicy, ZeroPolicy
from rip_gym.policies.hybrid import (
    DEFAULT_CAPTURE,
    DEFAULT_RELEASE,
    SWING,
    CaptureRegion,
    HybridPolicy,
    hybrid_reset_row_k,
    hybrid_turn_k,
)

__all__ = ["ILCHybridPolicy", "ILCPolicy", "ilc_hybrid_k"]


@numba.njit(cache=True, nogil=True)
def ilc_hybrid_k(hconsts, hrows, bconsts, brows, inputs, clock, states, starts, torques, first, stride):
    """[`ILCHybridPolicy`][ilc.playback.ILCHybridPolicy] for the envs first, first + stride, …: each env's playback
    (clock (n,), samples played) to its end, then the hand-over between zero input and the balancer."""
    for i in range(first, states.shape[0], stride):
        if starts[i]:
            clock[i] = 0
            hybrid_reset_row_k(hrows, brows, i)
        if clock[i] < inputs.shape[0]:
            torques[i] = inputs[clock[i]]
            clock[i] += 1
        elif hybrid_turn_k(hconsts, hrows, bconsts, brows, i, states[i], False, torques) & SWING:
            torques[i] = 0.0


class ILCPolicy(BatchPolicy):
    """Open-loop playback: u[k] at the k-th ``act`` since `reset`, then 0.

    Parameters
    ----------
    env : gym.Env
        A rip-gym env (its dt should be the one the input was made for).
    inputs : (M,) array
        Torques (N·m); they are saturated by the env, not here.

    Attributes
    ----------
    step : int
        Samples played since the last reset (env 0).
    """

    def __init__(self, env: gym.Env, inputs: np.ndarray) -> None:
        super().__init__(env)
        u = np.array(inputs, dtype=float).reshape(-1)
        if u.size == 0 or not np.all(np.isfinite(u)):
            raise ValueError("inputs must be a non-empty sequence of finite torques (N·m)")
        u.flags.writeable = False
        self.inputs = u
        self.reset()

    def _allocate(self, n: int) -> None:
        """Every env's playback at its first sample."""
        super()._allocate(n)
        self._clock = np.zeros(n, dtype=np.int64)

    def _kernel_data(self, thread: int) -> tuple:
        return self.inputs, self._clock

    def _compute(self, states: np.ndarray, starts: np.ndarray, torques: np.ndarray) -> None:
        """Each env's next sample of the input, or 0 after its end; the states are not read."""
        self._clock[starts] = 0
        last = len(self.inputs) - 1
        torques[:] = np.where(self._clock <= last, self.inputs[np.minimum(self._clock, last)], 0.0)
        self._clock += 1

    @property
    def step(self) -> int:
        """Samples env 0 has played since its start."""
        return int(self._clock[0])

    @property
    def playing(self) -> bool:
        """Whether samples of the input are left (env 0)."""
        return self.step < len(self.inputs)

    def __repr__(self) -> str:
        return f"ILCPolicy(steps={len(self.inputs)}, dt={self.dt}, max|u|={np.max(np.abs(self.inputs)):.3f})"


class ILCHybridPolicy(HybridPolicy):
    """Playback open loop to its end, then HybridPolicy's hand-over (zero input ↔ balancer).

    Parameters
    ----------
    env : gym.Env
        The rip-gym env.
    inputs : (M,) array
        The feedforward (N·m).
    balancer : LQRBalancer or None
        None builds one for `env` with the model `params`.
    params : str, PendulumParams or mapping
        The balancer's model, if it is built here.
    capture, release :
        As for [`HybridPolicy`][rip_gym.policies.hybrid.HybridPolicy].
    actuator : mapping, str or None
        The actuator the balancer built here is told
        ([`rip_gym.policies.base.told_actuator`][]): the hand-over and the balancer act on the
        state predicted for the instant the command acts; the playback, learned on the env
        with its delays, plays by its clock. None: not told.

    Attributes
    ----------
    playback : ILCPolicy
        The open-loop part; ``mode`` is ``"swing-up"`` while it plays.
    info : dict
        How the input was learned (filled by [`ilc.policy.make_ilc_policy`][]; reported by
        [`rip_gym.evaluation.evaluate.evaluate`][]).
    """

    def __init__(
        self,
        env: gym.Env,
        inputs: np.ndarray,
        balancer: LQRBalancer | None = None,
        params: str | PendulumParams | Mapping[str, float] | None = "default",
        capture: CaptureRegion | Mapping[str, float] = DEFAULT_CAPTURE,
        release: float = DEFAULT_RELEASE,
        actuator: Mapping[str, float] | str | None = None,
    ) -> None:
        self.playback = ILCPolicy(env, inputs)  # before super(), whose reset() resets it
        self.info: dict[str, Any] = {}
        balancer = balancer or LQRBalancer(env, params=params, actuator=actuator)
        super().__init__(ZeroPolicy(env), balancer, capture, release)

    def _allocate(self, n: int) -> None:
        """Every env at the start of its playback, in swing-up."""
        super()._allocate(n)
        self.playback._allocate(n)

    def _kernel_data(self, thread: int) -> tuple:
        return (*super()._kernel_data(thread), *self.playback._kernel_data(thread))

    def _compute(self, states: np.ndarray, starts: np.ndarray, torques: np.ndarray) -> None:
        """The playback of each env, then its hand-over."""
        self.run_split(ilc_hybrid_k, states, starts, torques)

    def __repr__(self) -> str:
        return f"ILCHybridPolicy({self.playback!r}, {self.balancer!r}, capture={self.capture}, release={self.release})"
