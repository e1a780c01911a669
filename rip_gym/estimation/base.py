"""Layer 3: the estimator interface: encoder angles and the applied torque in, (θ1, θ2, θ̇1, θ̇2) out.

An estimator runs once a sample, for a batch of n envs as the policies do (the single env
is the batch of one):

    estimates = estimator.estimate(measured, starts)   # (n, 4) from the measured (n, 4)
    estimator.applied(torques)                          # the torques (n,) held until the next sample

``measured`` is what a policy reads from the observation: the encoder angles and the env's
own velocity estimates. An estimator uses the angles every sample and the velocities only
where an env starts (its first estimate), and its prediction over a sample uses the torque
that [`Estimator.applied`][rip_gym.estimation.base.Estimator.applied] was told. Angles come out wrapped to [−π, π), as the
observation's are.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from rip_gym.checks import batch_resized

__all__ = ["Estimator", "env_sensing"]


def env_sensing(env: gym.Env) -> tuple[float, tuple[int, int], float]:
    """(dt, encoder counts of the two joints, angle noise std (rad)) of a rip-gym env or rig.

    Counts of 0 stand for an ideal encoder. The rig's env has no angle noise of its own
    (its encoders' rounding is all there is).

    Raises
    ------
    TypeError
        If `env` is not a rip-gym env (neither the simulated one nor a rig's).
    """
    base = env.unwrapped
    sim = getattr(base, "sim", None)
    if sim is not None:
        return float(sim.dt), tuple(int(c) for c in sim.encoder_counts), float(sim.angle_noise)
    if hasattr(base, "counts") and hasattr(base, "dt"):
        return float(base.dt), tuple(int(c) for c in base.counts), 0.0
    raise TypeError(f"{type(base).__name__} is not a rip-gym environment: it has neither a simulator nor a rig's counts")


class Estimator:
    """Base class of the estimators: per-env rows, one compiled kernel for the batch.

    Subclasses set `name`, implement `_allocate` (their rows) and
    `_estimate` (one kernel call over the batch).

    Attributes
    ----------
    name : str
        The registry's name (``"ekf"``, ...).
    num_envs : int
        Rows held: the batch of the last [`estimate`][rip_gym.estimation.base.Estimator.estimate] (1 after [`reset`][rip_gym.estimation.base.Estimator.reset]).
    last : (n,) ndarray
        The torques (N·m) of [`applied`][rip_gym.estimation.base.Estimator.applied], which the next prediction uses.
    restarts : (n,) ndarray of int
        How often each env's estimate started again from its reading because it was no longer
        finite (only a filter does; its kernel counts them).
    restarted : (n,) bool ndarray
        Where the last [`estimate`][rip_gym.estimation.base.Estimator.estimate] started again (its kernel sets it).
    """

    name = ""

    def __init__(self, dt: float) -> None:
        self.dt = float(dt)
        self.reset()

    def reset(self) -> None:
        """Forget everything: one env, at the start of an episode."""
        self._allocate(1)

    def _allocate(self, n: int) -> None:
        self.num_envs = n
        self.last = np.zeros(n)
        self.restarts = np.zeros(n, dtype=np.int64)
        self.restarted = np.zeros(n, dtype=bool)
        self._fresh = True

    def _estimate(self, measured: np.ndarray, starts: np.ndarray, out: np.ndarray) -> None:
        raise NotImplementedError

    def estimate(self, measured: np.ndarray, starts: np.ndarray) -> np.ndarray:
        """The estimates (n, 4) at this sample from the measured states (n, 4).

        Parameters
        ----------
        measured : (n, 4) float64 array
            Encoder angles and the env's velocity estimates, one env per row.
        starts : (n,) bool array
            True where an env starts an episode: its estimate starts from this row.

        Raises
        ------
        ValueError
            If n differs from `num_envs` while some env does not start.
        """
        n = len(measured)
        if batch_resized("the estimator", self.num_envs, n, starts, self._fresh):
            self._allocate(n)
        self._fresh = False
        out = np.empty((n, 4))
        self._estimate(np.ascontiguousarray(measured, dtype=np.float64), starts, out)
        return out

    def applied(self, torques: np.ndarray) -> None:
        """The torques (n,) (N·m) that the plant holds from this sample to the next."""
        self.last[:] = torques

    def __repr__(self) -> str:
        return f"{type(self).__name__}(dt={self.dt:g})"
