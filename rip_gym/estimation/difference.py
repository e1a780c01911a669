"""Layer 3: the velocity estimators of the encoders' differences, ``"euler"`` and ``"washout"``.

The env's own ([`rip_gym.sim.sensors`][]), as estimators for any policy, on the angles a
policy reads: ``v_k = (y_k − y_{k−1}) / dt`` and the washout filter
``v_k = a v_{k−1} + (1 − a)(y_k − y_{k−1}) / dt``, ``a = exp(−ω_c dt)``, the difference of
wrapped readings wrapped, so that a reading's jump by 2π is none. An env starts at its
measured row: the angles, and the env's velocity estimates as ``v``. The angles come out as
they were read: neither filters them.
"""

from __future__ import annotations

import gymnasium as gym
import numba
import numpy as np

from rip_gym.checks import real
from rip_gym.estimation.base import Estimator, env_sensing
from rip_gym.model.angles import wrap_k
from rip_gym.sim.sensors import DEFAULT_WASHOUT_CUTOFF, washout_pole

__all__ = ["METHODS", "DifferenceEstimator", "difference_batch_k"]

METHODS = ("washout", "euler")


@numba.njit(cache=True, nogil=True)
def difference_batch_k(pole, dt, rows, measured, starts, out):
    """The estimates `out` (n, 4) of a batch; pole 0 is the Euler difference."""
    previous, rates, ready = rows
    for i in range(measured.shape[0]):
        state = measured[i]
        if starts[i] or not ready[i]:
            for j in range(2):
                rates[i, j] = state[2 + j]
            ready[i] = True
        else:
            for j in range(2):
                diff = wrap_k(state[j] - previous[i, j]) / dt
                rates[i, j] = pole * rates[i, j] + (1.0 - pole) * diff
        for j in range(2):
            previous[i, j] = state[j]
            out[i, j] = wrap_k(state[j])
            out[i, 2 + j] = rates[i, j]


class DifferenceEstimator(Estimator):
    """Velocities from the differences of the angles (``"euler"``, ``"washout"``).

    Parameters
    ----------
    env : gym.Env
        A rip-gym env or rig: its ``dt`` and its washout's cutoff.
    method : {"washout", "euler"}
    washout_cutoff : float or None
        ω_c (rad/s) of the washout filter; None: the env's (``washout_cutoff``), else
        `DEFAULT_WASHOUT_CUTOFF`.

    Raises
    ------
    ValueError
        For another method, or a cutoff that is not a finite number > 0.
    """

    def __init__(self, env: gym.Env, method: str = "washout", washout_cutoff: float | None = None) -> None:
        dt = env_sensing(env)[0]
        if method not in METHODS:
            raise ValueError(f"unknown difference method {method!r}; allowed: {', '.join(METHODS)}")
        self.name, self.cutoff, self.pole = method, None, 0.0
        if method == "washout":
            base = env.unwrapped
            own = getattr(getattr(base, "sim", base), "washout_cutoff", DEFAULT_WASHOUT_CUTOFF)
            self.cutoff = real("washout_cutoff", own if washout_cutoff is None else washout_cutoff, 0.0, strict=True)
            self.pole = washout_pole(self.cutoff, dt)
        super().__init__(dt)

    def _allocate(self, n: int) -> None:
        super()._allocate(n)
        self._rows = (np.zeros((n, 2)), np.zeros((n, 2)), np.zeros(n, dtype=bool))

    def _estimate(self, measured: np.ndarray, starts: np.ndarray, out: np.ndarray) -> None:
        difference_batch_k(self.pole, self.dt, self._rows, measured, starts, out)

    def __repr__(self) -> str:
        cutoff = "" if self.cutoff is None else f", washout_cutoff={self.cutoff:g}"
        return f"DifferenceEstimator(dt={self.dt:g}, method={self.name!r}{cutoff})"
