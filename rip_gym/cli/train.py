"""Layer 7: ``rip-gym train``, a stable-baselines3 baseline trained on the native vector env.

stable-baselines3 and torch are imported only when the training starts, so that
``rip-gym train --help`` stays light.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys

from rip_gym.cli.options import (
    SEEDS_HELP,
    HelpFormatter,
    add_examples,
    add_jobs,
    add_key_values,
    integer,
    output_folder,
    seed_list,
    seeds,
)
from rip_gym.envs.make import parse_env_overrides, parse_randomize, with_randomize
from rip_gym.policies.trained import ALGORITHMS
from rip_gym.training.hyperparameters import hyperparameters, hyperparameters_help, parse_hyperparameters
from rip_gym.training.sweep import train_seeds
from rip_gym.training.train import TrainConfig
from rip_gym.training.train import train as run_training

__all__ = ["configure", "train"]


# (TrainConfig field, option, help) of the integer options that watch a training.
_TRAIN_WATCH = (
    ("eval_every", "--eval-every", "env steps between evaluations"),
    ("eval_episodes", "--eval-episodes", "episodes of each evaluation"),
    ("final_episodes", "--final-episodes", "episodes of the final evaluation"),
    ("eval_seed", "--eval-seed", "seed of the first evaluation episode"),
    ("checkpoint_every", "--checkpoint-every", "env steps between checkpoints"),
    ("threads", "--threads", "torch threads"),
)


def configure(tr: argparse.ArgumentParser) -> None:
    """Add the options of ``rip-gym train`` to `tr` and set [`train`][rip_gym.cli.train.train] as its ``run``."""
    tr.formatter_class = HelpFormatter
    tr.epilog = (
        "default hyperparameters (override with --hp KEY=VALUE; see rip_gym/training/hyperparameters.py for why):\n"
        + hyperparameters_help()
        + "\n\naction_noise is the std of Gaussian noise on the normalized torque. Output: config.json, "
        "learning_curve.csv/.png, checkpoint/, model.zip, final_eval.json. With --resume the saved run's "
        "hyperparameters, env settings, env count and seed are kept."
    )
    tr.add_argument("algo", help=f"algorithm: {', '.join(ALGORITHMS)}")
    tr.add_argument(
        "--steps", type=integer(1), help="total env steps to train to (default: per algorithm, below)"
    )
    tr.add_argument(
        "--num-envs", type=integer(1), help="envs of the vector env (default: per algorithm, below)"
    )
    tr.add_argument(
        "--seed", type=integer(0),
        help="seed of the model and the training envs (default 0; of --seeds N: the first)",
    )  # fmt: skip
    add_key_values(tr, "--hp", "hyperparameter, repeatable (gamma=0.995, policy_kwargs.net_arch=[64,64])")
    add_key_values(tr, "--env", "env keyword, repeatable, for training and evaluation")
    tr.add_argument(
        "--randomize", nargs="+", default=[], metavar="KEY=LOW-HIGH",
        help="env keywords drawn per episode from the env's generator, uniformly in [LOW, HIGH]: action_delay, "
        "torque_lag (s), params.NAME (a scale of the parameter: params.m2=0.8-1.2); the env's randomize keyword, "
        "recorded in config.json",
    )  # fmt: skip
    tr.add_argument("--out", type=output_folder, help="output folder (default results/train/ALGO)")
    tr.add_argument("--resume", action="store_true", help="continue the run in --out from its checkpoint")
    tr.add_argument(
        "--seeds", type=seeds, metavar="N|A-B|A,B,...",
        help=f"one run per seed into OUT/seed_S (finished seeds are kept, interrupted ones resume) and their "
        f"aggregate learning curve; the seeds: {SEEDS_HELP}",
    )  # fmt: skip
    add_jobs(tr, "seeds of --seeds")
    defaults = {f.name: f.default for f in dataclasses.fields(TrainConfig)}
    for name, option, text in _TRAIN_WATCH:
        minimum = 0 if name == "eval_seed" else 1
        tr.add_argument(
            option, type=integer(minimum), default=defaults[name], help=f"{text} (default {defaults[name]})"
        )
    tr.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_examples(
        tr,
        "rip-gym train ppo --seeds 0-4 --workers 2",
        "rip-gym train sac --env history.commands=10 --randomize action_delay=0-0.03 torque_lag=0-0.04",
    )
    tr.set_defaults(run=train)


def train(args: argparse.Namespace) -> int:
    """Train a stable-baselines3 baseline on the native vector env ([`rip_gym.training.train`][]),
    or one run per seed of ``--seeds`` ([`rip_gym.training.sweep`][]); returns the exit code."""
    config = TrainConfig(
        algo=args.algo,
        total_steps=args.steps,
        num_envs=args.num_envs,
        seed=0 if args.seed is None else args.seed,
        hp=parse_hyperparameters(args.hp),
        env=with_randomize(parse_env_overrides(args.env), parse_randomize(args.randomize)),
        progress=not args.no_progress,
        **{name: getattr(args, name) for name, _, _ in _TRAIN_WATCH},
    )
    if not args.resume:  # a resumed run keeps its saved hyperparameters
        _check_budget(config)
    out = args.out or f"results/train/{args.algo}"
    if args.seeds is not None:
        return _sweep(config, args, out)
    if args.backend != "local" or args.address:
        raise ValueError("--backend and --address are for a sweep over --seeds")
    try:
        summary = run_training(config, out, resume=args.resume)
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


def _check_budget(config: TrainConfig) -> None:
    """Raise ValueError if the budget ends before the first update of an off-policy algorithm."""
    starts = hyperparameters(config.algo, config.hp).get("learning_starts")
    if starts is not None and config.total_steps <= starts:
        raise ValueError(
            f"--steps {config.total_steps} trains nothing: {config.algo} updates only after "
            f"learning_starts={starts} env steps of random actions, which seed its replay buffer "
            f"(rip_gym/training/hyperparameters.py); allowed: --steps above {starts}, or a smaller "
            "--hp learning_starts=N"
        )


def _sweep(config: TrainConfig, args: argparse.Namespace, out: str) -> int:
    try:
        runs = train_seeds(config, seed_list(args.seeds, args.seed), out, args.workers, args.backend,
                           args.address, progress=not args.no_progress)  # fmt: skip
    except KeyboardInterrupt:
        print(f"rip-gym train: interrupted; each seed's checkpoint is in {out}/seed_S: run again to resume",
              file=sys.stderr)  # fmt: skip
        return 130
    for run in runs:
        print(f"seed {run['seed']}: {run['steps']} steps, success {run['success_rate']:.0%}, "
              f"mean return {run['return_mean']:.1f}; model {run['model']}")  # fmt: skip
    print(f"learning curves: {out}/learning_curves.png, {out}/learning_curves.csv")
    return 0
