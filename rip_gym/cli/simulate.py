"""Layer 7: ``rip-gym simulate``, one episode of a policy with a summary, a plot and a GIF."""

from __future__ import annotations

import argparse
import math
import pathlib
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from rip_gym.cli.options import (
    add_examples,
    add_key_values,
    add_policy,
    chosen_policy,
    integer,
    output_folder,
    policies_help,
    real,
)
from rip_gym.envs.make import make_env, parse_overrides
from rip_gym.evaluation import evaluate as evaluation
from rip_gym.evaluation.episodes import EpisodeResult, run_episode
from rip_gym.policies.base import Policy
from rip_gym.policies.registry import make_policy

__all__ = ["SIMPLE_POLICIES", "configure", "simulate"]

SIMPLE_POLICIES = ("constant", "random")


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the options of ``rip-gym simulate`` to `parser` and set [`simulate`][rip_gym.cli.simulate.simulate] as its ``run``."""
    simple = ", ".join(SIMPLE_POLICIES)
    add_policy(parser, f"{simple} torque, or a registered policy: {policies_help()}", default="nmpc")
    parser.add_argument(
        "--torque", type=real(-math.inf), default=0.2, help="N·m for the policy constant (default 0.2)"
    )
    parser.add_argument("--seed", type=integer(0), default=0, help="seed of the episode (default 0)")
    add_key_values(parser, "--env", "env keyword, repeatable")
    add_key_values(parser, "--policy-arg", "keyword of a registered policy, repeatable (release=0.4, ...)")
    parser.add_argument(
        "--out",
        type=output_folder,
        default="results/simulate",
        help="output folder (default results/simulate)",
    )
    parser.add_argument("--gif-fps", type=real(0.0), default=25.0, help="animation frame rate (default 25)")
    parser.add_argument("--no-gif", action="store_true", help="skip the animation")
    add_examples(
        parser,
        "rip-gym simulate energy --seed 3",
        "rip-gym simulate constant --torque 0.45 --env encoder_counts=None --no-gif",
    )
    parser.set_defaults(run=simulate)


def simulate(args: argparse.Namespace) -> int:
    """One episode of a policy; prints a summary, saves a plot and a GIF; returns the exit code."""
    from rip_gym.plotting import plot_trajectory

    args.policy = chosen_policy(args)
    policy_kwargs = parse_overrides(args.policy_arg, "--policy-arg", "release=0.4")
    if policy_kwargs and args.policy in SIMPLE_POLICIES:
        raise ValueError(f"--policy-arg is for a registered policy; {args.policy} takes --torque or nothing")
    env = make_env(args.env)
    try:
        result = run_episode(env, _simulation_policy(args, env, policy_kwargs), seed=args.seed)
        out = pathlib.Path(args.out)
        title = f"rip-gym simulate: {args.policy}" + (f" {args.torque:g} N·m" if args.policy == "constant" else "")
        torques = np.append(result.torques, result.torques[-1])
        _print_summary(args, result)
        print(f"plot: {plot_trajectory(result.times, result.states, torques, out / 'simulate.png', title=title)}")
        if not args.no_gif:
            print(f"animation: {_save_animation(env, result, out / 'simulate.gif', args.gif_fps)}")
    finally:
        env.close()
    return 0


def _print_summary(args: argparse.Namespace, result: EpisodeResult) -> None:
    metrics = evaluation.episode_metrics(result)
    states, n, dt = np.degrees(result.states[:, :2]), len(result.torques), result.dt
    up = metrics["swing_up_time"]
    print(f"episode: {n} steps of {dt * 1e3:g} ms ({n * dt:g} s), policy {args.policy}, seed {args.seed}")
    print(f"swung up and held: {f'yes, from {up:.2f} s' if up is not None else 'no'}; return {metrics['return']:.1f}")
    print(f"max |u| {metrics['max_abs_torque']:.3f} N·m, ∫u² dt {metrics['control_effort']:.4f} N²·m²·s")
    print(
        f"pendulum angle: min {states[:, 1].min():.1f}°, max {states[:, 1].max():.1f}°; "
        f"arm angle: min {states[:, 0].min():.1f}°, max {states[:, 0].max():.1f}°"
    )
    print(f"final state (θ1, θ2, θ̇1, θ̇2): {np.array2string(result.states[-1], precision=3)}")
    print(f"compute per step: median {metrics['compute_median_us']:.1f} µs, p99 {metrics['compute_p99_us']:.1f} µs")


def _save_animation(env: gym.Env, result: EpisodeResult, path: pathlib.Path, fps: float) -> pathlib.Path:
    """The GIF of the episode at about `fps`; only the frames it shows are drawn."""
    from rip_gym.envs.render import Renderer, save_gif

    every = max(1, round(1.0 / (fps * result.dt)))
    p = env.unwrapped.params
    renderer = Renderer(p.l1, p.l2, env.unwrapped.torque_limit)
    return save_gif(_Frames(renderer, result, every), path, fps=1.0 / (every * result.dt))


class _Frames(Sequence[np.ndarray]):
    """Every `every`-th step of an episode as frames, drawn when asked for (not all held at once)."""

    def __init__(self, renderer: Any, result: EpisodeResult, every: int) -> None:
        self.renderer, self.result, self.steps = renderer, result, range(0, len(result.torques), every)

    def __len__(self) -> int:
        return len(self.steps)

    def __getitem__(self, i: int) -> np.ndarray:  # type: ignore[override]
        k, r = self.steps[i], self.result
        return self.renderer.frame(r.states[k, 0], r.states[k, 1], r.torques[k], time=r.times[k])


class _ConstantPolicy(Policy):
    """A constant torque (N·m)."""

    def __init__(self, env: gym.Env, torque: float) -> None:
        super().__init__(env)
        self.torque = torque

    def act(self, state: np.ndarray) -> float:
        return self.torque


class _RandomPolicy:
    """Uniform random actions from the env's action space, seeded with the episode."""

    def __init__(self, env: gym.Env, seed: int) -> None:
        self.space = env.action_space
        self.space.seed(seed)

    def predict(
        self, observation: Any, state: Any = None, episode_start: Any = None, deterministic: bool = True
    ):
        return self.space.sample(), state


def _simulation_policy(args: argparse.Namespace, env: gym.Env, kwargs: dict[str, Any]) -> Any:
    if args.policy == "constant":
        return _ConstantPolicy(env, args.torque)
    if args.policy == "random":
        return _RandomPolicy(env, args.seed)
    return make_policy(args.policy, env, **kwargs)
