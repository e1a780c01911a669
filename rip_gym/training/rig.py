"""Layer 6: SAC or TD3 fine-tuned on a rig (``rip-gym train sac --device URL --init MODEL``), in real time, checkpointed and resumable.

A trained model goes on learning from a rig's episodes ([`rip_gym.rig.env.RigEnv`][]). Each
episode starts with the rig's safe reset and runs its steps in real time with the model's
exploring actions (SB3's own: SAC's sampled action, TD3's with its action noise; the
deterministic ones every ``deterministic_every``-th episode, which measure the model), its
transitions going into the model's replay buffer. Then torque 0 is sent and the model
takes one gradient step per transition of the episode while the pendulum swings down, so
the real-time loop never waits on learning, and the next episode's reset starts from
wherever the swing is. A safety stop (the arm limit, a speed, the device's flags) ends its
episode, not the run.

The budget is rig time: the resets' and the episodes' wall time, not the learning's. The
run ends at the first episode's end at or past it. The output folder:

    config.json     what was fine-tuned: algorithm, initial model, its history, the rig's keywords, episode length, seed
    episodes.csv    a row an episode: rig time so far, steps, return, held, the reset's time, the stop
    episodes.png    the returns and the held episodes against rig time
    checkpoint/     state.json, and the model_STEPS.zip and replay_buffer_STEPS.pkl it names
    model.zip       the final model (``rip-gym run sac --device URL --policy-arg path=OUT/model.zip``)

A checkpoint is written after each episode's learning, on Ctrl-C or SIGTERM (the rig sent
torque 0 first) and when the rig dies ([`RigError`][rip_gym.rig.protocol.RigError]);
``resume=True`` goes on from it up to the new budget.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import os
import pathlib
import time
from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np

import rip_gym
from rip_gym.checks import real
from rip_gym.evaluation.evaluate import swing_up_time
from rip_gym.files import atomic_open
from rip_gym.policies.trained import MODELS_DIR, algorithm_class, run_history, saved_algorithm
from rip_gym.rig.protocol import RigError
from rip_gym.signals import sigterm_as_interrupt
from rip_gym.sim.history import History, check_history
from rip_gym.training.train import Paths, check_fresh, resume_seed, save_checkpoint, write_json

__all__ = ["BUFFER_SIZE", "EPISODE_FIELDS", "FINE_TUNE_ALGORITHMS", "RigTuneConfig", "fine_tune"]

FINE_TUNE_ALGORITHMS = ("sac", "td3")
#: Transitions the fine-tune's replay buffer keeps: 16.7 minutes of a rig at 5 ms. The
#: simulated training's million would be written whole at every episode's checkpoint.
BUFFER_SIZE = 200_000
#: The columns of ``episodes.csv``.
EPISODE_FIELDS = ("episode", "rig_time_s", "steps", "deterministic", "return", "held_from_s", "reset_s", "stop")


@dataclasses.dataclass
class RigTuneConfig:
    """What to fine-tune on which rig, and for how long.

    Attributes
    ----------
    algo : {"sac", "td3"}
    init : str
        The model to start from: a ``.zip`` (``rip-gym train``'s ``model.zip``) or a shipped
        model's name (``sac``, ``sac-robust``, ...); its history (``config.json`` or
        ``NAME.json`` beside it) is kept by the fine-tune.
    device : str
        The rig's URL ([`rip_gym.rig.device.make_device`][]).
    minutes : float
        Rig time to spend, in all (a resumed run goes on up to it).
    episode_steps : int
        Steps of an episode (1000: the env's 5 s at 5 ms).
    rig : mapping
        RigEnv keywords (``--rig-arg``: ``arm_limit``, ``dt``, ...).
    init_buffer : str or None
        A replay buffer (``replay_buffer_STEPS.pkl`` of a simulated training's checkpoint)
        whose last `BUFFER_SIZE` transitions seed the fine-tune's.
    deterministic_every : int
        Every this many episodes one runs the deterministic policy (0: none).
    seed : int
        Seed of the exploration.
    progress : bool
        Show a tqdm progress bar over the rig time.
    """

    algo: str
    init: str
    device: str
    minutes: float
    episode_steps: int = 1000
    rig: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    init_buffer: str | None = None
    deterministic_every: int = 5
    seed: int = 0
    progress: bool = True

    def __post_init__(self) -> None:
        if self.algo not in FINE_TUNE_ALGORITHMS:
            raise ValueError(
                f"a rig fine-tunes an off-policy algorithm, whose replay buffer keeps the rig's steps; "
                f"got {self.algo!r}, allowed: {list(FINE_TUNE_ALGORITHMS)}"
            )
        self.minutes = real("minutes (of rig time)", self.minutes, 0.0, strict=True)
        for name, least in (("episode_steps", 1), ("deterministic_every", 0), ("seed", 0)):
            setattr(self, name, real(name, getattr(self, name), least, integer=True))
        self.rig = dict(self.rig)

    def identity(self) -> dict[str, Any]:
        """What a resumed run must share with the run it continues (the device may move)."""
        return {
            "algo": self.algo,
            "init": self.init,
            "rig": self.rig,
            "episode_steps": self.episode_steps,
            "deterministic_every": self.deterministic_every,
            "seed": self.seed,
        }


def init_model_path(init: str) -> pathlib.Path:
    """The model file of `init`: a path, or a shipped model's name; else a ValueError."""
    path = pathlib.Path(init)
    if path.is_file():
        return path
    shipped = MODELS_DIR / f"{init}.zip"
    if shipped.is_file():
        return shipped
    names = sorted(p.stem for p in MODELS_DIR.glob("*.zip"))
    raise ValueError(f"--init {init!r} is neither a model file nor a shipped model; allowed: a .zip, or {names}")


class _WithHistory(gym.Wrapper):
    """The rig's observations with the history the model was trained with, as the simulated env lays it out."""

    def __init__(self, env: gym.Env, history: Any) -> None:
        super().__init__(env)
        self.history = History(env.observation_space.shape[0], *check_history(history))
        self.observation_space = self.history.space(env.observation_space)
        self._obs = np.zeros((1, self.history.width), dtype=np.float32)

    def reset(self, **kwargs: Any) -> tuple[np.ndarray, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        self.history.reset(self._obs, 0, obs)
        return self._obs[0].copy(), info

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.history.advance(self._obs, np.asarray(action, dtype=np.float64).reshape(1), obs[None])
        return self._obs[0].copy(), reward, terminated, truncated, info


def _make_env(config: RigTuneConfig, history: Any) -> gym.Env:
    env = gym.make(rip_gym.RIG_ENV_ID, device=config.device, max_episode_steps=config.episode_steps, **config.rig)
    return _WithHistory(env, history) if any(check_history(history)) else env


def _load(config: RigTuneConfig, paths: Paths, resume: bool) -> tuple[Any, dict[str, Any]]:
    """(model with its replay buffer, the checkpoint's state or a new one)."""
    cls = algorithm_class(config.algo)
    # one env's transitions at a time, learning from the first; the buffer sized for a rig
    custom = {"learning_starts": 0, "buffer_size": BUFFER_SIZE, "n_envs": 1}
    if resume:
        state = json.loads(paths.ckpt_state.read_text())
        model = cls.load(paths.checkpoint / state["model"], device="cpu", custom_objects=custom)
        model.load_replay_buffer(paths.checkpoint / state["replay_buffer"])
        model.set_random_seed(resume_seed(config.seed, model.num_timesteps))
        return model, state
    path = init_model_path(config.init)
    if _algorithm_or_none(path) != config.algo:
        raise ValueError(f"--init {config.init!r} is not a {config.algo} model; allowed: a {config.algo} .zip")
    model = cls.load(path, device="cpu", custom_objects=custom)
    model.num_timesteps = 0
    if config.init_buffer is not None:
        _seed_buffer(model.replay_buffer, config.init_buffer)
    model.set_random_seed(config.seed)
    return model, {"steps": 0, "episodes": 0, "rig_time_s": 0.0, "wall_time_s": 0.0}


def _algorithm_or_none(path: pathlib.Path) -> str | None:
    try:
        return saved_algorithm(path)
    except ValueError:  # an actor-critic's policy class does not say which algorithm it was
        return None


def _seed_buffer(buffer: Any, path: str) -> None:
    """Fill `buffer` (one env's) with the last transitions of the saved buffer at `path`, of any env count."""
    from stable_baselines3.common.save_util import load_from_pkl

    try:
        saved = load_from_pkl(path)
    except (OSError, ValueError, EOFError) as err:
        raise ValueError(f"cannot read the replay buffer {path!r}: {err}") from None
    kept = saved.buffer_size if saved.full else saved.pos
    # oldest first: a full circular buffer starts at its pos
    order = np.roll(np.arange(kept), -saved.pos) if saved.full else np.arange(kept)
    for name in ("observations", "next_observations", "actions", "rewards", "dones", "timeouts"):
        rows = getattr(saved, name)[order]
        flat = rows.reshape(-1, *getattr(buffer, name).shape[2:])[-buffer.buffer_size :]
        if flat.shape[1:] != getattr(buffer, name).shape[2:]:
            raise ValueError(f"the replay buffer {path!r} holds {name} of shape {flat.shape[1:]}, the model's are "
                             f"{getattr(buffer, name).shape[2:]}")  # fmt: skip
        getattr(buffer, name)[: len(flat), 0] = flat
        n = len(flat)
    buffer.pos, buffer.full = n % buffer.buffer_size, n == buffer.buffer_size


def _check_spaces(model: Any, env: gym.Env, config: RigTuneConfig) -> None:
    for name in ("observation_space", "action_space"):
        if getattr(model, name).shape != getattr(env, name).shape:
            raise ValueError(
                f"--init {config.init!r} is a model for the {name} {getattr(model, name)}, the rig's is "
                f"{getattr(env, name)} (--rig-arg {config.rig}); allowed: a model trained on the rig's obs_mode"
            )


def _episode(model: Any, env: gym.Env, steps: int, deterministic: bool) -> dict[str, Any]:
    """One episode in real time from the rig's reset, its transitions stored; its row of ``episodes.csv``."""
    start = time.perf_counter()
    obs, info = env.reset()
    reset_s = time.perf_counter() - start
    measured, total, stop = [info["measured"]], 0.0, ""
    for _ in range(steps):
        model._last_obs = obs[None]
        if deterministic:
            action, _ = model.predict(obs, deterministic=True)
            stored = model.policy.scale_action(action)[None]
        else:  # SB3's exploration: SAC's sampled action, TD3's with its action noise
            actions, stored = model._sample_action(0, model.action_noise, 1)
            action = actions[0]
        next_obs, reward, terminated, truncated, info = env.step(action)
        # every end is a truncation: the stop of a safety limit, which the simulated env never
        # has, carries no cost in the reward, and a terminal end would make its future nothing
        end = terminated or truncated
        model.replay_buffer.add(obs[None], next_obs[None], stored, np.array([reward]), np.array([end]),
                                [{"TimeLimit.truncated": end}])  # fmt: skip
        model.num_timesteps += 1
        obs, total = next_obs, total + reward
        measured.append(info["measured"])
        if end:
            stop = info.get("stop", "")
            break
    n = len(measured) - 1
    held = swing_up_time(np.arange(n + 1) * env.unwrapped.dt, np.array(measured))
    return {"steps": n, "deterministic": int(deterministic), "return": total,
            "held_from_s": math.nan if held is None else held, "reset_s": reset_s, "stop": stop,
            "rig_time_s": time.perf_counter() - start}  # fmt: skip


def fine_tune(config: RigTuneConfig, out: str | os.PathLike[str], resume: bool = False) -> dict[str, Any]:
    """Fine-tune `config.init` on the rig up to `config.minutes` of rig time; see the module's docstring.

    Parameters
    ----------
    config : RigTuneConfig
        What to fine-tune; with `resume`, the saved run's identity is kept and only the
        device, the budget and the progress bar are this call's.
    out : path-like
        Output folder.
    resume : bool
        Go on from the checkpoint in `out`.

    Returns
    -------
    dict
        ``{"episodes", "steps", "rig_time_s", "reset_time_s", "wall_time_s", "held", "model"}``:
        ``held`` of the last deterministic episodes (``"k/n"`` of up to 5), ``""`` if none ran.

    Raises
    ------
    ValueError
        For bad settings, a model whose spaces are not the rig's, a `resume` without a
        checkpoint or one of another run, a fresh run into a folder that holds one.
    KeyboardInterrupt
        On Ctrl-C or SIGTERM, after torque 0 and the checkpoint.
    RigError
        If the rig cannot be opened, refuses or dies, after torque 0 and the checkpoint.
    """
    import torch
    from stable_baselines3.common.logger import Logger

    paths = Paths(out)
    config = _resolved(config, paths, resume)
    history = run_history(init_model_path(config.init)) if not resume else _saved_history(paths)
    torch.set_num_threads(1)  # the small nets gain nothing from a second thread; the rig's loop needs the core
    model, state = _load(config, paths, resume)
    model.set_logger(Logger(folder=None, output_formats=[]))
    env = _make_env(config, history)
    try:
        _check_spaces(model, env, config)
        if not resume:
            write_json(paths.config, {**config.identity(), "env": {"history": history} if history else {}})
        rows = _read_rows(paths, state["episodes"]) if resume else []
        with sigterm_as_interrupt():
            _run(model, env, config, paths, state, rows)
    finally:
        env.close()
    with atomic_open(paths.model) as f:
        model.save(f)
    _plot(rows, paths.out / "episodes.png", config)
    shown = [r for r in rows if int(r["deterministic"])][-5:]
    kept = {k: state[k] for k in ("episodes", "steps", "rig_time_s", "wall_time_s")}
    return {**kept, "reset_time_s": sum(float(r["reset_s"]) for r in rows), "model": str(paths.model),
            "held": f"{sum(not math.isnan(float(r['held_from_s'])) for r in shown)}/{len(shown)}" if shown else ""}  # fmt: skip


def _run(model: Any, env: gym.Env, config: RigTuneConfig, paths: Paths, state: dict[str, Any],
         rows: list[dict[str, Any]]) -> None:  # fmt: skip
    """Episodes and learning until the budget; checkpoint after each, and on an interrupt or the rig's death."""
    from tqdm import tqdm

    budget, started, wall_before = config.minutes * 60.0, time.perf_counter(), state["wall_time_s"]
    bar = tqdm(total=round(budget), initial=min(round(state["rig_time_s"]), round(budget)), unit="s",
               desc=f"fine-tune {config.algo} on the rig", disable=not config.progress,
               mininterval=1.0 if os.isatty(2) else 30.0, dynamic_ncols=True)  # fmt: skip

    def checkpoint() -> None:
        state.update(steps=int(model.num_timesteps), wall_time_s=wall_before + time.perf_counter() - started)
        save_checkpoint(model, True, paths, **{k: state[k] for k in ("episodes", "rig_time_s", "wall_time_s")})

    on_rig = None  # when the episode under way began
    try:
        while state["rig_time_s"] < budget:
            every = config.deterministic_every
            deterministic = every > 0 and (state["episodes"] + 1) % every == 0
            on_rig = time.perf_counter()
            row = _episode(model, env, config.episode_steps, deterministic)
            env.unwrapped.device.write(0.0)  # the last command would hold until the watchdog
            on_rig = None
            state["episodes"] += 1
            state["rig_time_s"] += row.pop("rig_time_s")
            rows.append({"episode": state["episodes"], "rig_time_s": state["rig_time_s"], **row})
            _write_rows(paths.out / "episodes.csv", rows)
            model.train(gradient_steps=row["steps"], batch_size=model.batch_size)
            checkpoint()
            bar.update(min(round(state["rig_time_s"]), round(budget)) - bar.n)
            bar.set_postfix(episode=state["episodes"], ret=f"{row['return']:.0f}")
    except (KeyboardInterrupt, RigError):
        if on_rig is not None:  # an episode cut short: its steps are in the buffer, its time is the rig's
            state["rig_time_s"] += time.perf_counter() - on_rig
        checkpoint()
        raise
    finally:
        bar.close()


def _resolved(config: RigTuneConfig, paths: Paths, resume: bool) -> RigTuneConfig:
    if not resume:
        check_fresh(paths)
        return config
    if not paths.ckpt_state.exists():
        raise ValueError(f"nothing to resume: no checkpoint in {paths.checkpoint}")
    saved = json.loads(paths.config.read_text())
    for key in ("algo", "init"):
        if (key == "algo" or config.identity()[key]) and config.identity()[key] != saved[key]:
            raise ValueError(f"--resume continues the run in {paths.out}, whose {key} is {saved[key]!r}, "
                             f"not {config.identity()[key]!r}")  # fmt: skip
    return dataclasses.replace(config, **{k: v for k, v in saved.items() if k != "env"})


def _saved_history(paths: Paths) -> Any:
    return json.loads(paths.config.read_text()).get("env", {}).get("history")


def _read_rows(paths: Paths, episodes: int) -> list[dict[str, Any]]:
    """The rows of ``episodes.csv`` up to the checkpoint's episode."""
    with open(paths.out / "episodes.csv", newline="", encoding="utf-8") as f:
        return [row for row in csv.DictReader(f) if int(row["episode"]) <= episodes]


def _write_rows(path: pathlib.Path, rows: list[dict[str, Any]]) -> None:
    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=EPISODE_FIELDS, lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: f"{v:.6g}" if isinstance(v, float) else v for k, v in row.items()})
    with atomic_open(path) as f:
        f.write(text.getvalue().encode("utf-8"))


def _plot(rows: list[dict[str, Any]], path: pathlib.Path, config: RigTuneConfig) -> None:
    """Each episode's return against rig time (minutes), the deterministic ones marked held or not."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.4, 3.6), dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    minutes = np.array([float(r["rig_time_s"]) / 60.0 for r in rows])
    returns = np.array([float(r["return"]) for r in rows])
    shown = np.array([bool(int(r["deterministic"])) for r in rows], dtype=bool)
    held = np.array([not math.isnan(float(r["held_from_s"])) for r in rows], dtype=bool)
    ax.plot(minutes[~shown], returns[~shown], ".", color="0.6", label="exploring episodes")
    ax.plot(minutes[shown & held], returns[shown & held], "o", color="tab:green", label="deterministic, held")
    ax.plot(minutes[shown & ~held], returns[shown & ~held], "x", color="tab:red", label="deterministic, not held")
    ax.set(xlabel="rig time (min)", ylabel="episode return",
           title=f"{config.algo.upper()} from {pathlib.Path(config.init).name}, fine-tuned on the rig")  # fmt: skip
    ax.grid(alpha=0.3)
    ax.legend(fontsize="small")
    with atomic_open(path) as f:
        fig.savefig(f, format="png")
