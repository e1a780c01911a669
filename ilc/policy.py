"""Plugin ilc, layer 5: the registry's ``"ilc"``, a playback policy learned on the env first.

[`make_ilc_policy`][ilc.policy.make_ilc_policy] learns the swing-up with trials on the env's own configuration
([`ilc.learning.learn_on`][]), or reads a run file learned on the same plant, and
plays it with the hand-over to the balancer ([`ilc.playback.ILCHybridPolicy`][]).
"""

from __future__ import annotations

import os
from collections.abc import Mapping

import gymnasium as gym
import numpy as np

from ilc.learning import learn_on, options_for, settings_for
from ilc.playback import ILCHybridPolicy
from ilc.runfile import LearningRun, load_run, summary
from ilc.trials import trial_env
from rip_gym.model.params import PendulumParams
from rip_gym.policies.base import told_actuator
from rip_gym.policies.hybrid import DEFAULT_CAPTURE, DEFAULT_RELEASE, CaptureRegion

__all__ = ["check_plant", "make_ilc_policy"]


def make_ilc_policy(
    env: gym.Env,
    path: str | os.PathLike[str] | None = None,
    seed: int = 0,
    max_trials: int | None = None,
    capture: CaptureRegion | Mapping[str, float] = DEFAULT_CAPTURE,
    release: float = DEFAULT_RELEASE,
    verbose: bool = True,
    preset: str = "default",
    params: str | PendulumParams | Mapping[str, float] | None = None,
    actuator: Mapping[str, float] | str | None = None,
) -> ILCHybridPolicy:
    """[`ILCHybridPolicy`][ilc.playback.ILCHybridPolicy] for `env`: learned on it now, or read from a run file.

    With no `path` the swing-up is first learned ([`ilc.learning.learn_on`][]) with
    trials on `env`'s own configuration: its plant, dt, torque limit (the penalty's
    u_max), sensors and velocity estimator. The learning's default Euler estimates
    (``ilc.trials.DEFAULT_ENV``) are not imposed: its update uses central
    differences of the encoder angles (``rates="centered"``), not the env's rates, so
    the estimator only matters to the balancer, which should be the one evaluated.
    With `path`, the run file of [`ilc.runfile`][] (e.g. of ``rip-gym learn``) is
    used as it is, if it was learned on the same plant.

    The learned input is that of the first captured trial, else of the trial with
    the smallest end-point merit; the balancer's model is the run's model.

    Parameters
    ----------
    env : gym.Env
        The rip-gym env the policy will control.
    path : path or None
        A run file; None learns.
    seed : int
        Seed of the learning (same seed, same learned input); unused with `path`.
    max_trials : int or None
        Trials at most (None: ``LearningOptions``' default); unused with `path`.
    capture, release :
        As for [`HybridPolicy`][rip_gym.policies.hybrid.HybridPolicy].
    verbose : bool
        Print [`ilc.runfile.summary`][], the number of trials and the capture.
    preset : str
        The learning's configuration, a name of `ilc.learning.PRESETS`:
        ``"default"`` (N = 30 Laguerre functions, the capped update) or ``"paper"``
        (Section 5.1's N = 10, a = 0.9 per 5 ms sample, the paper's update; see
        [`ilc.learning`][]); unused with `path`.
    params : str, PendulumParams, mapping or None
        The model of the learning's update and of the balancer
        ([`rip_gym.model.params.get_params`][]: a preset name, a params file such as
        ``rip-gym identify --params-out`` writes, or field overrides); None: the
        preset's, ``"default"``. A run file has its own: not with `path`.
    actuator : mapping, str or None
        The actuator the balancer and the hand-over are told
        ([`ilc.playback.ILCHybridPolicy`][]); the learning, on the env, meets its delays
        as they are. None: not told.

    Returns
    -------
    ILCHybridPolicy
        With ``info``: ``learning_trials``, ``captured_at``, ``learned_trial``,
        ``seed`` and ``source`` (the run file, or ``"learned"``).

    Raises
    ------
    ValueError
        If the run file's plant (dt, torque limit, parameters) is not `env`'s, `params`
        is given with `path`, (when learning) the preset or `params` is unknown, or the
        actuator is refused (before any learning).
    """
    told_actuator(actuator, env)  # refused before the learning
    if path is None:
        settings = settings_for(env, preset, **({} if params is None else {"params": params}))
        options = options_for(preset, **({} if max_trials is None else {"max_trials": max_trials}))
        run = learn_on(env, seed, options, settings, progress=None if verbose else False)
    elif params is not None:
        raise ValueError(f"params is the model a learning uses; the run file {path} has its own")
    else:
        run = load_run(path)
        check_plant(run, env, path)
    if verbose:
        print(summary(run) + ("" if path is None else f" [{path}]"))
    policy = ILCHybridPolicy(
        env, run.feedforward(), params=run.settings.params, capture=capture, release=release, actuator=actuator
    )
    policy.info = {
        "learning_trials": len(run.trials),
        "captured_at": run.captured_at,
        "learned_trial": run.learned_trial().index,
        "seed": run.seed,
        "source": "learned" if path is None else str(path),
    }
    return policy


def check_plant(run: LearningRun, env: gym.Env, path: str | os.PathLike[str] = "the run") -> None:
    """Raise ``ValueError`` unless `run` was learned on `env`'s plant.

    A learned feedforward is specific to the plant it was learned on: compared are
    the dt, the torque limit and the plant's parameters (sensors and estimator may
    differ: they do not change what the input does).
    """
    learned = trial_env(run.settings, run.options, run.env_kwargs)  # the run's plant, as it was made
    try:
        mine, theirs = env.unwrapped, learned.unwrapped
        mismatches = [
            f"{name} {getattr(theirs, name):g} (the env's: {getattr(mine, name):g})"
            for name in ("dt", "torque_limit")
            if not np.isclose(getattr(theirs, name), getattr(mine, name), rtol=1e-9, atol=0.0)
        ]
        a, b = theirs.params.as_dict(), mine.params.as_dict()
        mismatches += [
            f"params.{k} {a[k]:.6g} (the env's: {b[k]:.6g})"
            for k in a
            if not np.isclose(a[k], b[k], rtol=1e-9, atol=0.0)
        ]
    finally:
        learned.close()
    if mismatches:
        raise ValueError(f"{path} was learned on another plant: " + "; ".join(mismatches))
