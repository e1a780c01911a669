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
    existing_file,
    integer,
    output_folder,
    real,
    seed_list,
    seeds,
)
from rip_gym.envs.make import SIGMAS, parse_env_overrides, parse_randomize, randomize_from, with_randomize
from rip_gym.policies.trained import ALGORITHMS
from rip_gym.rig.protocol import RigError
from rip_gym.training.hyperparameters import (
    hyperparameter_file,
    hyperparameters,
    hyperparameters_help,
    parse_hyperparameters,
)
from rip_gym.training.rig import RigTuneConfig, fine_tune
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
        "default hyperparameters (override with --hp KEY=VALUE; the file ALGO.yml that --hp-file prints says "
        "why, in rl_zoo3's format: python -m rl_zoo3.train --conf-file trains with it too):\n"
        + hyperparameters_help()
        + "\n\naction_noise is the std of Gaussian noise on the normalized torque. Output: config.json, "
        "learning_curve.csv/.png, checkpoint/, model.zip, best_model.zip (the best evaluation's), final_eval.json. With --resume the saved run's "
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
    tr.add_argument(
        "--hp-file", action="store_true",
        help="print the path of ALGO's default hyperparameters, a YAML file in rl_zoo3's format, and exit",
    )  # fmt: skip
    add_key_values(tr, "--env", "env keyword, repeatable, for training and evaluation")
    tr.add_argument(
        "--randomize", nargs="+", default=[], metavar="KEY=LOW-HIGH",
        help="env keywords drawn per episode from the env's generator, uniformly in [LOW, HIGH]: action_delay, "
        "torque_lag (s), params.NAME (a scale of the parameter: params.m2=0.8-1.2); the env's randomize keyword, "
        "recorded in config.json",
    )  # fmt: skip
    tr.add_argument(
        "--randomize-from", type=existing_file, metavar="ID.json",
        help="train around an identification (rip-gym identify --params-out): --env params=ID.json, and each "
        "parameter, the delay and the lag drawn within --sigmas standard errors of it; --randomize replaces a key",
    )  # fmt: skip
    tr.add_argument("--sigmas", type=real(0.0), default=SIGMAS,
                    help=f"standard errors either side for --randomize-from (default {SIGMAS:g})")  # fmt: skip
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
    _configure_rig(tr)
    add_examples(
        tr,
        "rip-gym train sac --env history.commands=10 --randomize action_delay=0-0.03 torque_lag=0-0.04",
        "rip-gym train sac --device socket://127.0.0.1:5555 --init sac-robust --minutes 10 --out results/rig-sac",
    )
    tr.set_defaults(run=train)


def _configure_rig(tr: argparse.ArgumentParser) -> None:
    rig = tr.add_argument_group(
        "fine-tuning on a rig (--device; rip_gym/training/rig.py)",
        "SAC or TD3 from --init, in real time on the rig: safe resets, gradient steps between episodes, "
        "a checkpoint after each; Ctrl-C sends torque 0 and keeps it (--resume goes on). Output: config.json, "
        "episodes.csv/.png, checkpoint/, model.zip.",
    )  # fmt: skip
    rig.add_argument("--device", metavar="URL", help="the rig: socket://HOST:PORT, serial:///dev/ttyACM0?baud=921600")
    rig.add_argument("--init", metavar="MODEL", help="the model to start from: a .zip, or a shipped model's name")
    rig.add_argument("--minutes", type=real(0.0), help="rig time to spend (resets and episodes), in all")
    rig.add_argument("--episode-seconds", type=real(0.0), default=5.0, help="an episode's length (default 5)")
    rig.add_argument("--init-buffer", type=existing_file, metavar="PKL",
                     help="seed the replay buffer with a simulated training's (checkpoint/replay_buffer_N.pkl)")
    rig.add_argument("--deterministic-every", type=integer(0), default=5, metavar="N",
                     help="every N-th episode runs the deterministic policy, to measure it (default 5; 0 none)")
    add_key_values(rig, "--rig-arg", "RigEnv keyword, repeatable (arm_limit=3.0, ...)")


