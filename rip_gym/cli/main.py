"""The ``rip-gym`` command line."""

from __future__ import annotations

import argparse
import dataclasses
import pathlib
import sys
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np

import rip_gym
from rip_gym.envs.make import make_env, parse_env_overrides, parse_overrides
from rip_gym.evaluation import compare
from rip_gym.evaluation import evaluate as evaluation
from rip_gym.policies.base import Policy
from rip_gym.policies.registry import make_policy, policy_names

__all__ = ["main"]

SIMPLE_POLICIES = ("constant", "random")


def simulate(args: argparse.Namespace) -> int:
    """One episode of a policy; prints a summary, saves a plot and a GIF."""
    from rip_gym.envs.render import Renderer, save_gif
    from rip_gym.plotting import plot_trajectory

    env = make_env(args.env)
    policy = _simulation_policy(args, env)
    result = evaluation.run_episode(env, policy, seed=args.seed)
    metrics = evaluation.episode_metrics(result)
    states, torques, dt = result.states, result.torques, result.dt
    out = pathlib.Path(args.out)
    title = f"rip-gym simulate: {args.policy}" + (f" {args.torque:g} N·m" if args.policy == "constant" else "")
    png = plot_trajectory(result.times, states, np.append(torques, torques[-1]), out / "simulate.png", title=title)
    up = metrics["swing_up_time"]
    print(f"episode: {len(torques)} steps of {dt * 1e3:g} ms ({len(torques) * dt:g} s), policy {args.policy}, seed {args.seed}")
    print(f"swung up and held: {f'yes, from {up:.2f} s' if up is not None else 'no'}; return {metrics['return']:.1f}")
    print(f"max |u| {metrics['max_abs_torque']:.3f} N·m, ∫u² dt {metrics['control_effort']:.4f} N²·m²·s")
    print(
        f"pendulum angle: min {np.degrees(states[:, 1].min()):.1f}°, max {np.degrees(states[:, 1].max()):.1f}°; "
        f"arm travel {np.degrees(states[-1, 0] - states[0, 0]):.1f}°"
    )
    print(f"final state (θ1, θ2, θ̇1, θ̇2): {np.array2string(states[-1], precision=3)}")
    print(f"compute per step: median {metrics['compute_median_us']:.1f} µs, p99 {metrics['compute_p99_us']:.1f} µs")
    print(f"plot: {png}")
    if not args.no_gif:
        every = max(1, round(1.0 / (args.gif_fps * dt)))
        p = env.unwrapped.params
        renderer = Renderer(p.l1, p.l2, env.unwrapped.torque_limit)
        frames = [renderer.frame(x[0], x[1], u, time=t) for t, x, u in zip(result.times, states, torques)][::every]
        print(f"animation: {save_gif(frames, out / 'simulate.gif', fps=1.0 / (every * dt))}")
    env.close()
    return 0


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

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None, deterministic: bool = True):
        return self.space.sample(), state


def _simulation_policy(args: argparse.Namespace, env: gym.Env) -> Any:
    if args.policy == "constant":
        return _ConstantPolicy(env, args.torque)
    if args.policy == "random":
        return _RandomPolicy(env, args.seed)
    return make_policy(args.policy, env)


def evaluate(args: argparse.Namespace) -> int:
    """Seeded episodes of a registered policy; prints the metrics, optionally saves JSON."""
    report = evaluation.evaluate(
        args.policy,
        parse_env_overrides(args.env),
        episodes=args.episodes,
        seed=args.seed,
        policy_kwargs=parse_overrides(args.policy_arg, "--policy-arg"),
        tolerance=args.tolerance,
        min_hold=args.min_hold,
    )
    print(
        f"policy {report['policy']}, {args.episodes} episode(s) from seed {args.seed}; swung up: "
        f"|wrap(θ2 − π/2)| < {args.tolerance:g} rad to the end, held >= {args.min_hold:g} s"
    )
    print(evaluation.format_report(report))
    if args.json:
        print(f"metrics: {evaluation.save_json(report, args.json)}")
    return 0


def train(args: argparse.Namespace) -> int:
    """Train a stable-baselines3 baseline on the native vector env; see ``rip_gym.training.rl``."""
    from rip_gym.training import rl

    config = rl.TrainConfig(
        algo=args.algo,
        total_steps=args.steps,
        num_envs=args.num_envs,
        seed=args.seed,
        hp=rl.parse_hyperparameters(args.hp),
        env=parse_env_overrides(args.env),
        progress=not args.no_progress,
        **{name: getattr(args, name) for name, _, _ in _TRAIN_WATCH},
    )
    out = args.out or f"results/train/{args.algo}"
    try:
        summary = rl.train(config, out, resume=args.resume)
    except KeyboardInterrupt:
        print(f"rip-gym train: interrupted; checkpoint in {out}/checkpoint (see --resume)", file=sys.stderr)
        return 130
    print(
        f"{args.algo}: {summary['steps']} steps in {summary['wall_time_s']:.0f} s; final evaluation "
        f"({config.final_episodes} episodes from seed {config.eval_seed}): "
        f"success {summary['success_rate']:.0%}, mean return {summary['return_mean']:.1f}"
    )
    print(f"model: {summary['model']}\nlearning curve: {summary['curve']}")
    return 0


