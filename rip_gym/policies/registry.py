"""Layer 4: policies by name, as Gymnasium finds environments: entry-point strings, resolved late.

A name maps to ``"module:attr"``, where ``attr`` is a callable ``(env, **kwargs) ->
Policy`` (a [`Policy`][rip_gym.policies.base.Policy] subclass or a factory). The module
is imported only by [`make_policy`][rip_gym.policies.registry.make_policy]. Names come from three places:

- rip-gym's own policies, registered below;
- installed plugins: every entry point of the group ``rip_gym.policies`` in the
  package metadata, e.g. in a plugin's ``pyproject.toml``:

      [project.entry-points."rip_gym.policies"]
      mine = "my_package.control:MyPolicy"

  which is how the paper's controllers arrive (``nmpc``, ``nmpc-alone`` and ``ilc``
  are entry points of the ``nmpc`` and ``ilc`` packages), so that ``rip_gym`` names
  them only as strings in its metadata and never imports them on its own;
- [`register_policy`][rip_gym.policies.registry.register_policy] at run time (a script, or a module loaded by
  ``rip-gym --import MODULE`` or the ``RIP_GYM_PLUGINS`` environment variable):

      register_policy("mine", "my_package.control:MyPolicy")
      policy = make_policy("mine", env, gain=2.0)

An argument that sets part of a setting whose default is a mapping merges into it
(`merged_arguments`): ``nmpc-robust``'s ``estimator={'name': 'ekf', ...}`` keeps its
other settings under ``estimator=ekf`` or ``estimator.disturbance_noise=0.05``.

A policy *spec* names a policy with the arguments of its entry point, so that variants
of one controller stand side by side in a comparison: ``NAME[:KEY=VALUE[:KEY=VALUE...]]``,
e.g. ``nmpc:release=0.5`` or ``energy:params.m2=0.05`` (values are Python literals, a
dotted key sets one entry of a mapping, as ``--policy-arg`` does); several are a comma
list, ``nmpc:release=0.5,lqr`` ([`split_policy_specs`][rip_gym.policies.registry.split_policy_specs], [`parse_policy_spec`][rip_gym.policies.registry.parse_policy_spec]).

[`registrations`][rip_gym.policies.registry.registrations] and [`restore`][rip_gym.policies.registry.restore] carry the run-time registrations into the
worker processes of ``rip-gym compare``.

rip-gym's own:

``zero``
    No input ([`ZeroPolicy`][rip_gym.policies.base.ZeroPolicy]).
``lqr``
    The linear balancer alone ([`LQRBalancer`][rip_gym.policies.balancer.LQRBalancer]).
``energy``
    Åström–Furuta energy pumping handing over to the balancer near the top
    ([`make_hybrid`][rip_gym.policies.hybrid.make_hybrid] of
    [`EnergySwingUp`][rip_gym.policies.energy.EnergySwingUp]).
``excite``
    Excitation for system identification: a multisine, chirp or PRBS torque with a
    weak arm-centring term ([`ExcitationPolicy`][rip_gym.policies.excite.ExcitationPolicy]).
``sac``, ``ppo``, ``td3``
    A stable-baselines3 model: ``rip_gym/policies/models/<algo>.zip``, shipped in the
    package, or the ``path=`` argument ([`rip_gym.policies.trained.shipped_model`][]).
``sac-robust``
    SAC trained with an observation history (its last commands and observations) under an
    ``action_delay``, a ``torque_lag`` and Coulomb frictions drawn per episode, pushes and
    noise, told nothing of any; it keeps the history itself on a plain env
    (``rip_gym/policies/models/sac-robust.zip``, ``.json``).
"""

from __future__ import annotations

import dataclasses
import importlib
import importlib.metadata
import inspect
import os
import re
import warnings
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import gymnasium as gym

from rip_gym.envs.make import merged, parse_overrides
from rip_gym.policies.base import Policy