def train(args: argparse.Namespace) -> int:
    """Train a stable-baselines3 baseline on the native vector env ([`rip_gym.training.train`][]),
    or one run per seed of ``--seeds`` ([`rip_gym.training.sweep`][]), or fine-tune one on a
    rig with ``--device`` ([`rip_gym.training.rig`][]); with ``--hp-file``, print the path of the
    algorithm's hyperparameter file; returns the exit code."""
    if args.hp_file:
        print(hyperparameter_file(args.algo))
        return 0
    if args.device is not None or args.init is not None or args.minutes is not None:
        return _fine_tune(args)
    config = TrainConfig(
        algo=args.algo,
        total_steps=args.steps,
        num_envs=args.num_envs,
        seed=0 if args.seed is None else args.seed,
        hp=parse_hyperparameters(args.hp),
        env=_env_of(args),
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


def _env_of(args: argparse.Namespace) -> dict:
    """The env keywords of ``--env``, ``--randomize`` and ``--randomize-from``."""
    env, given = parse_env_overrides(args.env), parse_randomize(args.randomize)
    if args.randomize_from is None:
        if args.sigmas != SIGMAS:
            raise ValueError("--sigmas spans the standard errors of --randomize-from ID.json: give both")
        return with_randomize(env, given)
    source = str(args.randomize_from)
    if env.get("params", source) != source:
        raise ValueError(f"--randomize-from {source} trains on its params, --env gives params={env['params']!r}: "
                         "give one")  # fmt: skip
    ranges = randomize_from(source, args.sigmas)
    return with_randomize({**env, "params": source}, {**ranges, **given})


def _check_budget(config: TrainConfig) -> None:
    """Raise ValueError if the budget ends before the first update of an off-policy algorithm."""
    starts = hyperparameters(config.algo, config.hp).get("learning_starts")
    if starts is not None and config.total_steps <= starts:
        raise ValueError(
            f"--steps {config.total_steps} trains nothing: {config.algo} updates only after "
            f"learning_starts={starts} env steps of random actions, which seed its replay buffer "
            f"({hyperparameter_file(config.algo)}); allowed: --steps above {starts}, or a smaller "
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


#: Options of a simulated training that a fine-tune on a rig does not take, with their defaults.
_SIMULATED_ONLY = {"--steps": None, "--num-envs": None, "--hp": [], "--env": [], "--randomize": [], "--seeds": None,
                   "--randomize-from": None}


def _fine_tune(args: argparse.Namespace) -> int:
    from rip_gym.cli.run import rig_arguments, steps_of

    missing = [o for o, v in (("--device", args.device), ("--init", args.init), ("--minutes", args.minutes)) if v is None]
    if missing and not (args.resume and args.device is not None and args.minutes is not None):
        raise ValueError(f"a fine-tune on a rig needs --device URL, --init MODEL and --minutes M; missing {missing}")
    given = [o for o, default in _SIMULATED_ONLY.items() if getattr(args, o[2:].replace("-", "_")) != default]
    if given:
        raise ValueError(f"{', '.join(given)}: for a simulated training, not a fine-tune on a rig (--device)")
    rig = rig_arguments(args.rig_arg)
    config = RigTuneConfig(
        algo=args.algo, init=args.init or "", device=args.device, minutes=args.minutes,
        episode_steps=steps_of(args.episode_seconds, rig.get("dt", 0.005)), rig=rig,
        init_buffer=None if args.init_buffer is None else str(args.init_buffer),
        deterministic_every=args.deterministic_every, seed=0 if args.seed is None else args.seed,
        progress=not args.no_progress,
    )  # fmt: skip
    out = args.out or f"results/train/{args.algo}-rig"
    try:
        summary = fine_tune(config, out, resume=args.resume)
    except KeyboardInterrupt:
        print(f"rip-gym train: interrupted, torque 0 sent; checkpoint in {out}/checkpoint (see --resume)",
              file=sys.stderr)  # fmt: skip
        return 130
    except RigError as err:
        raise RigError(f"{err} (checkpoint in {out}/checkpoint: --resume goes on)") from None
    held = f"; deterministic episodes held {summary['held']}" if summary["held"] else ""
    print(
        f"{args.algo} fine-tuned on the rig: {summary['episodes']} episodes, {summary['steps']} steps, rig time "
        f"{summary['rig_time_s']:.1f} s ({summary['reset_time_s']:.1f} s of it in resets), wall time "
        f"{summary['wall_time_s']:.1f} s{held}"
    )
    print(f"model: {summary['model']}\nepisodes: {out}/episodes.csv, {out}/episodes.png")
    return 0
