"""Layer 2: incremental encoders and velocity estimators (Sections 4.2.3 and 5).

Only the joint angles are measured. An encoder with ``counts`` counts per revolution
reports the angle rounded to the nearest multiple of ``2π/counts``, counted over
any number of turns (``counts = 0`` here, ``None`` in the env, means ideal).
Optional Gaussian noise (rad) is added to the reading.

Velocity estimators, from the readings y_k every ``dt``:

``"euler"``
    ``v_k = (y_k − y_{k−1}) / dt``, the paper's choice for the open-loop (ILC) runs.
``"washout"``
    The washout (dirty-derivative) filter ``s / (τ s + 1)``, ``τ = 1/ω_c``, the paper's
    choice for NMPC, discretized exactly for an input that is linear between samples
    (ramp invariance): ``v_k = a v_{k−1} + (1 − a)(y_k − y_{k−1}) / dt``,
    ``a = exp(−ω_c dt)``, so a constant speed is estimated without error.
``"exact"``
    The true velocities (plus the optional velocity noise, rad/s).

Before the first step an estimator holds 0 (``"exact"``: the true velocity).
"""

from __future__ import annotations

import numba
import numpy as np

from rip_gym.model.elementary import exp

__all__ = [
    "ESTIMATORS",
    "DEFAULT_WASHOUT_CUTOFF",
    "washout_pole",
    "count_angle_k",
    "count_size_k",
    "encoder_count",
    "encoder_k",
    "estimate_k",
]

ESTIMATORS = {"washout": 0, "euler": 1, "exact": 2}

#: Washout cutoff ω_c (rad/s); the paper gives none. 200 rad/s, chosen by the calibration
#: study (``experiments.calibrate``): NMPC + balancer on the experiment plant captures at
#: least 45/50 in every T × ts cell of the paper's ranges (seeds 0-49; 47/50 on seeds
#: 2000-2049), against 43/50 at 100 rad/s (``RotaryInvertedPendulum-v0``'s value).
#: It is 15 times the pendulum's 12.9 rad/s, so it lags the swing by 4°, and turns the
#: 1.2 rad/s step that one count of a 1024-count encoder makes in an Euler difference
#: at 5 ms into 0.8 rad/s decaying with 5 ms.
DEFAULT_WASHOUT_CUTOFF = 200.0


def washout_pole(cutoff: float, dt: float) -> float:
    """Pole a = exp(−ω_c dt) of the discretized washout filter."""
    return float(exp(-cutoff * dt))


@numba.njit(cache=True, inline="always")
def count_size_k(counts):
    """The angle (rad) of one count of an encoder of `counts` per revolution."""
    return 2.0 * np.pi / counts


@numba.njit(cache=True, inline="always")
def count_angle_k(count, counts):
    """The angle (rad) of encoder count `count` (an integer, a real rig's reading)."""
    return count_size_k(counts) * count


@numba.njit(cache=True, inline="always")
def encoder_k(theta, counts):
    """Encoder reading of the angle theta (rad) with `counts` per revolution (0: ideal)."""
    if counts <= 0:
        return theta
    return count_angle_k(np.round(theta / count_size_k(counts)), counts)


def encoder_count(reading: float, counts: int) -> int:
    """The count (an integer) of an encoder's reading (rad, a multiple of a count plus any
    noise), as a board reports it: the inverse of [`count_angle_k`][rip_gym.sim.sensors.count_angle_k]."""
    return int(np.round(reading / count_size_k(counts)))


@numba.njit(cache=True, inline="always")
def estimate_k(y, y_prev, v_prev, v_true, estimator, pole, dt):
    """One velocity estimate from the readings y (now) and y_prev (one dt ago)."""
    if estimator == 2:
        return v_true
    diff = (y - y_prev) / dt
    if estimator == 1:
        return diff
    return pole * v_prev + (1.0 - pole) * diff