__all__ = [
    "ENTRY_POINT_GROUP",
    "ESTIMATOR",
    "PLUGINS_VARIABLE",
    "PolicySpec",
    "check_policy_arguments",
    "entry_point",
    "import_plugins",
    "load_entry_point",
    "make_policy",
    "merged_arguments",
    "parse_policy_spec",
    "parse_policy_specs",
    "policy_names",
    "register_policy",
    "registrations",
    "restore",
    "split_policy_specs",
]

#: The entry-point group in which installed packages declare their policies.
ENTRY_POINT_GROUP = "rip_gym.policies"
#: The keyword of [`make_policy`][rip_gym.policies.registry.make_policy] that feeds a policy an estimator's state.
ESTIMATOR = "estimator"
#: Environment variable naming modules to import for their registrations (comma-separated).
PLUGINS_VARIABLE = "RIP_GYM_PLUGINS"

_ENTRY_POINT = re.compile(r"^[A-Za-z_][\w.]*:[A-Za-z_][\w.]*$")
_REGISTRY: dict[str, str | Callable[..., Policy]] = {}
# Names registered at run time (not rip-gym's own, not entry points): what workers must be told.
_RUNTIME: set[str] = set()
_discovered = False
# Registered, but not controllers: excitation drives the rig to identify it.
_NOT_CONTROLLERS = frozenset({"excite"})


def register_policy(name: str, entry_point: str | Callable[..., Policy], overwrite: bool = False) -> None:
    """Register a policy under `name`.

    Parameters
    ----------
    name : str
        The name for [`make_policy`][rip_gym.policies.registry.make_policy] and ``rip-gym evaluate``.
    entry_point : str or callable
        ``"module:attr"`` (imported when first made), or the callable itself, taking
        ``(env, **kwargs)`` and returning a policy.
    overwrite : bool
        Replace an existing registration instead of raising.

    Raises
    ------
    ValueError
        If `name` is taken by another entry point (and not `overwrite`), empty, or
        `entry_point` is neither callable nor a ``"module:attr"`` string. Registering
        the same again does nothing: a worker that imports the registering module
        after receiving its registrations registers them once more.
    """
    _discover()
    _register(name, entry_point, overwrite)
    _RUNTIME.add(name)


def _register(name: str, entry_point: str | Callable[..., Policy], overwrite: bool = False) -> None:
    if not isinstance(name, str) or not name:
        raise ValueError(f"policy name must be a non-empty string, got {name!r}")
    if name in _REGISTRY and not overwrite and _REGISTRY[name] != entry_point:  # the same again: a re-import
        raise ValueError(
            f"policy {name!r} is already registered (to {_REGISTRY[name]!r}); pass overwrite=True"
        )
    if not callable(entry_point) and not (isinstance(entry_point, str) and _ENTRY_POINT.match(entry_point)):
        raise ValueError(f"entry_point must be 'module:attr' or a callable, got {entry_point!r}")
    _REGISTRY[name] = entry_point


def _discover() -> None:
    """Register the entry points of installed packages, once; imports none of them."""
    global _discovered
    if _discovered:
        return
    _discovered = True
    for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
        if ep.name in _REGISTRY:  # rip-gym's own names stay what they are
            warnings.warn(
                f"entry point {ep.name!r} = {ep.value!r} of {ENTRY_POINT_GROUP!r} ignored: "
                f"the name is taken by {_REGISTRY[ep.name]!r}",
                stacklevel=3,
            )
            continue
        _register(ep.name, ep.value)


def policy_names(controllers: bool = False) -> list[str]:
    """The registered names (rip-gym's own, installed plugins', run-time), sorted; with
    `controllers`, without those that drive the rig for another purpose (``excite``),
    as ``rip-gym compare`` takes them by default."""
    _discover()
    return sorted(n for n in _REGISTRY if not (controllers and n in _NOT_CONTROLLERS))


