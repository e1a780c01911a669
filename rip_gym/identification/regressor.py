"""Layer 5, identification: the equations of motion as a regressor linear in the base parameters, with filtered derivatives.

With the base parameters β (``rip_gym.identification.base.BASE``) and the momenta
p1 = m11 θ̇1 + m12 θ̇2, p2 = m12 θ̇1 + m22 θ̇2 (Appendix B in Hamiltonian form), the
two equations of motion are linear in β:

    ṗ1 + Fv1 θ̇1 + Fc1 sgn θ̇1 + Ks1 θ1 − τ1                = u      (arm)
    ṗ2 − ½ m11' θ̇1² − m12' θ̇1 θ̇2 + mgl cos θ2 + Fv2 θ̇2 + Fc2 sgn θ̇2 = 0      (pendulum)

(' = ∂/∂θ2). In the second, d/dt(m12 θ̇1) = m12 θ̈1 + m12' θ̇2 θ̇1 cancels the m12'
term, leaving m12 θ̈1 + m22 θ̈2 − ½ m11' θ̇1². Each row of [`regressor`][rip_gym.identification.regressor.regressor] holds the
coefficients of β in one equation at one sample: ``Φ1 β = u`` and ``Φ2 β = 0``.
The pendulum's equation alone is homogeneous (it fixes β only up to a factor);
the arm's, with the torque in N·m, fixes the scale, through the terms the two share.

Derivatives. A 1024-count encoder quantizes an angle to 6.1 mrad, so an Euler
difference at 5 ms is a 1.2 rad/s staircase and a second difference is worse by
1/dt. [`filtered_derivatives`][rip_gym.identification.regressor.filtered_derivatives] low-passes the angles with a zero-phase
Butterworth filter (``scipy.signal.filtfilt``, so no lag enters the regressor) and
differentiates the smooth result by central differences. The regressor's columns and
the torque are then filtered once more by the same filter ([`lowpass`][rip_gym.identification.regressor.lowpass]), so
that both sides of ``Φ1 β = u`` see the same bandwidth (the products in Φ are not
band-limited by the first pass).
"""

from __future__ import annotations

import numpy as np
import scipy.signal

from rip_gym.model.elementary import cos_array, sin_array

__all__ = ["COULOMB_SPEED", "FILTER_ORDER", "filtered_derivatives", "lowpass", "regressor"]

#: Filter order of the zero-phase Butterworth low-pass (doubled by filtfilt).
FILTER_ORDER = 4
#: Below this filtered speed (rad/s) the Coulomb column is linear in the speed rather
#: than ±1: there the sign of a filtered speed is not known (a count per 5 ms is 1.2 rad/s,
#: and the filter leaves a few hundredths of it).
COULOMB_SPEED = 0.05


def lowpass(x: np.ndarray, dt: float, cutoff: float) -> np.ndarray:
    """Zero-phase Butterworth low-pass of `x` along axis 0 (cutoff in Hz).

    Raises
    ------
    ValueError
        If the cutoff is not below the Nyquist frequency 1/(2 dt), or the record is
        too short for the filter.
    """
    nyquist = 0.5 / dt
    if not 0 < cutoff < nyquist:
        raise ValueError(f"filter cutoff must be in (0, {nyquist:g}) Hz for dt = {dt:g} s, got {cutoff!r}")
    b, a = scipy.signal.butter(FILTER_ORDER, cutoff / nyquist)
    padlen = min(len(x) - 1, 3 * round(1.0 / (cutoff * dt)))
    return scipy.signal.filtfilt(b, a, x, axis=0, padtype="odd", padlen=padlen)


def filtered_derivatives(
    angles: np.ndarray, dt: float, cutoff: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Filtered angles, rates and accelerations of sampled angles.

    Parameters
    ----------
    angles : (n, 2) ndarray
        (θ1, θ2) every `dt` seconds, unwrapped (rad).
    dt : float
        Sampling period (s).
    cutoff : float
        Cutoff (Hz) of the zero-phase low-pass, e.g. 10 Hz for 1024 counts at 5 ms.

    Returns
    -------
    theta, rate, accel : (n, 2) ndarrays
        In rad, rad/s and rad/s².
    """
    theta = lowpass(np.asarray(angles, dtype=float), dt, cutoff)
    rate = np.gradient(theta, dt, axis=0)
    return theta, rate, np.gradient(rate, dt, axis=0)


def regressor(theta: np.ndarray, rate: np.ndarray, accel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows of the arm's and the pendulum's equations, (n, 13) each, in the order of ``BASE``.

    ``Φ1 β`` is the torque on the arm (N·m) and ``Φ2 β`` is zero along a motion of
    the model; the Coulomb columns use sgn θ̇ saturated below `COULOMB_SPEED`.
    """
    s, c = sin_array(theta[:, 1]), cos_array(theta[:, 1])
    s2, c2 = 2.0 * s * c, c * c - s * s  # sin 2θ2, cos 2θ2
    w1, w2 = rate[:, 0], rate[:, 1]
    a1, a2 = accel[:, 0], accel[:, 1]
    zero = np.zeros_like(w1)
    arm = [
        c * c * a1 - s2 * w2 * w1,  # m11_0: d/dt (cos²θ2 θ̇1)
        s * s * a1 + s2 * w2 * w1,  # m11_90: d/dt (sin²θ2 θ̇1)
        s2 * a1 + 2.0 * c2 * w2 * w1,  # m11_sc: d/dt (sin2θ2 θ̇1)
        s * a2 + c * w2 * w2,  # m12_s: d/dt (sinθ2 θ̇2)
        c * a2 - s * w2 * w2,  # m12_c: d/dt (cosθ2 θ̇2)
        zero,
        zero,
        w1,
        np.clip(w1 / COULOMB_SPEED, -1.0, 1.0),
        zero,
        zero,
        theta[:, 0],
        -np.ones_like(w1),
    ]
    half_w1_sq = 0.5 * w1 * w1
    pendulum = [
        s2 * half_w1_sq,  # m11_0: −½ ∂(cos²θ2)/∂θ2 θ̇1²
        -s2 * half_w1_sq,
        -2.0 * c2 * half_w1_sq,
        s * a1,
        c * a1,
        a2,
        c,
        zero,
        zero,
        w2,
        np.clip(w2 / COULOMB_SPEED, -1.0, 1.0),
        zero,
        zero,
    ]
    return np.column_stack(arm), np.column_stack(pendulum)
