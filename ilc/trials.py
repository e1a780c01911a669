"""Plugin ilc, layer 5: trials on the plant (Section 2.2, step 2) and what they measure.

A trial plays the input ``u = Ψ λ`` on the plant, open loop for the M samples of the
horizon, and records the measured trajectory: the encoder angles, unwrapped
([`measured_states`][ilc.trials.measured_states]), and as rates by default central differences of them
([`centered_velocities`][ilc.trials.centered_velocities]; ``rates="measured"`` takes the env's estimates as they
are). From sample M on the linear balancer may take over
([`ilc.playback.ILCHybridPolicy`][]); the trial lasts the episode (5 s by default).

**Capture**: the balancer took over, held the pendulum to the episode's end, and the
true pendulum stayed within 0.2 rad of upright for at least the last 0.5 s
([`rip_gym.evaluation.evaluate.swing_up_time`][]).

Trials start as the env resets, hanging at rest up to uniform noise of ±0.05 (rad,
rad/s) on each state variable, drawn from the reset's seed: trial i of a run with seed
s resets with [`trial_seed`][ilc.trials.trial_seed] (s, i), so the trials of an interrupted run and of
its resumption are the same.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np

from ilc.openloop import ILCSettings, endpoint_error, weighted_norm
from ilc.playback import ILCHybridPolicy
from ilc.runfile import LearningOptions, Trial, check_rates
from rip_gym.envs.make import make_env
from rip_gym.evaluation.episodes import EpisodeResult, run_episode
from rip_gym.evaluation.evaluate import max_abs_torque, swing_up_time
from rip_gym.model import linalg
from rip_gym.model.shooting import penalty
from rip_gym.policies.balancer import LQRBalancer
from rip_gym.policies.base import observation_to_state
from rip_gym.policies.hybrid import BALANCE

__all__ = [
    "DEFAULT_ENV",
    "TrialRecord",
    "centered_velocities",
    "measured_states",
    "run_trial",
    "trial_env",
    "trial_seed",
]

#: Env keywords of the learning plant that the learning relies on: the paper's Euler
#: velocity estimates, and the angles as they are (the trig layout would work too).
DEFAULT_ENV: Mapping[str, Any] = {"velocity_estimator": "euler", "obs_mode": "angles"}


@dataclasses.dataclass
class TrialRecord:
    """A trial with its recordings (not saved)."""

    trial: Trial
    episode: EpisodeResult
    measured: np.ndarray  # (n+1, 4) measured (θ1, θ2, θ̇1, θ̇2), angles unwrapped, rates as chosen


class _ObservationRecorder(gym.Wrapper):
    """Keeps the observations of an episode, which run_episode does not return."""

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        self.observations = [obs]
        return obs, info

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        out = self.env.step(action)
        self.observations.append(out[0])
        return out


def trial_env(
    settings: ILCSettings, options: LearningOptions, env_kwargs: Mapping[str, Any] | None = None
) -> gym.Env:
    """The learning plant: the env of `DEFAULT_ENV` and `env_kwargs`, a trial long.

    Raises
    ------
    ValueError
        If the env's control period is not the settings' dt, or a trial would be
        shorter than the horizon.
    """
    kwargs = {**DEFAULT_ENV, **dict(env_kwargs or {})}
    env = make_env(max_episode_steps=max(1, round(options.duration / settings.dt)), **kwargs)
    if not math.isclose(env.unwrapped.dt, settings.dt, rel_tol=1e-9):
        env.close()
        raise ValueError(f"the env's dt {env.unwrapped.dt} differs from the ILC settings' dt {settings.dt}")
    if options.duration < settings.horizon:
        env.close()
        raise ValueError(
            f"a trial ({options.duration} s) must last at least the horizon ({settings.horizon} s)"
        )
    return env


def trial_seed(seed: int, index: int) -> int:
    """Reset seed of trial `index` of a run with `seed` (distinct for distinct pairs)."""
    return int(np.random.SeedSequence([int(seed), int(index)]).generate_state(1)[0])


def measured_states(observations: np.ndarray) -> np.ndarray:
    """Measured (θ1, θ2, θ̇1, θ̇2) with the angles unwrapped along time.

    The observation's angles are wrapped to [−π, π); the learning needs them continuous
    (the arm turns several times, the pendulum passes ±π on its way up).
    """
    Y = np.array(observations, dtype=float)
    Y[:, :2] = np.unwrap(Y[:, :2], axis=0)
    return Y


def centered_velocities(measured: np.ndarray, dt: float) -> np.ndarray:
    """The measured states with the rates replaced by central differences of the angles.

    After a trial the readings of both neighbours of a sample are known, so the rate
    at sample k can be ``(y_{k+1} − y_{k−1}) / (2 dt)``, which is second-order accurate
    at t_k; the Euler estimate ``(y_k − y_{k−1}) / dt`` is the rate half a sample
    earlier. In a swing the pendulum accelerates at up to about 450 rad/s², so the
    Euler rates put the linearization half a sample off the measured angles: for the
    model's swing-up played on the nominal plant (ideal encoders), the gradient's θ̇2
    row from Euler rates is 2.7 times the plant's finite-difference gradient, from
    central ones within 10 % of it. The first and last samples keep their rates.
    """
    Y = np.array(measured, dtype=float)
    Y[1:-1, 2:] = (Y[2:, :2] - Y[:-2, :2]) / (2.0 * dt)
    return Y


def run_trial(
    env: gym.Env,
    coefficients: np.ndarray,
    settings: ILCSettings,
    seed: int | None,
    balancer: LQRBalancer,
    index: int = 0,
    step: float = 0.0,
    base: int | None = None,
    rates: str = "centered",
    start: np.ndarray | None = None,
) -> TrialRecord:
    """Play ``u = Ψ λ`` on the plant, hand over to `balancer` after it, and measure.

    Parameters
    ----------
    env : gym.Env
        The plant (e.g. [`trial_env`][ilc.trials.trial_env]); its time limit sets the trial's length.
    coefficients : (N,) array
        λ.
    settings : ILCSettings
    seed : int or None
        Seed of the env's reset (the start's noise).
    balancer : LQRBalancer
        Built for `env` (and reused across trials).
    index, step, base : int, float, int or None
        Recorded in the [`Trial`][ilc.runfile.Trial].
    rates : {"centered", "measured"}
        The rates of the measured trajectory: central differences of the angles
        ([`centered_velocities`][ilc.trials.centered_velocities]) or the env's own estimates.
    start : (4,) array or None
        Start exactly at this (θ1, θ2, θ̇1, θ̇2) instead of the reset's noisy hanging state.
    """
    check_rates(rates)
    lam = np.asarray(coefficients, dtype=float)
    inputs = linalg.matmul(settings.psi(), lam)
    recorder = _ObservationRecorder(env)
    policy = ILCHybridPolicy(env, inputs, balancer=balancer)
    options = None if start is None else {"state": np.asarray(start, dtype=float)}
    episode = run_episode(recorder, policy, seed=seed, options=options)
    measured = _measured(recorder.observations, env.unwrapped.obs_mode, settings.dt, rates)
    M = settings.steps
    if len(episode.torques) < M:
        raise RuntimeError(f"the trial ended after {len(episode.torques)} samples, before the horizon's {M}")
    e = endpoint_error(measured[M], settings)
    z, _ = penalty(inputs, settings.gamma, settings.u_max)
    capture_time = _capture_time(episode)
    trial = Trial(
        index=index,
        seed=-1 if seed is None else int(seed),
        start=episode.states[0].copy(),
        coefficients=lam.copy(),
        end_error=e,
        error_norm=weighted_norm(e, settings),
        penalty=float(z),
        captured=capture_time is not None,
        capture_time=capture_time,
        max_abs_torque=max_abs_torque(episode.torques[:M]),
        step=float(step),
        base=base,
    )
    return TrialRecord(trial, episode, measured)


def _measured(observations: list[np.ndarray], obs_mode: str, dt: float, rates: str) -> np.ndarray:
    """The measured states of a trial's observations, angles unwrapped, with the `rates` asked for."""
    measured = measured_states([observation_to_state(o, obs_mode) for o in observations])
    return centered_velocities(measured, dt) if rates == "centered" else measured


def _capture_time(episode: EpisodeResult) -> float | None:
    """Time (s) of the balancer's final take-over if the trial was captured, else None."""
    modes = episode.modes or ()
    if not (modes and modes[-1] == BALANCE and swing_up_time(episode.times, episode.states) is not None):
        return None
    k = len(modes)
    while k > 0 and modes[k - 1] == BALANCE:
        k -= 1
    return float(episode.times[k])
