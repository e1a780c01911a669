"""Layer 5, identification: recorded runs, their CSV files, recording them from an env, and Minari datasets.

A [`Run`][rip_gym.identification.runs.Run] is what a rig's log holds: sample times, the torque commanded, and the
encoder angles, unwrapped; optionally the rates a velocity estimator gave. Sample k
is taken at ``t[k]``, and ``u[k]`` is the torque commanded on it, applied from ``t[k]``
to ``t[k + 1]`` (zero-order hold, as the env and a real-time loop apply it) unless an
actuator delays or lags it, which ``identify(actuator=True)`` fits.

CSV file, one a run, for interchange with hardware logs:

    # source: rip-gym record
    # dt: 0.005
    t,u,theta1,theta2,theta1_dot,theta2_dot
    0,0.0123,0,-1.5708,0,0
    ...

in seconds, N·m, rad and rad/s; angles in the model's convention (θ2 = −π/2
hanging, +π/2 upright; θ1 and θ2 counted over any number of turns); columns in any
order, ``theta1_dot`` and ``theta2_dot`` optional (both or neither). Lines starting
with ``#`` are comments; a comment ``# key: value`` is a setting, kept in
`Run.settings`. Samples must be evenly spaced (each step within 1 % of the median).

A Minari dataset ([`record_minari`][rip_gym.identification.runs.record_minari], the ``minari`` extra) holds the env's own
observations, actions and rewards, for offline-RL and imitation libraries.
"""

from __future__ import annotations

import dataclasses
import io
import math
import pathlib
import re
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from rip_gym.checks import episode_seeds
from rip_gym.extras import missing_extra
from rip_gym.files import atomic_open
from rip_gym.policies.base import env_settings, observation_to_state

__all__ = [
    "COLUMNS",
    "RATE_COLUMNS",
    "RIG_COLUMNS",
    "Episode",
    "Run",
    "check_minari",
    "load_runs",
    "read_csv",
    "record",
    "record_minari",
    "write_csv",
    "write_minari",
]

COLUMNS = ("t", "u", "theta1", "theta2")
RATE_COLUMNS = ("theta1_dot", "theta2_dot")
#: What a rig's log (``rip-gym run``) has besides: the device's clock (µs) and flags; the fit ignores them.
RIG_COLUMNS = ("device_us", "flags")
#: Largest relative deviation of one sampling step from the median step.
DT_TOLERANCE = 0.01


@dataclasses.dataclass(frozen=True, eq=False)
class Run:
    """One recorded run of n samples (SI units, radians).

    Attributes
    ----------
    t : (n,) ndarray
        Sample times (s), evenly spaced.
    u : (n,) ndarray
        Commanded torque (N·m), saturated, held from ``t[k]`` to ``t[k + 1]``.
    theta1, theta2 : (n,) ndarrays
        Encoder angles (rad), unwrapped.
    theta1_dot, theta2_dot : (n,) ndarrays or None
        Estimated rates (rad/s), if the log has them; identification does not use them.
    settings : dict of str
        The ``# key: value`` comments of the file (or the recording's settings).
    name : str
        Where the run came from (a file name), for messages.

    Raises
    ------
    ValueError
        For arrays of unequal length, fewer than 2 samples, values that are not
        finite, or uneven sampling.
    """

    t: np.ndarray
    u: np.ndarray
    theta1: np.ndarray
    theta2: np.ndarray
    theta1_dot: np.ndarray | None = None
    theta2_dot: np.ndarray | None = None
    settings: Mapping[str, str] = dataclasses.field(default_factory=dict)
    name: str = "run"

    def __post_init__(self) -> None:
        for column in COLUMNS + RATE_COLUMNS:
            value = getattr(self, column)
            if value is not None:
                object.__setattr__(self, column, np.asarray(value, dtype=float))
        object.__setattr__(self, "settings", {str(k): str(v) for k, v in dict(self.settings).items()})
        _check_run(self)

    @property
    def dt(self) -> float:
        """Sampling period (s), the median step of ``t``."""
        return float(np.median(np.diff(self.t)))

    @property
    def angles(self) -> np.ndarray:
        """(n, 2) array of (θ1, θ2)."""
        return np.column_stack([self.theta1, self.theta2])

    @property
    def has_rates(self) -> bool:
        """Whether the run has the rate columns."""
        return self.theta1_dot is not None

    def __len__(self) -> int:
        return len(self.t)


