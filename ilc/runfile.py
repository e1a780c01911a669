"""Plugin ilc, layer 1: the record of a learning run on the plant, and its run file.

[`LearningOptions`][ilc.runfile.LearningOptions] (how the learning runs), [`Trial`][ilc.runfile.Trial] (one trial's
results), [`LearningRun`][ilc.runfile.LearningRun] (the settings, the options, the env, the seed, the
open-loop solution and every trial, as [`ilc.learning.learn`][] keeps them).
[`save_run`][ilc.runfile.save_run] writes a run atomically as JSON, after every trial; [`load_run`][ilc.runfile.load_run]
reads it back (a resumed run goes on from there), and [`LearningRun.feedforward`][ilc.runfile.LearningRun.feedforward]
gives the learned input for [`ilc.playback.ILCPolicy`][].
"""

from __future__ import annotations

import dataclasses
import json
import os
import pathlib
from collections.abc import Mapping
from typing import Any

import numpy as np

from ilc.openloop import ILCSettings
from rip_gym.files import atomic_open
from rip_gym.model import linalg
from rip_gym.model.shooting import check_input_cap, positive

__all__ = [
    "FORMAT",
    "RATES",
    "LearningOptions",
    "LearningRun",
    "Trial",
    "check_rates",
    "load_run",
    "plain_json",
    "save_run",
    "summary",
]

#: Tag and version of the run files.
FORMAT = "rip-gym ilc run"
_VERSION = 1
#: Rates of a measured trajectory: central differences of the angles, or the env's.
RATES = ("centered", "measured")


def check_rates(rates: str) -> str:
    """`rates` if it is one of `RATES`, else ``ValueError``."""
    if rates not in RATES:
        raise ValueError(f"rates must be 'centered' or 'measured', got {rates!r}")
    return rates


@dataclasses.dataclass(frozen=True)
class LearningOptions:
    """How the learning runs on the plant (beyond the model's [`ILCSettings`][ilc.openloop.ILCSettings]).

    Attributes
    ----------
    max_trials : int
        Trials at most, the open-loop one included (trial i follows i updates).
    step : float
        Learning step η of the update on the plant.
    max_input_step : float or None
        Cap (N·m) on the largest input change of one update; None: no cap.
    backtrack : bool
        Armijo's rule across trials (see [`ilc.learning`][]).
    duration : float
        Length (s) of a trial episode.
    stop_on_capture : bool
        Stop at the first capture; otherwise run all ``max_trials``.
    rates : {"centered", "measured"}
        Rates of the measured trajectory for the error and the linearization (see
        [`ilc.trials.centered_velocities`][]); "measured" takes the env's estimates as they are.
    """

    max_trials: int = 6
    step: float = 1.0
    max_input_step: float | None = 0.075
    backtrack: bool = True
    duration: float = 5.0
    stop_on_capture: bool = True
    rates: str = "centered"

    def __post_init__(self) -> None:
        if not (isinstance(self.max_trials, int) and self.max_trials >= 1):
            raise ValueError(f"max_trials must be an integer >= 1, got {self.max_trials!r}")
        for name in ("step", "duration"):
            positive(name, getattr(self, name))
        check_input_cap("max_input_step", self.max_input_step)
        check_rates(self.rates)

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form."""
        return dataclasses.asdict(self)


@dataclasses.dataclass
class Trial:
    """One trial on the plant, as saved.

    Attributes
    ----------
    index : int
        Trial number; trial 0 plays the model's solution.
    seed : int
        Seed of the env's reset.
    start : (4,) ndarray
        True initial state (θ1, θ2, θ̇1, θ̇2).
    coefficients : (N,) ndarray
        λ played.
    end_error : (4,) ndarray
        Measured end-point error e at sample M.
    error_norm : float
        ‖D e‖ of it.
    penalty : float
        z of the commanded input.
    captured : bool
        See [`ilc.learning`][].
    capture_time : float or None
        Time (s) of the balancer's final take-over, if captured.
    max_abs_torque : float
        Largest applied |u| (N·m) during the playback.
    step : float
        η of the update that led to this trial (0 for trial 0).
    base : int or None
        The trial whose direction that update followed (None for trial 0).
    direction : (N,) ndarray or None
        This trial's update direction d ([`ilc.update.learning_direction`][]); None if none
        was computed (captured, or the last trial).
    """

    index: int
    seed: int
    start: np.ndarray
    coefficients: np.ndarray
    end_error: np.ndarray
    error_norm: float
    penalty: float
    captured: bool
    capture_time: float | None
    max_abs_torque: float
    step: float
    base: int | None = None
    direction: np.ndarray | None = None

    def merit(self) -> float:
        """‖D e‖² + z, the quantity the backtracking compares."""
        return self.error_norm * self.error_norm + self.penalty

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form."""
        out = dataclasses.asdict(self)
        for name in _ARRAYS:
            if out[name] is not None:
                out[name] = np.asarray(out[name]).tolist()
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Trial:
        """Inverse of [`to_dict`][ilc.runfile.Trial.to_dict]."""
        out = dict(data)
        for name in _ARRAYS:
            if out.get(name) is not None:
                out[name] = np.asarray(out[name], dtype=float)
        return cls(**out)


_ARRAYS = ("start", "coefficients", "end_error", "direction")


