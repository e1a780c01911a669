"""The ``rip-gym`` command line."""

from __future__ import annotations

import argparse
import ast
import pathlib
import sys
import time
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np

import rip_gym

__all__ = ["main", "parse_env_overrides", "make_env"]

SIMPLE_POLICIES = ("zero", "constant", "random")


def _value(text: str) -> Any:
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError):
        return text


def parse_env_overrides(items: Sequence[str]) -> dict[str, Any]:
    """Env keyword arguments from ``KEY=VALUE`` strings.

    Values are Python literals (``512``, ``None``, ``(1024, 512)``) or else strings;
    ``params.NAME=VALUE`` overrides one plant parameter (``params.m2=0.05``).

    Raises
    ------
    ValueError
        For an item without ``=``.
    """
    kwargs: dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key:
            raise ValueError(f"--env takes KEY=VALUE (e.g. dt=0.004 or params.m2=0.05), got {item!r}")
        if key.startswith("params."):
            params = kwargs.setdefault("params", {})
            if not isinstance(params, dict):
                raise ValueError("give either params=PRESET or params.NAME=VALUE overrides, not both")
            params[key.removeprefix("params.")] = _value(text)
        else:
            kwargs[key] = _value(text)
    return kwargs


def make_env(overrides: Sequence[str] = (), **kwargs: Any) -> gym.Env:
    """``gym.make`` the rip-gym env with ``KEY=VALUE`` overrides on top of `kwargs`."""
    kwargs.update(parse_env_overrides(overrides))
    try:
        return gym.make(rip_gym.ENV_ID, **kwargs)
    except TypeError as err:
        # An unknown keyword: say which ones exist rather than a bare signature error.
        import inspect

        from rip_gym.env import RotaryInvertedPendulumEnv

        allowed = [p for p in inspect.signature(RotaryInvertedPendulumEnv).parameters]
        raise ValueError(f"{err}; env keywords allowed: {allowed + ['max_episode_steps']}") from None


def simulate(args: argparse.Namespace) -> int:
    """One episode with a simple policy; prints a summary, saves a plot and a GIF."""
    from rip_gym.plotting import plot_trajectory
    from rip_gym.render import save_gif

    env = make_env(args.env, render_mode=None if args.no_gif else "rgb_array")
    env.action_space.seed(args.seed)
    obs, info = env.reset(seed=args.seed)
    dt = env.unwrapped.dt
    frame_every = max(1, round(1.0 / (args.gif_fps * dt)))
    states, torques, frames = [info["state"]], [info["torque"]], []
    total, steps, start = 0.0, 0, time.perf_counter()
    while True:
        if not args.no_gif and steps % frame_every == 0:
            frames.append(env.render())
        action = _simple_action(args, env)
        obs, reward, terminated, truncated, info = env.step(action)
        states.append(info["state"])
        torques.append(info["torque"])
        total += reward
        steps += 1
        if terminated or truncated:
            break
    wall = time.perf_counter() - start
    states, torques = np.array(states), np.array(torques)
    out = pathlib.Path(args.out)
    t = np.arange(len(states)) * dt
    png = plot_trajectory(t, states, torques, out / "simulate.png", title=f"rip-gym simulate: {args.policy} torque")
    print(f"episode: {steps} steps of {dt * 1e3:g} ms ({steps * dt:g} s), policy {args.policy}, seed {args.seed}")
    print(f"return {total:.2f}; max |u| {np.abs(torques).max():.3f} N·m")
    print(
        f"pendulum angle: min {np.degrees(states[:, 1].min()):.1f}°, max {np.degrees(states[:, 1].max()):.1f}°; "
        f"arm travel {np.degrees(states[-1, 0] - states[0, 0]):.1f}°"
    )
    print(f"final state (θ1, θ2, θ̇1, θ̇2): {np.array2string(states[-1], precision=3)}")
    print(f"wall time {wall:.2f} s (rendering included)" if frames else f"wall time {wall * 1e3:.1f} ms")
    print(f"plot: {png}")
    if frames:
        print(f"animation: {save_gif(frames, out / 'simulate.gif', fps=1.0 / (frame_every * dt))}")
    env.close()
    return 0


def _simple_action(args: argparse.Namespace, env: gym.Env) -> np.ndarray:
    if args.policy == "zero":
        return np.zeros(1, dtype=np.float32)
    if args.policy == "constant":
        return np.array([args.torque / env.unwrapped.torque_limit], dtype=np.float32)
    return env.action_space.sample()


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="rip-gym", description=rip_gym.__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    sim = sub.add_parser("simulate", help="run one episode with a simple policy; save a plot and a GIF")
    sim.add_argument("--policy", choices=SIMPLE_POLICIES, default="random", help="input (default: random)")
    sim.add_argument("--torque", type=float, default=0.2, help="N·m for --policy constant (default 0.2)")
    sim.add_argument("--seed", type=int, default=0)
    sim.add_argument("--env", action="append", default=[], metavar="KEY=VALUE", help="env keyword, repeatable")
    sim.add_argument("--out", default="results/simulate", help="output folder (default results/simulate)")
    sim.add_argument("--gif-fps", type=float, default=25.0, help="animation frame rate (default 25)")
    sim.add_argument("--no-gif", action="store_true", help="skip the animation")
    sim.set_defaults(run=simulate)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``rip-gym``; returns the exit code (2 for bad arguments)."""
    args = _parser().parse_args(argv)
    try:
        return args.run(args)
    except ValueError as err:
        print(f"rip-gym {args.command}: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
