"""stable-baselines3 baselines: training (``rip-gym train``) and trained models as policies.

Training runs on the native vector env (:class:`rip_gym.envs.sb3.SB3VecEnv`), seeded, and
writes into one output folder::

    config.json           what was trained: algorithm, hyperparameters, env settings, seed
    learning_curve.csv    steps, wall time, returns and success rate of each evaluation
    learning_curve.png    the same, plotted at the end
    checkpoint/           model.zip, replay_buffer.pkl (SAC, TD3) and state.json
    model.zip             the final model
    final_eval.json       metrics of the final evaluation (``rip_gym.evaluation.evaluate``)

Every ``eval_every`` steps the deterministic policy runs ``eval_episodes`` episodes of
the single env with seeds ``eval_seed + j`` (default 10 000 on, held apart: the training
envs' generators are seeded with ``seed + i``, 0-3 by default, and on a resume from a
32-bit seed drawn from (seed, steps)) and
the success rate is that of :func:`rip_gym.evaluation.evaluate.evaluate` (swung up and held to
the end). Every ``checkpoint_every`` steps, at the end and on Ctrl-C (or SIGTERM) the
checkpoint is written; ``resume=True`` continues from it up to the new total.

stable-baselines3 and torch are imported only by the functions that need them, so
``rip-gym --help`` and the registry stay light.
"""

from __future__ import annotations

import contextlib
import copy
import csv
import dataclasses
import inspect
import io
import json
import math
import os
import pathlib
import signal
import time
import zipfile
from collections.abc import Callable, Iterator, Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from rip_gym.envs.make import literal
from rip_gym.files import atomic_open
from rip_gym.policies.base import Policy

__all__ = [
    "ALGORITHMS",
    "EVAL_SEED",
    "HYPERPARAMETERS",
    "MODELS_DIR",
    "NUM_ENVS",
    "TOTAL_STEPS",
    "SB3Policy",
    "TrainConfig",
    "algorithm_class",
    "hyperparameters",
    "hyperparameters_help",
    "load_sb3_policy",
    "parse_hyperparameters",
    "plot_learning_curve",
    "read_learning_curve",
    "shipped_model",
    "state_to_observation",
    "train",
]

ALGORITHMS = ("ppo", "sac", "td3")
#: Shipped models, ``models/<algo>.zip`` in the repository.
MODELS_DIR = pathlib.Path(__file__).resolve().parents[2] / "models"
#: First seed of the evaluation episodes, far from the training envs' seeds.
EVAL_SEED = 10_000

#: Default hyperparameters (keyword arguments of the stable-baselines3 class).
#: Shared reasons: at dt = 5 ms, γ = 0.99 looks 100 steps (0.5 s, one period of the
#: hanging pendulum) ahead, which is the time scale of a pump of the swing-up; the
#: replay buffers hold a whole 200k-step run, so nothing is forgotten; 5000 steps
#: (5 episodes) of uniformly random torque seed the buffer with swings before learning.
#: ``action_noise`` is the standard deviation of Gaussian exploration noise on the
#: normalized torque (a float here, made a ``NormalActionNoise``).
HYPERPARAMETERS: dict[str, dict[str, Any]] = {
    "sac": {
        "learning_rate": 3e-4,
        "buffer_size": 200_000,
        "learning_starts": 5_000,
        "batch_size": 256,
        "tau": 0.005,
        "gamma": 0.99,
        # With 4 envs: 2 updates per 4 env steps, 100k updates in a 200k-step run.
        "train_freq": 1,
        "gradient_steps": 2,
        "ent_coef": "auto",
        # 64x64, not SB3's 256x256: on the default env both swing up 20 of 20 held-out
        # seeds after 200k steps (100 % from 30k on), but 64x64 trains in 12.5 min
        # instead of 28 (on one shared core) and saves 0.26 MB instead of 3 MB.
        # (256x256 balances with less torque, ∫u²dt 0.30 vs 0.52, and a higher return.)
        "policy_kwargs": {"net_arch": [64, 64]},
    },
    "td3": {
        "learning_rate": 1e-3,
        "buffer_size": 200_000,
        "learning_starts": 5_000,
        "batch_size": 256,
        "tau": 0.005,
        "gamma": 0.99,
        "train_freq": 1,
        "gradient_steps": 2,
        "action_noise": 0.1,
        "policy_kwargs": {"net_arch": [256, 256]},
    },
    "ppo": {
        "learning_rate": 3e-4,
        # 256 steps (1.28 s, a swing-up's length) from each of 32 envs: 8192 a rollout.
        "n_steps": 256,
        "batch_size": 512,
        "n_epochs": 10,
        "gamma": 0.99,
        "gae_lambda": 0.95,
        "clip_range": 0.2,
        "ent_coef": 0.0,
        "policy_kwargs": {"net_arch": [64, 64]},
    },
}
#: Default number of envs: few for the off-policy methods, whose cost is the updates;
#: many for PPO, whose rollouts are cheap on the native vector env.
NUM_ENVS = {"sac": 4, "td3": 4, "ppo": 32}
#: Default training budget (env steps).
TOTAL_STEPS = {"sac": 200_000, "td3": 200_000, "ppo": 2_000_000}