def _check_run(run: Run) -> None:
    n = len(run.t)
    if (run.theta1_dot is None) != (run.theta2_dot is None):
        raise ValueError(f"{run.name}: give both rates theta1_dot and theta2_dot, or neither")
    for column in COLUMNS + RATE_COLUMNS:
        value = getattr(run, column)
        if value is None:
            continue
        if value.shape != (n,):
            raise ValueError(f"{run.name}: column {column} has shape {value.shape}, t has ({n},)")
        bad = np.flatnonzero(~np.isfinite(value))
        if bad.size:
            raise ValueError(
                f"{run.name}: column {column} is not finite at sample {bad[0]} ({value[bad[0]]})"
            )
    if n < 2:
        raise ValueError(f"{run.name}: a run needs at least 2 samples, got {n}")
    steps = np.diff(run.t)
    dt = np.median(steps)
    uneven = np.flatnonzero(~(np.abs(steps - dt) <= DT_TOLERANCE * dt))
    if dt <= 0 or uneven.size:
        k = int(uneven[0]) if uneven.size else 0
        raise ValueError(
            f"{run.name}: samples must be evenly spaced in increasing time; step {k} "
            f"(t = {run.t[k]:g} to {run.t[k + 1]:g} s) differs from the median step {dt:g} s by more than "
            f"{DT_TOLERANCE:.0%}"
        )


def write_csv(
    run: Run, path: str | pathlib.Path, extra: Mapping[str, np.ndarray] | None = None
) -> pathlib.Path:
    """Write `run` as a CSV file (atomically), its settings as ``# key: value`` comments, and the
    `extra` columns (of `RIG_COLUMNS`, one value a sample) after its own.

    Raises
    ------
    ValueError
        For an extra column not in `RIG_COLUMNS`.
    """
    extra = dict(extra or {})
    unknown = sorted(set(extra) - set(RIG_COLUMNS))
    if unknown:
        raise ValueError(f"extra columns {unknown} are not a rig's; allowed: {list(RIG_COLUMNS)}")
    columns = COLUMNS + (RATE_COLUMNS if run.has_rates else ())
    values = [getattr(run, c) for c in columns] + list(extra.values())
    columns += tuple(extra)
    text = io.StringIO()
    for key, value in run.settings.items():
        flat = value.replace("\n", " ")  # a setting is one comment line
        text.write(f"# {key}: {flat}\n")
    text.write(",".join(columns) + "\n")
    np.savetxt(text, np.column_stack(values), fmt="%.12g", delimiter=",")
    path = pathlib.Path(path)
    with atomic_open(path) as fh:
        fh.write(text.getvalue().encode())
    return path


def read_csv(path: str | pathlib.Path) -> Run:
    """Read one run's CSV file.

    Raises
    ------
    ValueError
        For a missing file, a header without the columns t, u, theta1 and theta2 or
        with unknown or repeated ones, a row of the wrong length, a value that is not
        a finite number (the message names the file, the line and the column), or a
        run that [`Run`][rip_gym.identification.runs.Run] rejects.
    """
    path = pathlib.Path(path)
    try:
        lines = path.read_text().splitlines()
    except (OSError, UnicodeDecodeError) as err:
        raise ValueError(f"cannot read run file {str(path)!r}: {err}") from None
    settings: dict[str, str] = {}
    header: list[str] | None = None
    rows: list[list[float]] = []
    for number, line in enumerate(lines, start=1):
        text = line.strip()
        if text.startswith("#"):
            key, sep, value = text[1:].partition(":")
            if sep and key.strip():
                settings[key.strip()] = value.strip()
            continue
        if not text:
            continue
        if header is None:
            header = _header(path, number, text)
            continue
        rows.append(_row(path, number, text, header))
    if header is None or not rows:
        raise ValueError(
            f"{path}: no {'header line' if header is None else 'data rows'} ({','.join(COLUMNS)})"
        )
    data = np.array(rows)
    return Run(**{c: data[:, header.index(c)] if c in header else None for c in COLUMNS + RATE_COLUMNS},
               settings=settings, name=str(path))  # fmt: skip


