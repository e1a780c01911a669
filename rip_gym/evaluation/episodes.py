"""Layer 5: recorded episodes: one at a time on an env, or n at once on the native vector env.

[`run_episode`][rip_gym.evaluation.episodes.run_episode] records one episode of any policy with SB3's ``predict``. A policy
whose ``batched`` attribute is true takes ``(n, obs_dim)`` observations with
``episode_start`` of shape ``(n,)``; [`run_batch`][rip_gym.evaluation.episodes.run_batch] then runs n seeded episodes with
one call per step, the vector env stepping their rigs in one compiled pass. Sub-env i,
reset with the i-th seed, runs the episode of the single env reset with that seed, and a
batched policy is the same computation for each of its envs, so [`run_batch`][rip_gym.evaluation.episodes.run_batch] returns the
[`EpisodeResult`][rip_gym.evaluation.episodes.EpisodeResult] of [`run_episode`][rip_gym.evaluation.episodes.run_episode], bit for bit, but for the compute times:
each step's time is that of the batch's call divided by n (a share per episode).
[`record`][rip_gym.evaluation.episodes.record] picks the one or the other for a list of seeds.

An episode that the env's runaway guard ended is marked ``runaway`` (from
``info["runaway"]``) instead of warning: the evaluation counts them.
"""

from __future__ import annotations

import dataclasses
import time
import warnings
from collections.abc import Iterator, Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from rip_gym.envs.common import RUNAWAY_INFO, RunawayWarning
from rip_gym.envs.make import make_vector_env

__all__ = ["AUTO_BATCH", "EpisodeResult", "batch_size", "record", "run_batch", "run_episode"]


@dataclasses.dataclass
class EpisodeResult:
    """One recorded episode of n steps.

    Attributes
    ----------
    seed : int or None
        The reset's seed.
    dt : float
        Control period (s).
    times : (n + 1,) ndarray
        Sample times (s), 0 at the reset.
    states : (n + 1, 4) ndarray
        True (θ1, θ2, θ̇1, θ̇2) at the sample times, angles unwrapped.
    torques : (n,) ndarray
        Applied torque (N·m), held from ``times[k]`` to ``times[k + 1]``.
    rewards : (n,) ndarray
    compute_times : (n,) ndarray
        Wall time (s) of each ``predict``.
    modes : tuple of str, or None
        The policy's ``mode`` after each ``predict``, if it has one.
    estimates : (n, 4) ndarray or None
        The state the policy acted on at each sample, for a policy fed an estimator
        ([`EstimatedPolicy`][rip_gym.policies.estimated.EstimatedPolicy], its ``estimates``);
        ``estimates[k]`` estimates ``states[k]``.
    restarts : int or None
        For a policy fed an estimator: the samples at which the estimator started again from
        its reading, its estimate no longer finite (the policy's ``restarted``).
    terminated : bool
        Whether the episode ended by termination rather than truncation.
    runaway : bool
        Whether its last step ran away (``info["runaway"]``): the env's guard ended it.
    """

    seed: int | None
    dt: float
    times: np.ndarray
    states: np.ndarray
    torques: np.ndarray
    rewards: np.ndarray
    compute_times: np.ndarray
    modes: tuple[str, ...] | None
    terminated: bool
    runaway: bool = False
    estimates: np.ndarray | None = None
    restarts: int | None = None


def run_episode(
    env: gym.Env, policy: Any, seed: int | None = None, options: Mapping[str, Any] | None = None
) -> EpisodeResult:
    """Run `policy` on `env` for one episode, until it terminates or is truncated.

    A step that runs away does not warn ([`RunawayWarning`][rip_gym.envs.common.RunawayWarning]):
    the result's ``runaway`` says so.

    Parameters
    ----------
    env : gym.Env
        A rip-gym env with a time limit (``gym.make`` adds one).
    policy : object
        Anything with stable-baselines3's ``predict(observation, state,
        episode_start, deterministic)``; ``episode_start`` is true on the first step,
        which resets a [`Policy`][rip_gym.policies.base.Policy].
    seed : int or None
        Seed of ``env.reset``.
    options : mapping or None
        Options of ``env.reset`` (e.g. ``{"state": (θ1, θ2, θ̇1, θ̇2)}``).
    """
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RunawayWarning)
        return _run_episode(env, policy, seed, options)