def entry_point(name: str) -> str | Callable[..., Policy]:
    """What `name` is registered to: a ``"module:attr"`` string or a callable.

    Raises
    ------
    ValueError
        For an unknown name (the message lists the registered ones).
    """
    if name not in policy_names():
        raise ValueError(f"unknown policy {name!r}; allowed: {policy_names()}")
    return _REGISTRY[name]


def import_plugins(modules: Sequence[str] = ()) -> list[str]:
    """Import `modules` and those named by ``$RIP_GYM_PLUGINS`` for their registrations.

    Parameters
    ----------
    modules : sequence of str
        Module names (``my_package.control``), e.g. from ``rip-gym --import``.

    Returns
    -------
    list of str
        The modules imported, in order.

    Raises
    ------
    ValueError
        If one cannot be imported (the message names it and the error).
    """
    from_env = [m.strip() for m in os.environ.get(PLUGINS_VARIABLE, "").split(",") if m.strip()]
    names = list(dict.fromkeys([*from_env, *modules]))
    for name in names:
        try:
            importlib.import_module(name)
        except ImportError as err:
            source = f"${PLUGINS_VARIABLE}" if name in from_env else "--import"
            raise ValueError(f"cannot import plugin module {name!r} ({source}): {err}") from None
    return names


def registrations() -> dict[str, str | Callable[..., Policy]]:
    """The policies registered at run time (by [`register_policy`][rip_gym.policies.registry.register_policy]), by name.

    Installed plugins and rip-gym's own are found again by any process; these are
    what a worker process must be given ([`restore`][rip_gym.policies.registry.restore]).
    """
    return {name: _REGISTRY[name] for name in sorted(_RUNTIME) if name in _REGISTRY}