def _add_key_values(parser: argparse.ArgumentParser, option: str, text: str) -> None:
    parser.add_argument(option, action="append", default=[], metavar="KEY=VALUE", help=text)


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="rip-gym", description=rip_gym.__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    sim = sub.add_parser("simulate", help="run one episode of a policy; save a plot and a GIF")
    sim.add_argument(
        "--policy", default="nmpc", metavar="POLICY",
        help=f"{', '.join(SIMPLE_POLICIES)} torque, or a registered policy: {', '.join(policy_names())} (default nmpc)",
    )  # fmt: skip
    sim.add_argument("--torque", type=float, default=0.2, help="N·m for --policy constant (default 0.2)")
    sim.add_argument("--seed", type=int, default=0)
    _add_key_values(sim, "--env", "env keyword, repeatable")
    sim.add_argument("--out", default="results/simulate", help="output folder (default results/simulate)")
    sim.add_argument("--gif-fps", type=float, default=25.0, help="animation frame rate (default 25)")
    sim.add_argument("--no-gif", action="store_true", help="skip the animation")
    sim.set_defaults(run=simulate)
    ev = sub.add_parser("evaluate", help="run seeded episodes of a policy; print and save metrics")
    ev.add_argument("policy", help=f"registered policy: {', '.join(policy_names())}")
    ev.add_argument("--episodes", type=int, default=10, help="number of episodes (default 10)")
    ev.add_argument("--seed", type=int, default=0, help="seed of the first episode; episode j uses seed + j")
    _add_key_values(ev, "--env", "env keyword, repeatable")
    _add_key_values(ev, "--policy-arg", "policy keyword, repeatable (params.m2=0.05 sets the policy's model)")
    tol, hold = evaluation.TOLERANCE, evaluation.MIN_HOLD
    ev.add_argument("--tolerance", type=float, default=tol, help=f"upright tolerance, rad (default {tol})")
    ev.add_argument("--min-hold", type=float, default=hold, help=f"shortest hold, s (default {hold})")
    ev.add_argument("--json", metavar="FILE", help="also write the metrics as JSON (atomically)")
    ev.set_defaults(run=evaluate)
    _add_train(sub)
    from ilc.cli import configure_parser as configure_learn  # only when the command line runs

    configure_learn(sub.add_parser("learn", help="learn the ILC swing-up on the plant, a line per trial"))
    compare.configure_parser(sub.add_parser("compare", help="run policies × scenarios × seeds; table, CSV, JSON, plots"))
    return parser


# (TrainConfig field, option, help) of the integer options that watch a training.
_TRAIN_WATCH = (
    ("eval_every", "--eval-every", "env steps between evaluations"),
    ("eval_episodes", "--eval-episodes", "episodes of each evaluation"),
    ("final_episodes", "--final-episodes", "episodes of the final evaluation"),
    ("eval_seed", "--eval-seed", "seed of the first evaluation episode"),
    ("checkpoint_every", "--checkpoint-every", "env steps between checkpoints"),
    ("threads", "--threads", "torch threads"),
)


def _add_train(sub: Any) -> None:
    from rip_gym.training import rl  # light: stable-baselines3 is imported only when training

    tr = sub.add_parser(
        "train",
        help="train a stable-baselines3 baseline (sac, ppo, td3) on the native vector env",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="default hyperparameters (override with --hp KEY=VALUE; see rip_gym/training/rl.py for why):\n"
        + rl.hyperparameters_help()
        + "\n\naction_noise is the std of Gaussian noise on the normalized torque. Output: config.json, "
        "learning_curve.csv/.png, checkpoint/, model.zip, final_eval.json. With --resume the saved run's "
        "hyperparameters, env settings, env count and seed are kept.",
    )
    tr.add_argument("algo", help=f"algorithm: {', '.join(rl.ALGORITHMS)}")
    tr.add_argument("--steps", type=int, help="total env steps to train to (default: per algorithm, below)")
    tr.add_argument("--num-envs", type=int, help="envs of the vector env (default: per algorithm, below)")
    tr.add_argument("--seed", type=int, default=0, help="seed of the model and the training envs (default 0)")
    _add_key_values(tr, "--hp", "hyperparameter, repeatable (gamma=0.995, policy_kwargs.net_arch=[64,64])")
    _add_key_values(tr, "--env", "env keyword, repeatable, for training and evaluation")
    tr.add_argument("--out", help="output folder (default results/train/ALGO)")
    tr.add_argument("--resume", action="store_true", help="continue the run in --out from its checkpoint")
    defaults = {f.name: f.default for f in dataclasses.fields(rl.TrainConfig)}
    for name, option, text in _TRAIN_WATCH:
        tr.add_argument(option, type=int, default=defaults[name], help=f"{text} (default {defaults[name]})")
    tr.add_argument("--no-progress", action="store_true", help="no progress bar")
    tr.set_defaults(run=train)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``rip-gym``; returns the exit code (2 for bad arguments, 1 for a
    policy whose package is not installed)."""
    args = _parser().parse_args(argv)
    try:
        return args.run(args)
    except ValueError as err:
        print(f"rip-gym {args.command}: error: {err}", file=sys.stderr)
        return 2
    except ImportError as err:  # e.g. the rl extra not installed: not a usage error
        print(f"rip-gym {args.command}: cannot import what {args.command} needs: {err}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