# Keyword arguments of the SB3 classes that train() sets itself.
_RESERVED = frozenset(
    {"self", "policy", "env", "seed", "device", "verbose", "tensorboard_log", "_init_setup_model"}
)
_OFF_POLICY = frozenset({"sac", "td3"})
_CURVE_FIELDS = (
    "steps",
    "wall_time_s",
    "eval_episodes",
    "return_mean",
    "return_std",
    "success_rate",
    "swing_up_time_mean",
    "train_return_mean",
)


def _check_algo(algo: str) -> str:
    if algo not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {algo!r}; allowed: {list(ALGORITHMS)}")
    return algo


def algorithm_class(algo: str) -> type:
    """The stable-baselines3 class of `algo` (``"ppo"``, ``"sac"`` or ``"td3"``).

    Raises
    ------
    ValueError
        For another name; the message lists the allowed ones.
    """
    import stable_baselines3

    return getattr(stable_baselines3, _check_algo(algo).upper())


def hyperparameters_help() -> str:
    """The default hyperparameters, env count and budget of each algorithm, for ``--help``."""
    lines = []
    for algo in ALGORITHMS:
        items = ", ".join(f"{k}={v!r}" for k, v in HYPERPARAMETERS[algo].items())
        lines.append(f"  {algo}: {NUM_ENVS[algo]} envs, {TOTAL_STEPS[algo]:_} steps; {items}")
    return "\n".join(lines)


def parse_hyperparameters(items: Sequence[str]) -> dict[str, Any]:
    """Hyperparameter overrides from ``KEY=VALUE`` strings (``--hp``).

    Values are Python literals, or else strings (``gamma=0.995``, ``ent_coef=auto``);
    a dotted key sets one entry of a mapping (``policy_kwargs.net_arch=[64, 64]``).

    Raises
    ------
    ValueError
        For an item without ``=``.
    """

    out: dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key:
            raise ValueError(
                f"--hp takes KEY=VALUE (e.g. gamma=0.995 or policy_kwargs.net_arch=[64,64]), got {item!r}"
            )
        *parents, leaf = key.split(".")
        node = out
        for part in parents:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ValueError(f"--hp sets {part!r} both as a value and as a mapping")
        node[leaf] = literal(text)
    return out


