"""Layer 4: any batched policy fed an estimator's state instead of the observation's velocities.

[`with_estimator`][rip_gym.policies.estimated.with_estimator] wraps a policy so that, each sample, the measured state (the
encoder angles and the env's velocity estimates) goes through an estimator of
[`rip_gym.estimation`][] first, the policy acts on the estimate, and the estimator is told
the torque that the plant holds: the policy's, saturated at the env's limit and rounded to
the action's float32, as the env applies it. The registry does the wrapping for
``make_policy(name, env, estimator=...)`` and ``--policy-arg estimator=...``:

    estimator="ekf"                                       # its defaults
    estimator={"name": "ekf", "disturbance_noise": 0.05}  # with settings
    estimator={"name": "ekf", "disturbance_noise": 0.05, "compensate": True}

With ``"compensate": True`` and an estimator that carries the arm's disturbance torque d
(the EKF with ``disturbance_noise`` > 0), the policy's torque has d̂ taken off: the plant
then sees u + d = the policy's torque, as the policy's model assumes. For the NMPC this is
its model carrying d as a constant over the horizon, but for the penalty's bounds, which
stay on the torque it plans.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np

from rip_gym.estimation import Estimator, make_estimator
from rip_gym.model.prediction import told_applied_batch_k, told_push_batch_k, told_rows
from rip_gym.policies.base import BatchPolicy

__all__ = ["COMPENSATE", "EstimatedPolicy", "estimator_of", "with_estimator"]

#: The key of an estimator's spec that takes its disturbance off the policy's torque.
COMPENSATE = "compensate"


def estimator_of(spec: str | Mapping[str, Any] | Estimator, env: gym.Env) -> tuple[Estimator, bool]:
    """The estimator a spec names and whether it compensates: ``estimator, compensate = estimator_of(spec, env)``.

    Parameters
    ----------
    spec : str, mapping or Estimator
        A name of [`rip_gym.estimation`][], ``{"name": NAME, "compensate": BOOL, **settings}``
        or an estimator (which does not compensate).
    env : gym.Env

    Raises
    ------
    ValueError
        For a mapping without ``"name"``, another type, or what
        [`make_estimator`][rip_gym.estimation.make_estimator] refuses (an unknown name, a setting it
        does not take).
    """
    if isinstance(spec, Estimator):
        return spec, False
    if isinstance(spec, str):
        return make_estimator(spec, env), False
    if isinstance(spec, Mapping) and isinstance(spec.get("name"), str):
        settings = {key: value for key, value in spec.items() if key not in ("name", COMPENSATE)}
        return make_estimator(spec["name"], env, **settings), bool(spec.get(COMPENSATE, False))
    raise ValueError(f"estimator must be a name or {{'name': NAME, **settings}}, got {spec!r}")


class EstimatedPolicy(BatchPolicy):
    """`policy` acting on `estimator`'s state ([`with_estimator`][rip_gym.policies.estimated.with_estimator]).

    Attributes
    ----------
    policy : BatchPolicy
        The policy wrapped.
    estimator : Estimator
        The estimator; its rows hold each env's estimate.
    estimates : (n, 4) ndarray
        The states the policy acted on in the last sample.
    compensate : bool
        Whether the estimator's disturbance torque is taken off the policy's.
    """

    @property
    def restarted(self) -> np.ndarray:
        """Where the estimator started again from its reading in the last sample (n,) bool: its
        estimate had stopped being finite (`Estimator.restarted`)."""
        return self.estimator.restarted

    def __init__(self, env: gym.Env, policy: BatchPolicy, estimator: Estimator, compensate: bool = False) -> None:
        super().__init__(env)
        if not isinstance(policy, BatchPolicy):
            raise ValueError(f"an estimator needs a batched rip-gym policy (a BatchPolicy), got {type(policy).__name__}")
        if not np.isclose(estimator.dt, self.dt, rtol=1e-12, atol=0.0):
            raise ValueError(f"the estimator's dt {estimator.dt:g} s is not the env's {self.dt:g} s")
        if compensate and not getattr(estimator, "carries_disturbance", False):
            raise ValueError(
                f"compensate needs an estimator that carries the arm's disturbance (ekf, ukf or mhe with disturbance_noise > 0); "
                f"{estimator!r} does not"
            )
        self.policy, self.estimator, self.compensate = policy, estimator, bool(compensate)
        self.parallel_from = policy.parallel_from
        self.reset()

    def reset(self) -> None:
        super().reset()
        self.policy.reset()
        self.estimator.reset()

    def _allocate(self, n: int) -> None:
        super()._allocate(n)
        self.estimates = np.zeros((n, 4))
        told = self.policy._told
        self._sent = None if told is None else told_rows(told[2], n)

    def _compute(self, states: np.ndarray, starts: np.ndarray, torques: np.ndarray) -> None:
        self.estimates = self.estimator.estimate(states, starts)
        torques[:] = self.policy.act_batch(self.estimates, starts)
        if self.compensate:
            torques -= self.estimator.disturbance
        self.estimator.applied(self._held(torques, starts))

    def _held(self, torques: np.ndarray, starts: np.ndarray) -> np.ndarray:
        """The torque (N·m) the plant holds over the estimator's next period: the one sent, as
        the env applies it, or, for a policy told its actuator, what the commands sent so far
        make of it then (its delay and lag; the estimate is `sensor_delay` old)."""
        if self._sent is None:
            return self.actions(torques).astype(np.float64) * self.torque_limit
        _, tc, ti = self.policy._told
        for row in self._sent:
            row[starts] = 0
        told_push_batch_k(tc, ti, self._sent, torques)
        held = np.empty(len(torques))
        told_applied_batch_k(tc, ti, self._sent, held)
        return held

    def __getattr__(self, name: str) -> Any:
        # the wrapped policy's diagnostics (last_solve_info, mode, ...) read through
        if name.startswith("_") or name in ("policy", "estimator"):
            raise AttributeError(name)
        return getattr(self.policy, name)

    def __repr__(self) -> str:
        return f"EstimatedPolicy({self.policy!r}, {self.estimator!r}, compensate={self.compensate})"


def with_estimator(
    policy: BatchPolicy,
    env: gym.Env,
    estimator: str | Mapping[str, Any] | Estimator,
    compensate: bool | None = None,
) -> EstimatedPolicy:
    """`policy` fed `estimator`'s state: ``policy = with_estimator(policy, env, "ekf")``.

    Parameters
    ----------
    policy : BatchPolicy
        A rip-gym batched policy (every built-in controller, a plugin's BatchPolicy).
    env : gym.Env
        The env both run in.
    estimator : str, mapping or Estimator
        [`estimator_of`][rip_gym.policies.estimated.estimator_of]'s spec.
    compensate : bool or None
        [`EstimatedPolicy`][rip_gym.policies.estimated.EstimatedPolicy]'s; None: the spec's ([`estimator_of`][rip_gym.policies.estimated.estimator_of]).

    Raises
    ------
    ValueError
        For a bad spec, a policy that is not batched, or an estimator of another dt.
    """
    made, compensates = estimator_of(estimator, env)
    return EstimatedPolicy(env, policy, made, compensates if compensate is None else compensate)
