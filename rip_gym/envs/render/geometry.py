"""Layer 3: where the parts of the apparatus are, in world coordinates (m)."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["arm_tip", "pendulum_tip", "ring_points"]


def arm_tip(theta1: float, l1: float) -> np.ndarray:
    """World position (m) of the arm tip, i.e. the pendulum pivot.

    Parameters
    ----------
    theta1 : float
        Arm angle (rad) about the vertical axis.
    l1 : float
        Arm length (m).

    Returns
    -------
    np.ndarray
        Shape (3,).
    """
    return np.array([l1 * math.cos(theta1), l1 * math.sin(theta1), 0.0])


def pendulum_tip(theta1: float, theta2: float, l1: float, l2: float) -> np.ndarray:
    """World position (m) of the pendulum tip.

    Parameters
    ----------
    theta1, theta2 : float
        Arm and pendulum angles (rad); θ2 = +π/2 is upright.
    l1, l2 : float
        Arm and pendulum lengths (m).

    Returns
    -------
    np.ndarray
        Shape (3,).
    """
    tangent = np.array([-math.sin(theta1), math.cos(theta1), 0.0])
    vertical = np.array([0.0, 0.0, 1.0])
    return arm_tip(theta1, l1) + l2 * (math.cos(theta2) * tangent + math.sin(theta2) * vertical)


def ring_points(
    radius: float, z: float, start: float = 0.0, stop: float = 2 * math.pi, n: int = 48
) -> np.ndarray:
    """`n` points (n, 3) of the horizontal circle (arc from `start` to `stop`) of `radius` at height `z`."""
    ang = np.linspace(start, stop, n)
    return np.stack([radius * np.cos(ang), radius * np.sin(ang), np.full_like(ang, z)], axis=1)