def _merge(base: Mapping[str, Any], overrides: Mapping[str, Any]) -> dict[str, Any]:
    out = copy.deepcopy(dict(base))
    for key, value in overrides.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = _merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def hyperparameters(algo: str, overrides: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The defaults of `algo` (:data:`HYPERPARAMETERS`) with `overrides` merged in.

    Raises
    ------
    ValueError
        For an unknown algorithm, or a key that the algorithm's class does not take
        (the message lists those it does).
    """
    allowed = sorted(set(inspect.signature(algorithm_class(algo).__init__).parameters) - _RESERVED)
    unknown = sorted(set(overrides or {}) - set(allowed))
    if unknown:
        raise ValueError(f"unknown {algo} hyperparameter(s) {unknown}; allowed: {allowed}")
    return _merge(HYPERPARAMETERS[algo], overrides or {})


def _sb3_kwargs(hp: Mapping[str, Any]) -> dict[str, Any]:
    """Hyperparameters as the class takes them: ``action_noise`` σ becomes a noise object."""
    from stable_baselines3.common.noise import NormalActionNoise

    kwargs = copy.deepcopy(dict(hp))
    sigma = kwargs.get("action_noise")
    if isinstance(sigma, (int, float)) and not isinstance(sigma, bool):
        kwargs["action_noise"] = NormalActionNoise(np.zeros(1), np.full(1, float(sigma)))
    if isinstance(kwargs.get("train_freq"), list):  # JSON has no tuples
        kwargs["train_freq"] = tuple(kwargs["train_freq"])
    return kwargs


# ----------------------------------------------------------------------------- policy


def state_to_observation(state: np.ndarray, obs_mode: str) -> np.ndarray:
    """The observation (float32) that a measured (θ1, θ2, θ̇1, θ̇2) gives; the inverse of
    :func:`rip_gym.policies.base.observation_to_state` up to angle wrapping."""
    th1, th2, w1, w2 = np.asarray(state, dtype=np.float64)
    if obs_mode == "trig":
        obs = [math.cos(th1), math.sin(th1), math.cos(th2), math.sin(th2), w1, w2]
    elif obs_mode == "angles":
        obs = [th1, th2, w1, w2]
        obs[:2] = (np.asarray(obs[:2]) + np.pi) % (2 * np.pi) - np.pi
    else:
        raise ValueError(f"unknown obs_mode {obs_mode!r}; allowed: ['angles', 'trig']")
    return np.asarray(obs, dtype=np.float32)


class SB3Policy(Policy):
    """A stable-baselines3 model under the policy interface; ``predict`` is the model's.

    Parameters
    ----------
    model : stable_baselines3 BaseAlgorithm
        A trained model whose observation space is that of `env`.
    env : gym.Env
        The rip-gym env it will control.

    Raises
    ------
    ValueError
        If the model's observation or action space differs from the env's (e.g. a
        model trained with ``obs_mode="trig"`` on an ``"angles"`` env).
    """

    def __init__(self, model: Any, env: gym.Env) -> None:
        super().__init__(env)
        for name in ("observation_space", "action_space"):
            ours, theirs = getattr(model, name), getattr(env, name)
            if ours.shape != theirs.shape:
                raise ValueError(
                    f"the model's {name} {ours} does not match the env's {theirs} "
                    f"(obs_mode {self.obs_mode!r})"
                )
        self.model = model

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        """The model's ``predict``: normalized action (1,) for one observation."""
        return self.model.predict(
            observation, state=state, episode_start=episode_start, deterministic=deterministic
        )

    def act(self, state: np.ndarray) -> float:
        """Torque (N·m) of the deterministic policy at the measured (θ1, θ2, θ̇1, θ̇2)."""
        action, _ = self.predict(state_to_observation(state, self.obs_mode))
        return float(np.clip(action[0], -1.0, 1.0)) * self.torque_limit

    def __repr__(self) -> str:
        return f"SB3Policy({type(self.model).__name__})"


def _algo_of_zip(path: pathlib.Path) -> str:
    """The algorithm a saved model belongs to, from its policy class's module."""
    with zipfile.ZipFile(path) as archive:
        data = json.loads(archive.read("data"))
    module = data.get("policy_class", {}).get("__module__", "")
    for algo in ALGORITHMS:
        if f".{algo}." in f".{module}.":
            return algo
    raise ValueError(f"cannot tell the algorithm of {path} (policy module {module!r}); pass algo=")


def load_sb3_policy(path: str | os.PathLike[str], env: gym.Env, algo: str | None = None) -> SB3Policy:
    """Load a saved stable-baselines3 model as a policy for `env`.

    Parameters
    ----------
    path : path-like
        A ``.zip`` written by ``model.save`` (``rip-gym train`` writes ``model.zip``).
    env : gym.Env
        The rip-gym env to control; its observation space must be the model's.
    algo : {"ppo", "sac", "td3"} or None
        The algorithm; None reads it from the file.

    Raises
    ------
    ValueError
        If the file does not exist, or its algorithm or spaces do not fit.
    """
    path = pathlib.Path(path)
    if not path.is_file():
        raise ValueError(f"no model file {path}; train one with `rip-gym train` or pass path=")
    model = algorithm_class(algo or _algo_of_zip(path)).load(path, device="cpu")
    return SB3Policy(model, env)


def shipped_model(algo: str) -> Callable[..., SB3Policy]:
    """A registry factory ``(env, path=None) -> SB3Policy`` of ``models/<algo>.zip``."""
    _check_algo(algo)

    def factory(env: gym.Env, path: str | os.PathLike[str] | None = None) -> SB3Policy:
        return load_sb3_policy(MODELS_DIR / f"{algo}.zip" if path is None else path, env, algo)

    factory.__name__ = factory.__qualname__ = f"shipped_model({algo!r})"
    factory.__doc__ = f"The {algo.upper()} model of models/{algo}.zip (or `path`) as a policy."
    return factory


load_sac, load_ppo, load_td3 = (shipped_model(a) for a in ("sac", "ppo", "td3"))


# ----------------------------------------------------------------------------- training


@dataclasses.dataclass
class TrainConfig:
    """What to train and how to watch it.

    Attributes
    ----------
    algo : {"ppo", "sac", "td3"}
    total_steps : int or None
        Env steps to train to, in all (a resumed run continues up to it); None:
        :data:`TOTAL_STEPS`.
    num_envs : int or None
        Envs of the vector env; None: :data:`NUM_ENVS`.
    seed : int
        Seed of the model and of the training envs (env i: ``seed + i``).
    hp : mapping
        Hyperparameter overrides of :data:`HYPERPARAMETERS` (``--hp``).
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
        _check_algo(self.algo)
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


class _Paths:
    """The files of an output folder."""

    def __init__(self, out: str | os.PathLike[str]) -> None:
        self.out = pathlib.Path(out)
        self.config = self.out / "config.json"
        self.curve = self.out / "learning_curve.csv"
        self.plot = self.out / "learning_curve.png"
        self.model = self.out / "model.zip"
        self.final = self.out / "final_eval.json"
        self.checkpoint = self.out / "checkpoint"
        self.ckpt_model = self.checkpoint / "model.zip"
        self.ckpt_buffer = self.checkpoint / "replay_buffer.pkl"
        self.ckpt_state = self.checkpoint / "state.json"


def _write_json(path: pathlib.Path, data: Any) -> None:
    with atomic_open(path) as f:
        f.write((json.dumps(data, indent=2) + "\n").encode("utf-8"))


def read_learning_curve(path: str | os.PathLike[str]) -> list[dict[str, float]]:
    """Rows of a ``learning_curve.csv`` as dicts of floats (NaN for empty cells)."""
    with open(path, newline="", encoding="utf-8") as f:
        return [{k: float(v) if v else math.nan for k, v in row.items()} for row in csv.DictReader(f)]


def _write_learning_curve(path: pathlib.Path, rows: Sequence[Mapping[str, float]]) -> None:
    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=_CURVE_FIELDS, lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: _cell(row[k]) for k in _CURVE_FIELDS})
    with atomic_open(path) as f:
        f.write(text.getvalue().encode("utf-8"))


def _cell(value: float) -> str:
    if math.isnan(value):
        return ""
    return str(int(value)) if value.is_integer() else f"{value:.6g}"  # steps exact, past 1e6 too


def _evaluate_model(model: Any, config: TrainConfig, episodes: int) -> dict[str, Any]:
    from rip_gym.evaluation.evaluate import evaluate

    def policy(env: gym.Env) -> SB3Policy:
        return SB3Policy(model, env)

    policy.__name__ = config.algo
    return evaluate(policy, config.env, episodes=episodes, seed=config.eval_seed, progress=False)


def _mean_train_return(model: Any) -> float:
    buffer = model.ep_info_buffer
    return float(np.mean([e["r"] for e in buffer])) if buffer else math.nan


def _save_checkpoint(model: Any, config: TrainConfig, paths: _Paths, wall_time: float) -> None:
    """Buffer, model, then the state: a state file always names a model at least as new."""
    if config.algo in _OFF_POLICY:
        with atomic_open(paths.ckpt_buffer) as f:
            model.save_replay_buffer(f)
    with atomic_open(paths.ckpt_model) as f:
        model.save(f)
    _write_json(paths.ckpt_state, {"steps": int(model.num_timesteps), "wall_time_s": wall_time})


def _next(steps: int, every: int) -> int:
    """The first multiple of `every` after `steps`."""
    return (steps // every + 1) * every


def _make_callback(
    config: TrainConfig, paths: _Paths, rows: list[dict[str, float]], wall_before: float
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
            if steps >= self.next_checkpoint:
                self.next_checkpoint = _next(steps, self.config.checkpoint_every)
                self.checkpoint()
            return True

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
            _write_learning_curve(paths.curve, self.rows)
            self.bar.set_postfix(success=f"{agg['swung_up_rate']:.0%}", ret=f"{agg['return_mean']:.0f}")

        def checkpoint(self) -> None:
            _save_checkpoint(self.model, self.config, paths, self.wall_time())

        def close(self) -> None:
            # Not at the training's end: the final evaluation still updates the bar.
            if self.bar is not None:
                self.bar.close()

    return Watch()


@contextlib.contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    """A ``kill`` (SIGTERM) stops training as Ctrl-C does, so the checkpoint is written."""

    def handler(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    try:
        previous = signal.signal(signal.SIGTERM, handler)
    except ValueError:  # not the main thread: leave signals alone
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _build(config: TrainConfig, paths: _Paths, resume: bool) -> tuple[Any, list[dict[str, float]], float]:
    """(model, learning-curve rows so far, wall time so far) for a new or resumed run."""
    from stable_baselines3.common.vec_env import VecMonitor

    from rip_gym.envs.sb3 import SB3VecEnv

    cls = algorithm_class(config.algo)
    venv = VecMonitor(SB3VecEnv(config.num_envs, **config.env))
    if not resume:
        model = cls(
            "MlpPolicy",
            venv,
            seed=config.seed,
            device="cpu",
            **_sb3_kwargs(hyperparameters(config.algo, config.hp)),
        )
        return model, [], 0.0
    model = cls.load(paths.ckpt_model, env=venv, device="cpu")
    if config.algo in _OFF_POLICY:
        model.load_replay_buffer(paths.ckpt_buffer)
    # A fresh stream, not the start's again.
    model.set_random_seed(_resume_seed(config.seed, model.num_timesteps))
    state = json.loads(paths.ckpt_state.read_text())
    rows = (
        [r for r in read_learning_curve(paths.curve) if r["steps"] <= model.num_timesteps]
        if paths.curve.exists()
        else []
    )
    return model, rows, float(state["wall_time_s"])


def _resume_seed(seed: int, steps: int) -> int:
    """A 32-bit seed drawn from (seed, steps): distinct per resume point, and far from
    small seeds such as the evaluation's (``seed + steps`` hits 10 000 at 10 000 steps)."""
    return int(np.random.SeedSequence([seed, steps]).generate_state(1)[0])


def _resolve_resume(config: TrainConfig, paths: _Paths) -> TrainConfig:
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


def _check_fresh(paths: _Paths) -> None:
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

    paths = _Paths(out)
    if resume:
        config = _resolve_resume(config, paths)
    else:
        _check_fresh(paths)
        hyperparameters(config.algo, config.hp)  # check the overrides before any work
        _write_json(paths.config, config.identity())
    torch.set_num_threads(config.threads)
    model, rows, wall_before = _build(config, paths, resume)
    watch = _make_callback(config, paths, rows, wall_before)
    remaining = max(config.total_steps - model.num_timesteps, 0)
    try:
        with _sigterm_as_interrupt():
            try:
                model.learn(remaining, callback=watch, reset_num_timesteps=False)
            except KeyboardInterrupt:
                watch.checkpoint()
                raise
        return _finish(model, config, paths, watch)
    finally:
        watch.close()


def _finish(model: Any, config: TrainConfig, paths: _Paths, watch: Any) -> dict[str, Any]:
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


def plot_learning_curve(
    csv_path: str | os.PathLike[str], png_path: str | os.PathLike[str], title: str = "learning curve"
) -> pathlib.Path:
    """Plot success rate and mean return against env steps; written atomically.

    Returns
    -------
    pathlib.Path
        `png_path`.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = read_learning_curve(csv_path)
    steps = np.array([r["steps"] for r in rows])
    fig, (ax1, ax2) = plt.subplots(2, 1, sharex=True, figsize=(6.4, 5.2))
    ax1.plot(steps, [r["success_rate"] for r in rows], "o-")
    ax1.set(ylabel="success rate (eval)", ylim=(-0.05, 1.05), title=title)
    ax2.plot(steps, [r["return_mean"] for r in rows], "o-", label="eval (deterministic)")
    ax2.plot(steps, [r["train_return_mean"] for r in rows], ".--", label="training episodes")
    ax2.set(xlabel="env steps", ylabel="mean return")
    ax2.legend()
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    with atomic_open(png_path) as f:
        f.write(buf.getvalue())
    return pathlib.Path(png_path)
