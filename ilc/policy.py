"""Plugin ilc, layer 5: playback of a learned feedforward as rip-gym policies.

:class:`ILCPolicy`
    Plays the input u_0 … u_{M−1} (N·m) by step count, one per ``act``, then holds 0.
    Alone, or as the swing-up of :class:`rip_gym.policies.hybrid.HybridPolicy`, which
    hands over to the balancer as soon as the pendulum enters the capture region.
    (HybridPolicy resets its swing-up when the balancer lets go, which restarts the
    playback; :class:`ILCHybridPolicy` does not.)
:class:`ILCHybridPolicy`
    The learning's trial policy: the playback, open loop, for all of its M samples;
    from then on the hand-over of HybridPolicy between holding 0 and the
    :class:`~rip_gym.policies.balancer.LQRBalancer`. The learning measures the
    open-loop end state at sample M, so the balancer must not act before it; playing
    a learned input the same way reproduces the conditions it was learned under.

:func:`make_ilc_policy` builds the latter for an env, learning it there first or
from a run file of :mod:`ilc.learning`; it is the registry's ``"ilc"``.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np

from rip_gym.model.params import PendulumParams
from rip_gym.policies.balancer import LQRBalancer
from rip_gym.policies.base import Policy, ZeroPolicy
from rip_gym.policies.hybrid import DEFAULT_CAPTURE, DEFAULT_RELEASE, CaptureRegion, HybridPolicy

if TYPE_CHECKING:  # ilc.learning imports this module
    from ilc.learning import LearningRun

__all__ = ["ILCHybridPolicy", "ILCPolicy", "check_plant", "make_ilc_policy"]


class ILCPolicy(Policy):
    """Open-loop playback: u[k] at the k-th ``act`` since :meth:`reset`, then 0.

    Parameters
    ----------
    env : gym.Env
        A rip-gym env (its dt should be the one the input was made for).
    inputs : (M,) array
        Torques (N·m); they are saturated by the env, not here.

    Attributes
    ----------
    step : int
        Samples played since the last reset.
    """

    def __init__(self, env: gym.Env, inputs: np.ndarray) -> None:
        super().__init__(env)
        u = np.array(inputs, dtype=float).reshape(-1)
        if u.size == 0 or not np.all(np.isfinite(u)):
            raise ValueError("inputs must be a non-empty sequence of finite torques (N·m)")
        u.flags.writeable = False
        self.inputs = u
        self.reset()

    def reset(self) -> None:
        """Start the playback again."""
        self.step = 0

    @property
    def playing(self) -> bool:
        """Whether samples of the input are left."""
        return self.step < len(self.inputs)

    def act(self, state: np.ndarray) -> float:
        torque = float(self.inputs[self.step]) if self.playing else 0.0
        self.step += 1
        return torque

    def __repr__(self) -> str:
        return f"ILCPolicy(steps={len(self.inputs)}, dt={self.dt}, max|u|={np.max(np.abs(self.inputs)):.3f})"


class ILCHybridPolicy(HybridPolicy):
    """Playback open loop to its end, then HybridPolicy's hand-over (zero input ↔ balancer).

    Parameters
    ----------
    env : gym.Env
        The rip-gym env.
    inputs : (M,) array
        The feedforward (N·m).
    balancer : LQRBalancer or None
        None builds one for `env` with the model `params`.
    params : str, PendulumParams or mapping
        The balancer's model, if it is built here.
    capture, release :
        As for :class:`~rip_gym.policies.hybrid.HybridPolicy`.

    Attributes
    ----------
    playback : ILCPolicy
        The open-loop part; ``mode`` is ``"swing-up"`` while it plays.
    info : dict
        How the input was learned (filled by :func:`make_ilc_policy`; reported by
        :func:`rip_gym.evaluation.evaluate.evaluate`).
    """

    def __init__(
        self,
        env: gym.Env,
        inputs: np.ndarray,
        balancer: LQRBalancer | None = None,
        params: str | PendulumParams | Mapping[str, float] | None = "default",
        capture: CaptureRegion | Mapping[str, float] = DEFAULT_CAPTURE,
        release: float = DEFAULT_RELEASE,
    ) -> None:
        self.playback = ILCPolicy(env, inputs)  # before super(), whose reset() resets it
        self.info: dict[str, Any] = {}
        super().__init__(ZeroPolicy(env), balancer or LQRBalancer(env, params=params), capture, release)

    def reset(self) -> None:
        super().reset()
        self.playback.reset()

    def act(self, state: np.ndarray) -> float:
        if self.playback.playing:
            return self.playback.act(state)
        return super().act(state)

    def __repr__(self) -> str:
        return f"ILCHybridPolicy({self.playback!r}, {self.balancer!r}, capture={self.capture}, release={self.release})"


def make_ilc_policy(
    env: gym.Env,
    path: str | os.PathLike[str] | None = None,
    seed: int = 0,
    max_trials: int | None = None,
    capture: CaptureRegion | Mapping[str, float] = DEFAULT_CAPTURE,
    release: float = DEFAULT_RELEASE,
    verbose: bool = True,
) -> ILCHybridPolicy:
    """:class:`ILCHybridPolicy` for `env`: learned on it now, or read from a run file.

    With no `path` the swing-up is first learned (:func:`ilc.learning.learn_on`) with
    trials on `env`'s own configuration: its plant, dt, torque limit (the penalty's
    u_max), sensors and velocity estimator. The learning's default Euler estimates
    (``ilc.learning.DEFAULT_ENV``) are not imposed: its update uses central
    differences of the encoder angles (``rates="centered"``), not the env's rates, so
    the estimator only matters to the balancer, which should be the one evaluated.
    With `path`, the run file of :mod:`ilc.learning` (e.g. of ``rip-gym learn``) is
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
        As for :class:`~rip_gym.policies.hybrid.HybridPolicy`.
    verbose : bool
        Print :func:`ilc.learning.summary`, the number of trials and the capture.

    Returns
    -------
    ILCHybridPolicy
        With ``info``: ``learning_trials``, ``captured_at``, ``learned_trial``,
        ``seed`` and ``source`` (the run file, or ``"learned"``).

    Raises
    ------
    ValueError
        If the run file's plant (dt, torque limit, parameters) is not `env`'s.
    """
    # imported here: ilc.learning imports this module
    from ilc.learning import LearningOptions, learn_on, load_run, summary

    if path is None:
        options = LearningOptions() if max_trials is None else LearningOptions(max_trials=max_trials)
        run = learn_on(env, seed, options, progress=None if verbose else False)
    else:
        run = load_run(path)
        check_plant(run, env, path)
    if verbose:
        print(summary(run) + ("" if path is None else f" [{path}]"))
    policy = ILCHybridPolicy(
        env, run.feedforward(), params=run.settings.params, capture=capture, release=release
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
    from ilc.learning import make_env

    learned = make_env(run.settings, run.options, run.env_kwargs)  # the run's plant, as it was made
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
