"""Plugin nmpc, layer 4: NMPC alone that balances: the paper's "current work", the registry's ``"nmpc-robust"``.

The paper's NMPC alone balanced in 2 of 4 runs; ours, fed washout velocities, in none
(``experiments.nmpc_alone`` measures why). This is the combination that study found to
hold the experiment plant with 1024-count encoders, NMPC alone (no hand-over to the
balancer), each part one of its suspects answered:

- **the velocity estimate**: the extended Kalman filter on the model
  ([`ExtendedKalman`][rip_gym.estimation.ekf.ExtendedKalman]), trusting the model more than its
  defaults (`ESTIMATOR`'s acceleration noise 1 and 2 rad/s²);
- **the arm's friction**: the filter carries the arm's disturbance torque (the Coulomb
  friction and the viscous friction's error), and the NMPC's torque has it taken off, so
  that the plant's arm is the model's (``compensate``);
- **the horizon near the top** (the paper's reference [20]): T = 0.4 s while the pendulum
  is more than `NEAR_THRESHOLD` from upright, `HORIZON_NEAR` within it, so a
  velocity error grows by sinh(λT)/λ ≈ 0.67 s instead of 13 s before the horizon's end.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium as gym

from nmpc.policy import NMPCPolicy
from rip_gym.policies.estimated import EstimatedPolicy, with_estimator

__all__ = ["ESTIMATOR", "HORIZON_NEAR", "NEAR_THRESHOLD", "make_robust_nmpc"]

#: The estimator's spec ([`rip_gym.policies.estimated.estimator_of`][]).
ESTIMATOR: Mapping[str, Any] = {
    "name": "ekf", "acceleration_noise": (1.0, 2.0), "disturbance_noise": 0.1, "compensate": True,
}  # fmt: skip
#: The horizon (s) near the top.
HORIZON_NEAR = 0.2
#: Pendulum angle error (rad) within which the horizon is `HORIZON_NEAR`: wide, so the
#: pendulum is braked before it reaches the top rather than as it passes it.
NEAR_THRESHOLD = 1.2


def make_robust_nmpc(
    env: gym.Env,
    estimator: str | Mapping[str, Any] = ESTIMATOR,
    horizon_near: float = HORIZON_NEAR,
    near_threshold: float = NEAR_THRESHOLD,
    **nmpc: Any,
) -> EstimatedPolicy:
    """NMPC alone with the EKF, its disturbance compensated, and the horizon shortened near the top.

    Parameters
    ----------
    env : gym.Env
        A rip-gym env or rig.
    estimator : str or mapping
        The estimator's spec (default `ESTIMATOR`).
    horizon_near, near_threshold : float
        [`NMPCPolicy`][nmpc.policy.NMPCPolicy]'s (defaults `HORIZON_NEAR`, `NEAR_THRESHOLD`).
    **nmpc
        Further keywords of [`NMPCPolicy`][nmpc.policy.NMPCPolicy] (``horizon``, ``params``, ...).
    """
    policy = NMPCPolicy(env, horizon_near=horizon_near, near_threshold=near_threshold, **nmpc)
    return with_estimator(policy, env, estimator)
