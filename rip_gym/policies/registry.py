"""Policies by name, as Gymnasium finds environments: entry-point strings, resolved late.

A name maps to ``"module:attr"``, where ``attr`` is a callable ``(env, **kwargs) ->
Policy`` (a :class:`~rip_gym.policies.base.Policy` subclass or a factory). The module
is imported only by :func:`make_policy`, so ``rip_gym`` never imports ``nmpc`` (or
``ilc``) on its own, and the layers depend one way. A user's policy registers the
same way::

    register_policy("mine", "my_package.control:MyPolicy")
    policy = make_policy("mine", env, gain=2.0)

Registered now:

``zero``
    No input (:class:`~rip_gym.policies.base.ZeroPolicy`).
``lqr``
    The linear balancer alone (:class:`~rip_gym.policies.balancer.LQRBalancer`).
``nmpc``
    The paper's NMPC handing over to the balancer near the top
    (:func:`~rip_gym.policies.hybrid.make_nmpc_hybrid`).
``nmpc-alone``
    The paper's NMPC on its own (``nmpc.policy.NMPCPolicy``).
``energy``
    Åström–Furuta energy pumping handing over to the balancer near the top
    (:func:`~rip_gym.policies.hybrid.make_hybrid` of
    :class:`~rip_gym.policies.energy.EnergySwingUp`).
``ilc``
    Iterative learning control: learns the swing-up on the env first (or takes the
    ``path=`` run file), then plays it and hands over to the balancer
    (``ilc.policy.make_ilc_policy``).
``sac``, ``ppo``, ``td3``
    A stable-baselines3 model, ``models/<algo>.zip`` of the repository or the
    ``path=`` argument (:func:`rip_gym.training.rl.shipped_model`).
"""

from __future__ import annotations

import importlib
import inspect
import re
from collections.abc import Callable
from typing import Any

import gymnasium as gym

from rip_gym.policies.base import Policy

__all__ = ["load_entry_point", "make_policy", "policy_names", "register_policy"]

_ENTRY_POINT = re.compile(r"^[A-Za-z_][\w.]*:[A-Za-z_][\w.]*$")
_REGISTRY: dict[str, str | Callable[..., Policy]] = {}


def register_policy(name: str, entry_point: str | Callable[..., Policy], overwrite: bool = False) -> None:
    """Register a policy under `name`.

    Parameters
    ----------
    name : str
        The name for :func:`make_policy` and ``rip-gym evaluate``.
    entry_point : str or callable
        ``"module:attr"`` (imported when first made), or the callable itself, taking
        ``(env, **kwargs)`` and returning a policy.
    overwrite : bool
        Replace an existing registration instead of raising.

    Raises
    ------
    ValueError
        If `name` is taken (and not `overwrite`), empty, or `entry_point` is neither
        callable nor a ``"module:attr"`` string.
    """
    if not isinstance(name, str) or not name:
        raise ValueError(f"policy name must be a non-empty string, got {name!r}")
    if name in _REGISTRY and not overwrite:
        raise ValueError(
            f"policy {name!r} is already registered (to {_REGISTRY[name]!r}); pass overwrite=True"
        )
    if not callable(entry_point) and not (isinstance(entry_point, str) and _ENTRY_POINT.match(entry_point)):
        raise ValueError(f"entry_point must be 'module:attr' or a callable, got {entry_point!r}")
    _REGISTRY[name] = entry_point


def policy_names() -> list[str]:
    """The registered names, sorted."""
    return sorted(_REGISTRY)


def load_entry_point(entry_point: str) -> Callable[..., Any]:
    """Import ``"module:attr"`` (attr may be dotted) and return the attribute.

    Raises
    ------
    ValueError
        If the string is not of that form.
    ImportError
        If the module cannot be imported or has no such attribute.
    """
    if not _ENTRY_POINT.match(entry_point):
        raise ValueError(f"entry point must be 'module:attr', got {entry_point!r}")
    module_name, _, attr = entry_point.partition(":")
    obj: Any = importlib.import_module(module_name)
    for part in attr.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError:
            raise ImportError(
                f"module {module_name!r} has no attribute {attr!r} (entry point {entry_point!r})"
            ) from None
    return obj


def make_policy(name: str, env: gym.Env, **kwargs: Any) -> Policy:
    """Build the policy registered as `name` for `env`.

    Parameters
    ----------
    name : str
        A registered name (:func:`policy_names`).
    env : gym.Env
        The env the policy will control.
    **kwargs
        Passed to the entry point.

    Raises
    ------
    ValueError
        For an unknown name (the message lists the registered ones), or keyword
        arguments the entry point does not take.
    ImportError
        If the entry point's module cannot be imported (e.g. ``nmpc`` not installed).
    """
    if name not in _REGISTRY:
        raise ValueError(f"unknown policy {name!r}; allowed: {policy_names()}")
    entry_point = _REGISTRY[name]
    factory = load_entry_point(entry_point) if isinstance(entry_point, str) else entry_point
    try:
        inspect.signature(factory).bind(env, **kwargs)
    except TypeError as err:  # checked before the call, so a TypeError inside still surfaces as such
        raise ValueError(f"policy {name!r} ({entry_point}) does not take these arguments: {err}") from None
    except ValueError:  # no signature to inspect (some builtins): let the call decide
        pass
    return factory(env, **kwargs)


register_policy("zero", "rip_gym.policies.base:ZeroPolicy")
register_policy("lqr", "rip_gym.policies.balancer:LQRBalancer")
register_policy("nmpc", "nmpc.hybrid:make_nmpc_hybrid")
register_policy("nmpc-alone", "nmpc.policy:NMPCPolicy")
register_policy("energy", "rip_gym.policies.energy:make_energy_hybrid")
register_policy("ilc", "ilc.policy:make_ilc_policy")
register_policy("sac", "rip_gym.training.rl:load_sac")
register_policy("ppo", "rip_gym.training.rl:load_ppo")
register_policy("td3", "rip_gym.training.rl:load_td3")