def _run_episode(
    env: gym.Env, policy: Any, seed: int | None, options: Mapping[str, Any] | None
) -> EpisodeResult:
    obs, info = env.reset(seed=seed, options=None if options is None else dict(options))
    states, torques, rewards, compute, modes, estimates = [info["state"]], [], [], [], [], []
    has_mode, has_estimates = hasattr(policy, "mode"), hasattr(policy, "estimates")
    memory, start, terminated, truncated, restarts = None, True, False, False, 0
    while not (terminated or truncated):
        t0 = time.perf_counter()
        action, memory = policy.predict(
            obs, state=memory, episode_start=np.array([start]), deterministic=True
        )
        compute.append(time.perf_counter() - t0)
        if has_mode:
            modes.append(policy.mode)
        if has_estimates:
            estimates.append(policy.estimates[0].copy())
            restarts += bool(policy.restarted[0])
        obs, reward, terminated, truncated, info = env.step(action)
        states.append(info["state"])
        torques.append(info["torque"])
        rewards.append(reward)
        start = False
    dt = env.unwrapped.dt
    return EpisodeResult(
        seed=seed,
        dt=dt,
        times=np.arange(len(states)) * dt,
        states=np.array(states),
        torques=np.array(torques, dtype=float),
        rewards=np.array(rewards, dtype=float),
        compute_times=np.array(compute),
        modes=tuple(modes) if has_mode else None,
        terminated=bool(terminated),
        runaway=bool(info.get(RUNAWAY_INFO, False)),
        estimates=np.array(estimates) if has_estimates else None,
        restarts=restarts if has_estimates else None,
    )


#: Envs of a batch when the size is left to [`batch_size`][rip_gym.evaluation.episodes.batch_size]: past a few hundred the
#: vector env's step is as cheap per env as it gets, and memory stays small.
AUTO_BATCH = 1000


def batch_size(policy: Any, episodes: int, batch: int | None) -> int:
    """The episodes per batch: `batch` (1: one at a time), or automatic (None): all the
    episodes, up to `AUTO_BATCH`, for a batched policy; 1 for another.

    Raises
    ------
    ValueError
        For a batch below 1, or above 1 for a policy that is not batched.
    """
    batched = bool(getattr(policy, "batched", False))
    if batch is None:
        return min(episodes, AUTO_BATCH) if batched else 1
    if isinstance(batch, bool) or not isinstance(batch, int) or batch < 1:
        raise ValueError(f"batch must be a positive integer or None (automatic), got {batch!r}")
    if batch > 1 and not batched:
        raise ValueError(f"{type(policy).__name__} does not take a batch of observations; allowed: batch=1")
    return batch


def run_batch(env_kwargs: Mapping[str, Any], policy: Any, seeds: Sequence[int]) -> list[EpisodeResult]:
    """Run one episode per seed at once, on a vector env of ``len(seeds)`` rigs.

    Parameters
    ----------
    env_kwargs : mapping
        Keywords of [`rip_gym.envs.make.make_env`][] (``max_episode_steps`` included).
    policy : object
        A batched policy (``policy.batched``), built for an env of these keywords.
    seeds : sequence of int
        The episodes' reset seeds; sub-env i is reset with ``seeds[i]``.

    Returns
    -------
    list of EpisodeResult
        One per seed, in order, as [`run_episode`][rip_gym.evaluation.episodes.run_episode]
        records them.
    """
    n = len(seeds)
    env = make_vector_env(n, **env_kwargs)
    try:
        return _record(env, policy, [int(s) for s in seeds])
    finally:
        env.close()