def restore(entries: Mapping[str, str | Callable[..., Policy]]) -> None:
    """Register `entries` (from [`registrations`][rip_gym.policies.registry.registrations]), replacing what the names held."""
    for name, entry_point in entries.items():
        register_policy(name, entry_point, overwrite=True)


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
        A registered name ([`policy_names`][rip_gym.policies.registry.policy_names]).
    env : gym.Env
        The env the policy will control.
    **kwargs
        Passed to the entry point, merged into its mapping defaults ([`merged_arguments`][rip_gym.policies.registry.merged_arguments]);
        ``estimator`` (a name of [`rip_gym.estimation`][] or ``{"name": NAME, **settings}``),
        unless the entry point takes one itself, feeds the policy that estimator's state
        ([`rip_gym.policies.estimated.with_estimator`][]).

    Raises
    ------
    ValueError
        For an unknown name (the message lists the registered ones), keyword
        arguments the entry point does not take (the message lists those it takes), an
        argument that cannot merge into its default, or an estimator that cannot be made
        or a policy that cannot take one.
    ImportError
        If the entry point's module cannot be imported (e.g. ``nmpc`` not installed).
    """
    factory = check_policy_arguments(name, kwargs)
    kwargs = merged_arguments(name, factory, kwargs)
    if ESTIMATOR not in kwargs or _takes(factory, ESTIMATOR):
        return factory(env, **kwargs)
    from rip_gym.policies.estimated import estimator_of, with_estimator

    policy_kwargs = {key: value for key, value in kwargs.items() if key != ESTIMATOR}
    estimator, compensate = estimator_of(kwargs[ESTIMATOR], env)  # refused before the policy is built
    return with_estimator(factory(env, **policy_kwargs), env, estimator, compensate)


def _takes(factory: Callable[..., Any], keyword: str) -> bool:
    """Whether `factory` takes `keyword` by name, not only through ``**kwargs``."""
    try:
        return keyword in inspect.signature(factory).parameters
    except ValueError:
        return False


def check_policy_arguments(name: str, kwargs: Mapping[str, Any]) -> Callable[..., Policy]:
    """The factory of `name`, once it is checked to take `kwargs` (nothing is built).

    Raises
    ------
    ValueError
        For an unknown name, keyword arguments the entry point does not take (the
        message lists those it takes), or one that cannot merge into its default
        (`merged_arguments`).
    ImportError
        If the entry point's module cannot be imported.
    """
    entry = entry_point(name)
    factory = load_entry_point(entry) if isinstance(entry, str) else entry
    try:
        signature = inspect.signature(factory)
    except ValueError:  # no signature to inspect (some builtins): let the call decide
        return factory
    if ESTIMATOR in kwargs and ESTIMATOR not in signature.parameters:  # make_policy's, not the factory's
        kwargs = {key: value for key, value in kwargs.items() if key != ESTIMATOR}
    try:
        signature.bind(None, **kwargs)  # None stands for the env
    except TypeError as err:  # checked before the call, so a TypeError inside still surfaces as such
        raise ValueError(
            f"policy {name!r} ({entry}) does not take these arguments: {err}; allowed: {_keywords(signature)}"
            f"{'' if ESTIMATOR in signature.parameters else f', {ESTIMATOR}'}"
        ) from None
    merged_arguments(name, factory, kwargs)
    return factory


def merged_arguments(name: str, factory: Callable[..., Any], kwargs: Mapping[str, Any]) -> dict[str, Any]:
    """`kwargs` of policy `name`, each mapping merged into `factory`'s default where that is a
    mapping ([`rip_gym.envs.make.merged`][]), so that an argument overrides part of a setting
    and keeps the rest; an estimator's name stands for ``{"name": NAME}``.

    Raises
    ------
    ValueError
        For another estimator than the default's that does not take the default's settings
        (`_merged_estimator`).
    """
    try:
        parameters = inspect.signature(factory).parameters
    except ValueError:
        return dict(kwargs)
    out = dict(kwargs)
    for key, value in kwargs.items():
        default = parameters[key].default if key in parameters else None
        if not isinstance(default, Mapping):
            continue
        if key == ESTIMATOR and isinstance(value, str):
            value = {"name": value}
        if isinstance(value, Mapping):
            out[key] = _merged_estimator(name, default, value) if key == ESTIMATOR else merged(default, value)
    return out


def _merged_estimator(name: str, default: Mapping[str, Any], given: Mapping[str, Any]) -> dict[str, Any]:
    """The estimator spec `given` merged into policy `name`'s `default`; a ValueError where
    `given` names another estimator and the settings it would carry over do not apply to it."""
    from rip_gym.estimation import ESTIMATORS, settings_of
    from rip_gym.policies.estimated import COMPENSATE

    spec = merged(default, given)
    carried = [key for key in default if key not in given and key != "name"]
    if spec.get("name") == default.get("name") or spec.get("name") not in ESTIMATORS:
        return spec  # an unknown name is make_estimator's to refuse, listing the estimators

    def misfits(estimator: str) -> list[str]:
        return [key for key in carried if key not in (*settings_of(ESTIMATORS[estimator]), COMPENSATE)]

    if misfits(spec["name"]):
        fitting = [estimator for estimator in ESTIMATORS if not misfits(estimator)]
        raise ValueError(
            f"{ESTIMATOR} {dict(given)!r} merges into policy {name!r}'s {dict(default)!r}: "
            f"{spec['name']!r} does not take its {', '.join(misfits(spec['name']))}; allowed: "
            f"an estimator that takes them ({', '.join(fitting)})"
        )
    return spec


def _keywords(signature: inspect.Signature) -> str:
    """The arguments a factory of `signature` takes after the env, for a refusal's message."""
    names = [
        f"**{p.name}" if p.kind is p.VAR_KEYWORD else p.name
        for p in list(signature.parameters.values())[1:]
        if p.kind is not p.VAR_POSITIONAL
    ]
    return ", ".join(names) or "none (the env only)"


@dataclasses.dataclass(frozen=True)
class PolicySpec:
    """A policy name and the keyword arguments of its entry point ([`parse_policy_spec`][rip_gym.policies.registry.parse_policy_spec]).

    Attributes
    ----------
    text : str
        The spec as given, ``nmpc:release=0.5``: a comparison's row label.
    name : str
        The registered name, ``nmpc``.
    kwargs : dict
        The arguments, ``{"release": 0.5}``.
    """

    text: str
    name: str
    kwargs: dict[str, Any]


