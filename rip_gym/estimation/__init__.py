"""Layer 3: state estimators from the encoder angles and the applied torque, for any policy.

``make_estimator(name, env, **settings)`` builds one by name; every one takes the measured
state a policy reads and the torque it applied, and returns (θ1, θ2, θ̇1, θ̇2)
([`Estimator`][rip_gym.estimation.base.Estimator]):

``"euler"``, ``"washout"``
    The env's velocity estimators on the angles ([`rip_gym.estimation.difference`][]).
``"kalman"``
    The balancer's linear observer about the upright ([`rip_gym.estimation.kalman`][]).
``"ekf"``
    The extended Kalman filter on the Appendix-B model, optionally with the arm's
    disturbance torque as a state ([`rip_gym.estimation.ekf`][]).
``"ukf"``
    The EKF with the prediction by sigma points ([`rip_gym.estimation.ukf`][]).
``"mhe"``
    Moving horizon over the last samples, its arrival cost from the EKF
    ([`rip_gym.estimation.mhe`][]).

A policy takes one with ``make_policy(name, env, estimator="ekf")`` or
``--policy-arg estimator=ekf`` ([`rip_gym.policies.estimated.with_estimator`][]).
"""

from __future__ import annotations

import inspect
from collections.abc import Callable
from typing import Any

import gymnasium as gym

from rip_gym.estimation.base import Estimator, env_sensing
from rip_gym.estimation.difference import DifferenceEstimator
from rip_gym.estimation.ekf import ExtendedKalman
from rip_gym.estimation.kalman import KalmanEstimator
from rip_gym.estimation.mhe import MovingHorizon
from rip_gym.estimation.ukf import UnscentedKalman

__all__ = ["ESTIMATORS", "Estimator", "env_sensing", "estimator_names", "make_estimator", "settings_of"]


def _euler(env: gym.Env) -> Estimator:
    """The Euler difference (it has no settings)."""
    return DifferenceEstimator(env, "euler")


def _washout(env: gym.Env, washout_cutoff: float | None = None) -> Estimator:
    """The washout filter; its cutoff the env's unless given."""
    return DifferenceEstimator(env, "washout", washout_cutoff)


_NAMED = (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY)
#: The estimators by name, each a factory ``(env, **settings) -> Estimator``.
ESTIMATORS: dict[str, Callable[..., Estimator]] = {
    "euler": _euler,
    "washout": _washout,
    "kalman": KalmanEstimator,
    "ekf": ExtendedKalman,
    "ukf": UnscentedKalman,
    "mhe": MovingHorizon,
}


def estimator_names() -> list[str]:
    """The estimators' names, in the order of [`ESTIMATORS`][rip_gym.estimation.ESTIMATORS]."""
    return list(ESTIMATORS)


def make_estimator(name: str, env: gym.Env, **settings: Any) -> Estimator:
    """The estimator `name` for `env`, with `settings` (its keywords).

    Raises
    ------
    ValueError
        For an unknown name (the message lists the estimators), a setting the estimator
        does not take (the message lists those it takes), or a value it refuses.
    """
    if name not in ESTIMATORS:
        raise ValueError(f"unknown estimator {name!r}; allowed: {', '.join(ESTIMATORS)}")
    factory = ESTIMATORS[name]
    allowed = settings_of(factory)
    unknown = sorted(set(settings) - set(allowed))
    if unknown:
        raise ValueError(f"estimator {name!r} does not take {unknown}; allowed: {', '.join(allowed) or 'none'}")
    return factory(env, **settings)


def settings_of(factory: Callable[..., Estimator]) -> list[str]:
    """The keywords an estimator's factory takes after the env, a subclass's that it passes on
    to its base (``**settings``) included."""
    if not isinstance(factory, type):
        return [p.name for p in inspect.signature(factory).parameters.values() if p.kind in _NAMED][1:]
    names: list[str] = []
    for owner in factory.__mro__:
        if "__init__" not in vars(owner):
            continue
        parameters = inspect.signature(owner.__init__).parameters.values()
        names += [p.name for p in parameters if p.kind in _NAMED][2:]  # after self and env
        if all(p.kind != p.VAR_KEYWORD for p in parameters):
            break
    return names
