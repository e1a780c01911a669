"""Layer 1: angles wrapped to [−π, π), one formula for compiled kernels and for arrays.

θ2 is measured from the horizontal (upright +π/2), and the arm may wind many turns, so
every angle error in the package (end-point errors, the balancer's state, upright tests,
observations) goes through [`wrap`][rip_gym.model.angles.wrap].
"""

from __future__ import annotations

import numba
import numpy as np
import numpy.typing as npt

__all__ = ["wrap", "wrap_k"]

_TWO_PI = 2.0 * np.pi


@numba.njit(cache=True, inline="always")
def wrap_k(a):
    """Angle(s) ``a`` (rad, a float or an array) wrapped to [−π, π), in compiled code."""
    # floor, not %, which numba lowers to a slower fmod with sign fix-ups
    return a - _TWO_PI * np.floor((a + np.pi) / _TWO_PI)


def wrap(angle: npt.ArrayLike) -> np.ndarray | float:
    """Angle(s) (rad) wrapped to [−π, π): a float for a scalar, else an array of the same shape."""
    a = np.asarray(angle, dtype=float)
    return float(wrap_k(float(a))) if a.ndim == 0 else wrap_k(a)