def _record(env: Any, policy: Any, seeds: list[int]) -> list[EpisodeResult]:
    n = len(seeds)
    obs, info = env.reset(seed=seeds)
    states, torques, rewards, compute, modes = [info["state"].copy()], [], [], [], []
    estimates, restarted = [], []
    has_modes, has_estimates = hasattr(policy, "modes"), hasattr(policy, "estimates")
    ended, length, terminated, ran = np.zeros(n, bool), np.zeros(n, int), np.zeros(n, bool), np.zeros(n, bool)
    start = np.ones(n, bool)
    while not ended.all():
        t0 = time.perf_counter()
        action, _ = policy.predict(obs, state=None, episode_start=start, deterministic=True)
        compute.append((time.perf_counter() - t0) / n)
        if has_modes:
            modes.append(np.asarray(policy.modes).copy())
        if has_estimates:
            estimates.append(policy.estimates.copy())
            restarted.append(policy.restarted.copy())
        obs, reward, term, trunc, info = env.step(action)
        states.append(info["state"].copy())
        torques.append(info["torque"].copy())
        rewards.append(np.asarray(reward, dtype=float))
        newly = (term | trunc) & ~ended
        length[newly], terminated[newly] = len(torques), term[newly]
        if RUNAWAY_INFO in info:  # only when a sub-env ran away
            ran |= info[RUNAWAY_INFO] & newly
        ended |= newly
        start = np.zeros(n, bool)  # the ended ones' next episodes are not recorded
    return [
        _episode(
            env.dt,
            seeds[i],
            length[i],
            terminated[i],
            ran[i],
            i,
            states,
            torques,
            rewards,
            compute,
            modes if has_modes else None,
            (estimates, restarted) if has_estimates else None,
        )
        for i in range(n)
    ]


def _episode(dt: float, seed: int, steps: int, terminated: bool, runaway: bool, i: int, states: list,
             torques: list, rewards: list, compute: list, modes: list | None,
             estimated: tuple[list, list] | None) -> EpisodeResult:  # fmt: skip
    estimates, restarted = estimated or (None, None)
    return EpisodeResult(
        seed=seed,
        dt=dt,
        times=np.arange(steps + 1) * dt,
        states=np.array([s[i] for s in states[: steps + 1]]),
        torques=np.array([u[i] for u in torques[:steps]], dtype=float),
        rewards=np.array([r[i] for r in rewards[:steps]], dtype=float),
        compute_times=np.array(compute[:steps]),
        modes=None if modes is None else tuple(str(m[i]) for m in modes[:steps]),
        terminated=bool(terminated),
        runaway=bool(runaway),
        estimates=None if estimates is None else np.array([e[i] for e in estimates[:steps]]),
        restarts=None if restarted is None else int(sum(r[i] for r in restarted[:steps])),
    )


def record(
    env: gym.Env, env_kwargs: Mapping[str, Any], policy: Any, seeds: Sequence[int], batch: int | None = None
) -> Iterator[list[EpisodeResult]]:
    """The episodes of `seeds`, in order, in groups as they are run.

    Parameters
    ----------
    env : gym.Env
        The env of one-at-a-time episodes, made from `env_kwargs`.
    env_kwargs : mapping
        Its keywords, for the vector env of a batch.
    policy : object
        Anything with SB3's ``predict``.
    seeds : sequence of int
        Reset seeds, one episode each.
    batch : int or None
        Episodes per batch ([`batch_size`][rip_gym.evaluation.episodes.batch_size]; 1: one at a time, None: automatic).

    Yields
    ------
    list of EpisodeResult
        The next episodes: one, or a batch of them.
    """
    size = batch_size(policy, len(seeds), batch)
    for k in range(0, len(seeds), size):
        group = seeds[k : k + size]
        yield [run_episode(env, policy, group[0])] if size == 1 else run_batch(env_kwargs, policy, group)