def _header(path: pathlib.Path, number: int, text: str) -> list[str]:
    names = [n.strip() for n in text.split(",")]
    allowed = COLUMNS + RATE_COLUMNS + RIG_COLUMNS
    unknown = [n for n in names if n not in allowed]
    missing = [n for n in COLUMNS if n not in names]
    repeated = sorted({n for n in names if names.count(n) > 1})
    if unknown or missing or repeated:
        raise ValueError(
            f"{path}:{number}: header {text!r}: "
            + "; ".join(
                f"{what} column(s) {cols}"
                for what, cols in (("unknown", unknown), ("missing", missing), ("repeated", repeated))
                if cols
            )
            + f"; columns are {', '.join(COLUMNS)} and optionally {', '.join(RATE_COLUMNS + RIG_COLUMNS)}"
            + _header_hint(text, unknown)
        )
    return names


#: What a header's columns may be separated by instead of commas (None: any white space).
_SEPARATORS = {"tabs": "\t", "semicolons": ";", "spaces": None}


def _header_hint(text: str, unknown: Sequence[str]) -> str:
    """How to fix a header written with other separators, or with quotes, spaces or units in its names."""
    allowed = COLUMNS + RATE_COLUMNS
    if "," not in text:
        for name, separator in _SEPARATORS.items():
            names = [n.strip() for n in text.split(separator)]
            if len(names) > 1 and all(n in allowed for n in names):
                return f" (separated by commas, not {name}: {','.join(names)})"
    fixes = [f"{n!r} → {_bare(n)!r}" for n in unknown if _bare(n) in allowed]
    if fixes:
        units = "s, N·m, rad and rad/s"
        return f" (bare names, without quotes, spaces or units, which are {units}: {', '.join(fixes)})"
    return ""


def _bare(name: str) -> str:
    """`name` without quotes, spaces and a bracketed unit: 'theta 1' → 'theta1', 'u (N·m)' → 'u'."""
    return re.split(r"[(\[]", name)[0].replace(" ", "").strip("\"'")


def _row(path: pathlib.Path, number: int, text: str, header: Sequence[str]) -> list[float]:
    fields = text.split(",")
    if len(fields) != len(header):
        raise ValueError(f"{path}:{number}: {len(fields)} values, the header has {len(header)} columns")
    values = []
    for column, field in zip(header, fields):
        try:
            value = float(field)
        except ValueError:
            value = math.nan
        if not math.isfinite(value):
            raise ValueError(f"{path}:{number}: column {column}: {field.strip()!r} is not a finite number")
        values.append(value)
    return values


def load_runs(paths: Iterable[str | pathlib.Path]) -> list[Run]:
    """Runs from CSV files and folders (every ``*.csv`` in a folder, sorted by name).

    Raises
    ------
    ValueError
        For a path that does not exist, a folder without CSV files, or a bad file.
    """
    runs = []
    for path in map(pathlib.Path, paths):
        if path.is_dir():
            files = sorted(path.glob("*.csv"))
            if not files:
                raise ValueError(f"folder {str(path)!r} has no *.csv run files")
            runs += [read_csv(f) for f in files]
        elif path.exists():
            runs.append(read_csv(path))
        else:
            raise ValueError(f"no run file or folder {str(path)!r}")
    if not runs:
        raise ValueError("no runs given")
    return runs