@dataclasses.dataclass
class LearningRun:
    """A learning run: its configuration, the open-loop solution and the trials so far.

    Attributes
    ----------
    settings : ILCSettings
    options : LearningOptions
    env_kwargs : dict
        Keywords of the plant (with `ilc.trials.DEFAULT_ENV`).
    seed : int
    open_loop : dict
        [`ilc.openloop.OpenLoopResult.summary`][] of step 1.
    trials : list of Trial
    next_coefficients : (N,) ndarray or None
        λ of the next trial (None after a capture that stopped the run).
    next_step : float
        η that leads to ``next_coefficients``.
    next_base : int or None
        The trial it steps from.
    """

    settings: ILCSettings
    options: LearningOptions
    env_kwargs: dict[str, Any]
    seed: int
    open_loop: dict[str, Any]
    trials: list[Trial]
    next_coefficients: np.ndarray | None
    next_step: float = 0.0
    next_base: int | None = None

    @property
    def captured_at(self) -> int | None:
        """Index of the first captured trial, or None."""
        return next((t.index for t in self.trials if t.captured), None)

    @property
    def finished(self) -> bool:
        """Captured (when stopping on capture) or out of trials."""
        stop = self.options.stop_on_capture and self.captured_at is not None
        return stop or len(self.trials) >= self.options.max_trials

    def learned_trial(self) -> Trial:
        """The first captured trial, else the one of smallest merit.

        Raises
        ------
        ValueError
            If no trial has run yet.
        """
        if not self.trials:
            raise ValueError("the run has no trials yet")
        at = self.captured_at
        return self.trials[at] if at is not None else min(self.trials, key=Trial.merit)

    def feedforward(self) -> np.ndarray:
        """The learned input u = Ψ λ (M,) in N·m ([`learned_trial`][ilc.runfile.LearningRun.learned_trial])."""
        return linalg.matmul(self.settings.psi(), self.learned_trial().coefficients)

    def config(self) -> dict[str, Any]:
        """What a resumed run must agree on (everything but ``max_trials``)."""
        options = self.options.to_dict()
        options.pop("max_trials")
        return plain_json(
            {
                "settings": self.settings.to_dict(),
                "options": options,
                "env": self.env_kwargs,
                "seed": self.seed,
            }
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form (the run file's content)."""
        learned = self.learned_trial() if self.trials else None
        return plain_json(
            {
                "format": FORMAT,
                "version": _VERSION,
                "settings": self.settings.to_dict(),
                "options": self.options.to_dict(),
                "env": self.env_kwargs,
                "seed": self.seed,
                "open_loop": self.open_loop,
                "trials": [t.to_dict() for t in self.trials],
                "next": None
                if self.next_coefficients is None
                else {
                    "coefficients": self.next_coefficients.tolist(),
                    "step": self.next_step,
                    "base": self.next_base,
                },
                "captured_at": self.captured_at,
                "learned": None
                if learned is None
                else {
                    "trial": learned.index,
                    "inputs": linalg.matmul(self.settings.psi(), learned.coefficients).tolist(),
                },
            }
        )

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> LearningRun:
        """Inverse of [`to_dict`][ilc.runfile.LearningRun.to_dict].

        Raises
        ------
        ValueError
            If `data` is not a run file of this format and version.
        """
        if data.get("format") != FORMAT or data.get("version") != _VERSION:
            raise ValueError(
                f"not an ILC run file of version {_VERSION} (format {data.get('format')!r}, "
                f"version {data.get('version')!r})"
            )
        nxt = data.get("next")
        return cls(
            settings=ILCSettings.from_dict(data["settings"]),
            options=LearningOptions(**data["options"]),
            env_kwargs=dict(data["env"]),
            seed=int(data["seed"]),
            open_loop=dict(data["open_loop"]),
            trials=[Trial.from_dict(t) for t in data["trials"]],
            next_coefficients=None if nxt is None else np.asarray(nxt["coefficients"], dtype=float),
            next_step=0.0 if nxt is None else float(nxt["step"]),
            next_base=None if nxt is None else nxt["base"],
        )


def plain_json(data: Any) -> Any:
    """Plain JSON types (tuples → lists, NumPy scalars → floats), as a reload gives them."""
    return json.loads(json.dumps(data, default=_json_default))


def _json_default(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"cannot store {type(value).__name__} {value!r} in a run file")


def save_run(run: LearningRun, path: str | os.PathLike[str]) -> pathlib.Path:
    """Write the run as JSON, atomically (``rip_gym.files.atomic_open``)."""
    with atomic_open(path) as f:
        f.write(json.dumps(run.to_dict(), indent=1).encode("utf-8"))
    return pathlib.Path(path)


def load_run(path: str | os.PathLike[str]) -> LearningRun:
    """Read a run file written by [`save_run`][ilc.runfile.save_run].

    Raises
    ------
    ValueError
        If the file is not an ILC run file of this version.
    """
    with open(path, encoding="utf-8") as f:
        return LearningRun.from_dict(json.load(f))


def summary(run: LearningRun) -> str:
    """One line on how the run learned: trials run and the capture, e.g. for a CLI."""
    n = len(run.trials)
    if run.captured_at is not None:
        outcome = f"captured at iteration {run.captured_at}"
    elif run.trials:
        outcome = f"not captured; best trial {run.learned_trial().index}"
    else:
        outcome = "no trials yet"
    return f"ilc: learned in {n} trial{'s' if n != 1 else ''} ({outcome})"