def _split_outside_brackets(text: str, separator: str) -> list[str]:
    """`text` split at each `separator` that is outside brackets and quotes (of a literal)."""
    parts, depth, quote, start = [], 0, "", 0
    for i, char in enumerate(text):
        if quote:
            quote = "" if char == quote else quote
        elif char in "'\"":
            quote = char
        elif char in "([{":
            depth += 1
        elif char in ")]}":
            depth -= 1
        elif char == separator and depth == 0:
            parts.append(text[start:i])
            start = i + 1
    return [*parts, text[start:]]


def split_policy_specs(text: str) -> list[str]:
    """The specs of a comma list, ``nmpc:release=0.5,lqr``; a comma inside a literal's
    brackets or quotes (``energy:capture={'angle': 0.3, 'rate': 20.0}``) does not split."""
    return [part.strip() for part in _split_outside_brackets(text, ",") if part.strip()]


def parse_policy_spec(text: str) -> PolicySpec:
    """``NAME[:KEY=VALUE[:KEY=VALUE...]]`` as a [`PolicySpec`][rip_gym.policies.registry.PolicySpec]; the name is not looked up.

    Values are Python literals (or else strings); ``KEY.SUB=VALUE`` sets one entry of a
    mapping ([`rip_gym.envs.make.parse_overrides`][]); a colon inside a literal's
    brackets or quotes does not split.

    Raises
    ------
    ValueError
        For an empty name, an argument without ``=``, or a key given twice.
    """
    name, *items = (part.strip() for part in _split_outside_brackets(text.strip(), ":"))
    if not name:
        raise ValueError(f"policy spec {text!r} has no name; allowed: NAME or NAME:KEY=VALUE[:KEY=VALUE...]")
    keys = [item.partition("=")[0] for item in items]
    twice = sorted({key for key in keys if keys.count(key) > 1})
    if twice:
        raise ValueError(f"policy spec {text!r} gives {', '.join(twice)} twice: give each argument once")
    example = "nmpc:release=0.5 or energy:params.m2=0.05"
    return PolicySpec(text.strip(), name, parse_overrides(items, f"policy spec {text!r}", example))


def parse_policy_specs(texts: Sequence[str]) -> list[PolicySpec]:
    """The specs of `texts`, each checked: a registered name, arguments its entry point takes.

    A policy whose module cannot be imported here passes (its runs report it skipped).

    Raises
    ------
    ValueError
        For a malformed spec ([`parse_policy_spec`][rip_gym.policies.registry.parse_policy_spec]), an unknown name (listing the
        registered ones), an argument the entry point does not take (listing those it
        takes), or the same policy and arguments given twice.
    """
    specs = [parse_policy_spec(text) for text in texts]
    unknown = sorted({s.name for s in specs} - set(policy_names()))
    if unknown:
        raise ValueError(f"unknown policies {unknown}; allowed: {policy_names()}")
    for k, spec in enumerate(specs):
        if any((spec.name, spec.kwargs) == (other.name, other.kwargs) for other in specs[:k]):
            raise ValueError(f"policy {spec.text!r} is given twice: give each policy and arguments once")
        try:
            check_policy_arguments(spec.name, spec.kwargs)
        except ImportError:  # not installed here: its runs are reported skipped, with the reason
            pass
    return specs


_register("zero", "rip_gym.policies.base:ZeroPolicy")
_register("lqr", "rip_gym.policies.balancer:LQRBalancer")
_register("energy", "rip_gym.policies.energy:make_energy_hybrid")
_register("excite", "rip_gym.policies.excite:ExcitationPolicy")
_register("sac", "rip_gym.policies.trained:load_sac")
_register("ppo", "rip_gym.policies.trained:load_ppo")
_register("td3", "rip_gym.policies.trained:load_td3")
_register("sac-robust", "rip_gym.policies.trained:load_sac_robust")