@dataclasses.dataclass
class Episode:
    """What one episode gave, as a Minari dataset holds it, and the torques a run's log holds.

    ``observations`` has one more entry than the others: the reset's, then each step's.
    """

    seed: int | None
    observations: list[np.ndarray]
    actions: list[np.ndarray] = dataclasses.field(default_factory=list)
    rewards: list[float] = dataclasses.field(default_factory=list)
    terminations: list[bool] = dataclasses.field(default_factory=list)
    truncations: list[bool] = dataclasses.field(default_factory=list)
    torques: list[float] = dataclasses.field(default_factory=list)

    def add(
        self, obs: np.ndarray, action: Any, reward: float, terminated: bool, truncated: bool, torque: float
    ) -> None:
        """Append one step: what ``env.step(action)`` returned and the torque commanded."""
        self.observations.append(obs)
        self.actions.append(np.asarray(action))
        self.rewards.append(float(reward))
        self.terminations.append(bool(terminated))
        self.truncations.append(bool(truncated))
        self.torques.append(float(torque))


def _episodes(policy: Any, env: gym.Env, episodes: int | Sequence[int], seed: int) -> list[Episode]:
    out = []
    for episode_seed in episode_seeds(episodes, seed):
        obs, _ = env.reset(seed=episode_seed)
        ep, done = Episode(episode_seed, [obs]), False
        while not done:
            action, _ = policy.predict(obs, episode_start=np.array([not ep.actions]), deterministic=True)
            obs, reward, terminated, truncated, info = env.step(action)
            # The command, as a rig's log holds it: without a delay or lag, info["torque"] to the bit.
            command = float(np.clip(np.asarray(action).reshape(-1)[0], -1, 1)) * env_settings(env)[1]
            ep.add(obs, action, reward, terminated, truncated, command)
            done = terminated or truncated
        out.append(ep)
    return out


def _run_of(ep: Episode, env: gym.Env, settings: Mapping[str, Any] | None) -> Run:
    """The run a rig's log would hold: the measured angles before each step, unwrapped."""
    dt, torque_limit, obs_mode = env_settings(env)
    y = np.array([observation_to_state(obs, obs_mode) for obs in ep.observations[:-1]])
    recorded = {"source": "rip-gym record", "dt": dt, "torque_limit": torque_limit, "seed": ep.seed}
    return Run(
        t=dt * np.arange(len(y)), u=np.array(ep.torques),
        theta1=np.unwrap(y[:, 0]), theta2=np.unwrap(y[:, 1]), theta1_dot=y[:, 2], theta2_dot=y[:, 3],
        settings={**recorded, **(settings or {})}, name=f"episode {ep.seed}",
    )  # fmt: skip


def record(
    policy: Any, env: gym.Env, episodes: int | Sequence[int] = 1, seed: int = 0,
    settings: Mapping[str, Any] | None = None,
) -> list[Run]:
    """Run `policy` on `env` for seeded episodes and record what a rig's log would hold.

    The angles are the encoder readings of the observation (either ``obs_mode``),
    unwrapped; the rates are the observation's velocity estimates; the torque is the
    commanded, saturated one, as a rig's log holds it (``info["torque"]`` unless the env's
    ``action_delay`` or ``torque_lag`` is on, which ``identify(actuator=True)`` fits).
    Episode j resets with ``seed + j``.

    Parameters
    ----------
    policy : object
        Anything with stable-baselines3's ``predict`` (every registered policy).
    env : gym.Env
        A rip-gym env with a time limit (``gym.make``'s ``max_episode_steps``).
    episodes : int or sequence of int
        A number of episodes from `seed` on, or their seeds ([`rip_gym.checks.episode_seeds`][]).
    seed : int
    settings : mapping, optional
        Extra settings kept in each run (written as CSV comments).

    Returns
    -------
    list of Run
    """
    return [_run_of(ep, env, settings) for ep in _episodes(policy, env, episodes, seed)]


