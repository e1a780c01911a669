"""Layer 6: training the stable-baselines3 baselines (``rip-gym train``), checkpointed and resumable.

Training runs on the native vector env ([`rip_gym.envs.sb3.SB3VecEnv`][]), seeded, and
writes into one output folder:

    config.json           what was trained: algorithm, hyperparameters, env settings, seed
    learning_curve.csv    steps, wall time, returns and success rate of each evaluation
    learning_curve.png    the same, plotted at the end
    checkpoint/           state.json, and the model_STEPS.zip and replay_buffer_STEPS.pkl (SAC, TD3) it names
    model.zip             the final model
    best_model.zip        the model of the best evaluation so far (success rate, then mean return)
    final_eval.json       metrics of the final evaluation (``rip_gym.evaluation.evaluate``)

Every ``eval_every`` steps the deterministic policy runs ``eval_episodes`` episodes of
the single env with seeds ``eval_seed + j`` (default 10 000 on, held apart: the training
envs' generators are seeded with ``seed + i``, 0-3 by default, and on a resume from a
32-bit seed drawn from (seed, steps)) and
the success rate is that of [`rip_gym.evaluation.evaluate.evaluate`][] (swung up and held to
the end). Every ``checkpoint_every`` steps, at the end and on Ctrl-C (or SIGTERM) the
checkpoint is written; ``resume=True`` continues from it up to the new total.

stable-baselines3 and torch are imported only by the functions that need them, so
``rip-gym --help`` and the registry stay light.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import pathlib
import time
from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np

from rip_gym.files import atomic_open
from rip_gym.policies.trained import SB3Policy, algorithm_class, check_algorithm
from rip_gym.signals import sigterm_as_interrupt
from rip_gym.training.curves import plot_learning_curve, read_learning_curve, write_learning_curve
from rip_gym.training.hyperparameters import NUM_ENVS, TOTAL_STEPS, hyperparameters, sb3_kwargs

__all__ = ["EVAL_SEED", "Paths", "TrainConfig", "check_fresh", "resume_seed", "save_checkpoint", "train", "write_json"]

#: First seed of the evaluation episodes, far from the training envs' seeds.
EVAL_SEED = 10_000
_OFF_POLICY = frozenset({"sac", "td3"})


@dataclasses.dataclass
class TrainConfig:
    """What to train and how to watch it.

    Attributes
    ----------
    algo : {"ppo", "sac", "td3"}
    total_steps : int or None
        Env steps to train to, in all (a resumed run continues up to it); None:
        `TOTAL_STEPS`.
    num_envs : int or None
        Envs of the vector env; None: `NUM_ENVS`.
    seed : int
        Seed of the model and of the training envs (env i: ``seed + i``).
    hp : mapping
        Hyperparameter overrides of `HYPERPARAMETERS` (``--hp``).
    env : mapping
        Env keywords (``--env``), for training and evaluation alike.
    eval_every : int
        Env steps between evaluations (and at 0 and the end).
    eval_episodes, final_episodes : int
        Episodes of each periodic evaluation and of the final one.
    eval_seed : int
        Seed of the first evaluation episode.
    checkpoint_every : int
        Env steps between checkpoints (also written at the end and on interrupt).
    threads : int
        torch threads; 1, as the machines are shared and the nets are small.
    progress : bool
        Show a tqdm progress bar.
    """

    algo: str
    total_steps: int | None = None
    num_envs: int | None = None
    seed: int = 0
    hp: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    env: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    eval_every: int = 10_000
    eval_episodes: int = 10
    final_episodes: int = 20
    eval_seed: int = EVAL_SEED
    checkpoint_every: int = 50_000
    threads: int = 1
    progress: bool = True

    def __post_init__(self) -> None:
        check_algorithm(self.algo)
        self.total_steps = TOTAL_STEPS[self.algo] if self.total_steps is None else self.total_steps
        self.num_envs = NUM_ENVS[self.algo] if self.num_envs is None else self.num_envs
        for name in (
            "total_steps",
            "num_envs",
            "eval_every",
            "eval_episodes",
            "final_episodes",
            "checkpoint_every",
            "threads",
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        self.hp, self.env = dict(self.hp), dict(self.env)

    def identity(self) -> dict[str, Any]:
        """What a resumed run must share with the run it continues."""
        return {
            "algo": self.algo,
            "num_envs": self.num_envs,
            "seed": self.seed,
            "hp": self.hp,
            "env": self.env,
        }


class Paths:
    """The files of an output folder."""

    def __init__(self, out: str | os.PathLike[str]) -> None:
        self.out = pathlib.Path(out)
        self.config = self.out / "config.json"
        self.curve = self.out / "learning_curve.csv"
        self.plot = self.out / "learning_curve.png"
        self.model = self.out / "model.zip"
        self.best = self.out / "best_model.zip"
        self.final = self.out / "final_eval.json"
        self.checkpoint = self.out / "checkpoint"
        self.ckpt_state = self.checkpoint / "state.json"


def write_json(path: pathlib.Path, data: Any) -> None:
    """Write `data` to `path` as indented JSON, atomically."""
    with atomic_open(path) as f:
        f.write((json.dumps(data, indent=2) + "\n").encode("utf-8"))


def _evaluate_model(model: Any, config: TrainConfig, episodes: int) -> dict[str, Any]:
    from rip_gym.evaluation.evaluate import evaluate

    def policy(env: gym.Env) -> SB3Policy:
        return SB3Policy(model, env)

    policy.__name__ = config.algo
    return evaluate(policy, config.env, episodes=episodes, seed=config.eval_seed, progress=False)


def _mean_train_return(model: Any) -> float:
    buffer = model.ep_info_buffer
    return float(np.mean([e["r"] for e in buffer])) if buffer else math.nan


def save_checkpoint(model: Any, off_policy: bool, paths: Paths, **state: Any) -> None:
    """Model (and the replay buffer of an `off_policy` one) under names of their step, then
    the state that names them (with `state`'s entries), then the older files go: a kill at any
    moment leaves a state whose model and buffer are of one step."""
    steps = int(model.num_timesteps)
    files = {"model": f"model_{steps}.zip"}
    if off_policy:
        files["replay_buffer"] = f"replay_buffer_{steps}.pkl"
        with atomic_open(paths.checkpoint / files["replay_buffer"]) as f:
            model.save_replay_buffer(f)
    with atomic_open(paths.checkpoint / files["model"]) as f:
        model.save(f)
    write_json(paths.ckpt_state, {"steps": steps, **state, **files})
    for old in [*paths.checkpoint.glob("model_*.zip"), *paths.checkpoint.glob("replay_buffer_*.pkl")]:
        if old.name not in files.values():
            old.unlink(missing_ok=True)


def _next(steps: int, every: int) -> int:
    """The first multiple of `every` after `steps`."""
    return (steps // every + 1) * every


def _make_callback(
    config: TrainConfig, paths: Paths, rows: list[dict[str, float]], wall_before: float
) -> Any:
    """The training's callback; a factory, so that SB3 is imported only here."""
    from stable_baselines3.common.callbacks import BaseCallback
    from tqdm import tqdm

    class Watch(BaseCallback):
        """Progress bar, periodic evaluation with the learning curve, checkpoints."""

        def __init__(self) -> None:
            super().__init__()
            self.config, self.rows, self.start = config, rows, time.perf_counter()
            self.bar: Any = None
            self.best = max((_score(r) for r in rows), default=None)

        def wall_time(self) -> float:
            return wall_before + time.perf_counter() - self.start

        def _on_training_start(self) -> None:
            steps, c = self.model.num_timesteps, self.config
            self.next_eval, self.next_checkpoint = (
                _next(steps, c.eval_every),
                _next(steps, c.checkpoint_every),
            )
            self.bar = tqdm(
                total=c.total_steps,
                initial=steps,
                desc=f"train {c.algo}",
                unit="step",
                disable=not c.progress,
                mininterval=1.0 if os.isatty(2) else 30.0,
                dynamic_ncols=True,
            )
            if not self.rows:
                self.evaluate()

        def _on_step(self) -> bool:
            steps = self.model.num_timesteps
            self.bar.update(steps - self.bar.n)
            if steps >= self.next_eval:
                self.next_eval = _next(steps, self.config.eval_every)
                self.evaluate()
            return True

        def _on_rollout_end(self) -> None:
            # Not in _on_step: SB3 stores a step's transitions after the step's callback,
            # and a checkpoint's buffer must hold all the model's steps.
            steps = self.model.num_timesteps
            if steps >= self.next_checkpoint:
                self.next_checkpoint = _next(steps, self.config.checkpoint_every)
                self.checkpoint()

        def evaluate(self) -> None:
            agg = _evaluate_model(self.model, self.config, self.config.eval_episodes)["aggregate"]
            t_up = agg["swing_up_time_mean"]
            self.rows.append(
                {
                    "steps": float(self.model.num_timesteps),
                    "wall_time_s": self.wall_time(),
                    "eval_episodes": float(agg["episodes"]),
                    "return_mean": agg["return_mean"],
                    "return_std": agg["return_std"],
                    "success_rate": agg["swung_up_rate"],
                    "swing_up_time_mean": math.nan if t_up is None else t_up,
                    "train_return_mean": _mean_train_return(self.model),
                }
            )
            write_learning_curve(paths.curve, self.rows)
            # SAC's success comes and goes as it learns: the best evaluation's model is kept
            if self.best is None or _score(self.rows[-1]) > self.best:
                self.best = _score(self.rows[-1])
                with atomic_open(paths.best) as f:
                    self.model.save(f)
            self.bar.set_postfix(success=f"{agg['swung_up_rate']:.0%}", ret=f"{agg['return_mean']:.0f}")

        def checkpoint(self) -> None:
            save_checkpoint(self.model, self.config.algo in _OFF_POLICY, paths, wall_time_s=self.wall_time())

        def close(self) -> None:
            # Not at the training's end: the final evaluation still updates the bar.
            if self.bar is not None:
                self.bar.close()

    return Watch()


def _score(row: Mapping[str, float]) -> tuple[float, float]:
    """An evaluation's rank: its success rate, then its mean return."""
    return row["success_rate"], row["return_mean"]


def _build(config: TrainConfig, paths: Paths, resume: bool) -> tuple[Any, list[dict[str, float]], float]:
    """(model, learning-curve rows so far, wall time so far) for a new or resumed run."""
    from stable_baselines3.common.vec_env import VecMonitor

    from rip_gym.envs.sb3 import SB3VecEnv

    cls = algorithm_class(config.algo)
    venv = VecMonitor(SB3VecEnv(config.num_envs, **config.env))
    if not resume:
        try:
            model = cls(
                "MlpPolicy",
                venv,
                seed=config.seed,
                device="cpu",
                **sb3_kwargs(hyperparameters(config.algo, config.hp)),
            )
        except (AssertionError, TypeError) as err:  # SB3's own checks of a value
            raise ValueError(f"stable-baselines3 refused the hyperparameters {config.hp}: {err}") from None
        return model, [], 0.0
    state = json.loads(paths.ckpt_state.read_text())
    model = cls.load(paths.checkpoint / state["model"], env=venv, device="cpu")
    if config.algo in _OFF_POLICY:
        model.load_replay_buffer(paths.checkpoint / state["replay_buffer"])
    # A fresh stream, not the start's again.
    model.set_random_seed(resume_seed(config.seed, model.num_timesteps))
    rows = (
        [r for r in read_learning_curve(paths.curve) if r["steps"] <= model.num_timesteps]
        if paths.curve.exists()
        else []
    )
    return model, rows, float(state["wall_time_s"])


def resume_seed(seed: int, steps: int) -> int:
    """A 32-bit seed drawn from (seed, steps): distinct per resume point, and far from
    small seeds such as the evaluation's (``seed + steps`` hits 10 000 at 10 000 steps)."""
    return int(np.random.SeedSequence([seed, steps]).generate_state(1)[0])


def _resolve_resume(config: TrainConfig, paths: Paths) -> TrainConfig:
    """The run to continue: the saved config with this call's watch settings and budget."""
    if not paths.ckpt_state.exists():
        raise ValueError(f"nothing to resume: no checkpoint in {paths.checkpoint}")
    saved = json.loads(paths.config.read_text())
    given = {"algo": config.algo, "hp": config.hp, "env": config.env}
    for key, value in given.items():
        if (key == "algo" or value) and value != saved[key]:
            raise ValueError(
                f"--resume continues the run in {paths.out}, whose {key} is {saved[key]!r}, not {value!r}"
            )
    return dataclasses.replace(config, **saved)


def check_fresh(paths: Paths) -> None:
    """Raise ValueError if the folder of `paths` holds a run already."""
    if paths.ckpt_state.exists():
        raise ValueError(f"{paths.out} holds a run already: pass --resume to continue it, or another --out")


def train(config: TrainConfig, out: str | os.PathLike[str], resume: bool = False) -> dict[str, Any]:
    """Train (or resume) a stable-baselines3 baseline; see the module's docstring.

    Parameters
    ----------
    config : TrainConfig
        What to train; with `resume`, only its ``algo`` (checked), ``total_steps`` and
        watch settings count, the rest is the saved run's (``hp`` and ``env``, if
        given, must equal the saved ones).
    out : path-like
        Output folder.
    resume : bool
        Continue the run in `out` from its checkpoint up to ``config.total_steps``.

    Returns
    -------
    dict
        ``{"steps", "wall_time_s", "success_rate", "return_mean", "model", "curve"}``
        of the final evaluation (``config.final_episodes`` episodes).

    Raises
    ------
    ValueError
        For bad settings, a `resume` without a checkpoint (or a config that differs
        from the saved one), or a fresh run into a folder that holds one.
    KeyboardInterrupt
        On Ctrl-C or SIGTERM, after writing the checkpoint.
    """
    import torch

    paths = Paths(out)
    if resume:
        config = _resolve_resume(config, paths)
    else:
        check_fresh(paths)
        hyperparameters(config.algo, config.hp)  # check the overrides before any work
        write_json(paths.config, config.identity())
    torch.set_num_threads(config.threads)
    model, rows, wall_before = _build(config, paths, resume)
    # SB3's default logger makes an empty folder in the temp dir on every learn(); the
    # curve and the checkpoint are ours, in `out`
    from stable_baselines3.common.logger import Logger

    model.set_logger(Logger(folder=None, output_formats=[]))
    watch = _make_callback(config, paths, rows, wall_before)
    remaining = max(config.total_steps - model.num_timesteps, 0)
    try:
        with sigterm_as_interrupt():
            try:
                model.learn(remaining, callback=watch, reset_num_timesteps=False)
            except KeyboardInterrupt:
                watch.checkpoint()
                raise
        return _finish(model, config, paths, watch)
    finally:
        watch.close()


def _finish(model: Any, config: TrainConfig, paths: Paths, watch: Any) -> dict[str, Any]:
    """Checkpoint, final model, final evaluation and the plotted curve."""
    from rip_gym.evaluation.evaluate import save_json

    if not watch.rows or watch.rows[-1]["steps"] < model.num_timesteps:
        watch.evaluate()
    wall = watch.wall_time()
    watch.checkpoint()
    with atomic_open(paths.model) as f:
        model.save(f)
    report = _evaluate_model(model, config, config.final_episodes)
    save_json(
        {**report, "steps": int(model.num_timesteps), "wall_time_s": wall, "config": config.identity()},
        paths.final,
    )
    plot_learning_curve(paths.curve, paths.plot, title=f"{config.algo.upper()} on {_env_label(config.env)}")
    agg = report["aggregate"]
    return {
        "steps": int(model.num_timesteps),
        "wall_time_s": wall,
        "success_rate": agg["swung_up_rate"],
        "return_mean": agg["return_mean"],
        "model": str(paths.model),
        "curve": str(paths.curve),
    }


def _env_label(env: Mapping[str, Any]) -> str:
    return "the default env" if not env else ", ".join(f"{k}={v}" for k, v in env.items())