def record_minari(
    policy: Any,
    env: gym.Env,
    dataset_id: str,
    episodes: int | Sequence[int] = 1,
    seed: int = 0,
    settings: Mapping[str, Any] | None = None,
    **metadata: Any,
) -> tuple[list[Run], Any]:
    """[`record`][rip_gym.identification.runs.record], and the same episodes as a Minari dataset ``dataset_id``.

    The dataset holds the env's observations, actions, rewards and episode ends, and
    is written where ``minari.load_dataset`` finds it (the folder of
    ``MINARI_DATASETS_PATH``, else ``~/.minari/datasets``); `metadata` goes to
    ``minari.create_dataset_from_buffers`` (e.g. ``algorithm_name``, ``description``).

    Returns
    -------
    runs : list of Run
    dataset : minari.MinariDataset

    Raises
    ------
    ImportError
        If Minari is not installed (the message names the extra that installs it).
    """
    check_minari(dataset_id)
    recorded = _episodes(policy, env, episodes, seed)
    dataset = write_minari(dataset_id, recorded, env, env.spec, **metadata)
    return [_run_of(ep, env, settings) for ep in recorded], dataset


def write_minari(
    dataset_id: str, episodes: Sequence[Episode], env: gym.Env, eval_env: Any = None, **metadata: Any
) -> Any:
    """Save `episodes` of `env` as the Minari dataset `dataset_id`.

    Parameters
    ----------
    dataset_id : str
        ``(namespace/)name-v(version)``, written where ``minari.load_dataset`` finds it
        (the folder of ``MINARI_DATASETS_PATH``, else ``~/.minari/datasets``).
    episodes : sequence of Episode
        Each with at least one step.
    env : gym.Env
        The env that ran them: its spaces and spec are the dataset's. It is not made anew,
        so a rig's env (closed by then) is not connected to again.
    eval_env : str, EnvSpec or gym.Env, optional
        What ``dataset.recover_environment(eval_env=True)`` makes; default `env`'s spec.
    **metadata
        To ``minari.create_dataset_from_buffers`` (``algorithm_name``, ``description``, ...).

    Returns
    -------
    minari.MinariDataset

    Raises
    ------
    ImportError
        If Minari is not installed (the message names the extra that installs it).
    ValueError
        If an episode has no step.
    """
    minari = check_minari(dataset_id)
    from minari.data_collector import EpisodeBuffer

    if any(not ep.actions for ep in episodes):
        raise ValueError("a Minari episode needs at least one step")
    buffers = [
        EpisodeBuffer(
            id=j, seed=ep.seed, observations=ep.observations, actions=ep.actions, rewards=ep.rewards,
            terminations=ep.terminations, truncations=ep.truncations,
        )
        for j, ep in enumerate(episodes)
    ]  # fmt: skip
    return minari.create_dataset_from_buffers(
        dataset_id, buffers, env=env, eval_env=env.spec if eval_env is None else eval_env, **metadata
    )


def check_minari(dataset_id: str) -> Any:
    """The ``minari`` module, once it is known that `dataset_id` can be written.

    Called before a recording starts, so that neither a missing extra nor a taken name
    loses what was recorded.

    Raises
    ------
    ImportError
        If Minari is not installed, naming the extra that installs it.
    ValueError
        If `dataset_id` is not ``(namespace/)name-v(version)`` or is taken.
    """
    try:
        import minari
        from minari.storage.datasets_root_dir import get_dataset_path
        from minari.utils import parse_dataset_id
    except ImportError as err:
        raise missing_extra("Minari datasets need Minari", "minari", str(err)) from None
    parse_dataset_id(dataset_id)  # a ValueError that shows the form
    path = get_dataset_path(dataset_id)
    if pathlib.Path(path).exists():
        raise ValueError(f"Minari dataset {dataset_id!r} exists ({path}); give another name or version")
    return minari
