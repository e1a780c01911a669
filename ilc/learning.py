"""Iterative refinement on the plant (Jung & Wen, Section 2.2), saved and resumable.

The learning loop:

1. Solve the open-loop swing-up on the model (:func:`ilc.openloop.solve_open_loop`).
2. **Trial**: play the input on the plant, open loop for the M samples of the horizon,
   and record the measured trajectory: the encoder angles, and as rates by default
   central differences of them (:func:`centered_velocities`; ``rates="measured"``
   takes the env's Euler estimates as they are). From sample M on the linear
   balancer may take over (:class:`ilc.policy.ILCHybridPolicy`); the trial lasts the
   episode (5 s).
3. **Capture** ends the learning: the balancer took over, held the pendulum to the
   episode's end, and the true pendulum stayed within 0.2 rad of upright for at least
   the last 0.5 s (:func:`rip_gym.evaluation.evaluate.swing_up_time`).
4. **Update**: the Newton step of Section 2.1 with the *measured* end-point error and
   the gradient of the model linearized along the *measured* trajectory and the
   *applied* (saturated) input: the measured (θ, θ̇) are turned into the model's
   Hamiltonian state with the model's M(θ2), and the step Jacobians A_k, B_k are
   evaluated there (:func:`jacobians_along`). The penalty row is that of the
   commanded input Ψλ. Back to 2.

The step on the plant is ``λ ← λ + η d`` with η = ``LearningOptions.step``, capped so
that the input changes by at most ``LearningOptions.max_input_step`` (0.075 N·m) in one
update. The cap is beyond the paper: near the unstable upright the end state responds
to the input linearly only over a small range. On a plant with 10 % more m2, started
exactly at rest, the error falls steadily along the default basis's first update
direction up to an input change of 0.04 N·m (to 42 % of the first trial's); with N = 20
Laguerre functions a step changing the input by 0.06 N·m halves the error and one of
0.14 N·m more than doubles it, so an uncapped Newton step can throw the pendulum over
the top. Each trial is one experiment, so the paper's Armijo rule is applied across
trials (``backtrack``): when a trial's measured merit ‖D e‖² + z is not below the best
one so far, the next trial goes back to the best trial's coefficients with half the
smallest step tried from it. (``experiments/ilc_convergence.py`` measures what the
cap, the backtracking and the rates each contribute.)

Trials start as the env resets, hanging at rest up to uniform noise of ±0.05 (rad,
rad/s) on each state variable, drawn from the reset's seed: trial i of a run with seed
s resets with :func:`trial_seed` (s, i), so the trials of an interrupted run and of
its resumption are the same.

After every completed trial the run is written, atomically, to its JSON file (the
settings, the options, the env, the seed, the open-loop solution and every trial's
coefficients and results). :func:`learn` with ``resume=True`` continues such a file
from its last completed trial; :func:`load_run` reads it, and
:meth:`LearningRun.feedforward` gives the learned input for :class:`ilc.policy.ILCPolicy`.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import pathlib
from collections.abc import Callable, Mapping
from typing import Any

import gymnasium as gym
import numba
import numpy as np
from tqdm import tqdm

import rip_gym
from ilc.openloop import (
    ILCSettings,
    OpenLoopResult,
    endpoint_error,
    gradient,
    newton_direction_lambda,
    solve_open_loop,
    weighted_norm,
)
from ilc.policy import ILCHybridPolicy
from rip_gym.evaluation.evaluate import EpisodeResult, max_abs_torque, run_episode, swing_up_time
from rip_gym.files import atomic_open
from rip_gym.model.discrete import METHODS, rollout_k
from rip_gym.model.dynamics import momenta
from rip_gym.model.shooting import first_step, penalty
from rip_gym.policies.balancer import LQRBalancer
from rip_gym.policies.base import observation_to_state
from rip_gym.policies.hybrid import BALANCE

__all__ = [
    "DEFAULT_ENV",
    "FORMAT",
    "LearningOptions",
    "LearningRun",
    "Trial",
    "TrialRecord",
    "centered_velocities",
    "env_config",
    "jacobians_along",
    "learn",
    "learn_on",
    "learning_direction",
    "load_run",
    "make_env",
    "measured_states",
    "run_trial",
    "save_run",
    "settings_for",
    "summary",
    "trial_seed",
]

#: Env keywords of the learning plant that the learning relies on: the paper's Euler
#: velocity estimates, and the angles as they are (the trig layout would work too).
DEFAULT_ENV: Mapping[str, Any] = {"velocity_estimator": "euler", "obs_mode": "angles"}
#: Tag and version of the run files.
FORMAT = "rip-gym ilc run"
_VERSION = 1


@numba.njit(cache=True)
def jacobians_along_k(k, X, u, dt, method, A, B):
    """A[t], B[t] of the model's step from the given states X[t] (not its own rollout)."""
    out = np.empty((2, 4))
    for t in range(u.shape[0]):
        rollout_k(k, X[t], u[t : t + 1], dt, method, out, A[t : t + 1], B[t : t + 1])


def jacobians_along(
    X: np.ndarray, u: np.ndarray, k: np.ndarray, dt: float, method: str = "euler"
) -> tuple[np.ndarray, np.ndarray]:
    """Step Jacobians of the model at given states and inputs.

    Parameters
    ----------
    X : (M, 4) or (M+1, 4) array
        Hamiltonian states (θ1, θ2, p1, p2), e.g. a measured trajectory.
    u : (M,) array
        Inputs (N·m) applied at those states.
    k : (12,) array
        Packed model parameters.
    dt : float
        Sample time (s).
    method : {"euler", "rk4"}

    Returns
    -------
    A : (M, 4, 4) ndarray
        ∂F/∂x at (X[t], u[t]).
    B : (M, 4) ndarray
        ∂F/∂u at (X[t], u[t]).
    """
    u = np.ascontiguousarray(u, dtype=float).reshape(-1)
    X = np.ascontiguousarray(X, dtype=float)
    if X.ndim != 2 or X.shape[1] != 4 or X.shape[0] < len(u):
        raise ValueError(f"X must have shape (M, 4) or (M+1, 4) for {len(u)} inputs, got {X.shape}")
    A, B = np.empty((len(u), 4, 4)), np.empty((len(u), 4))
    jacobians_along_k(np.asarray(k, float), X, u, float(dt), METHODS[method], A, B)
    return A, B


def measured_states(observations: np.ndarray) -> np.ndarray:
    """Measured (θ1, θ2, θ̇1, θ̇2) with the angles unwrapped along time.

    The observation's angles are wrapped to [−π, π); the learning needs them continuous
    (the arm turns several times, the pendulum passes ±π on its way up).
    """
    Y = np.array(observations, dtype=float)
    Y[:, :2] = np.unwrap(Y[:, :2], axis=0)
    return Y


def centered_velocities(measured: np.ndarray, dt: float) -> np.ndarray:
    """The measured states with the rates replaced by central differences of the angles.

    After a trial the readings of both neighbours of a sample are known, so the rate
    at sample k can be ``(y_{k+1} − y_{k−1}) / (2 dt)``, which is second-order accurate
    at t_k; the Euler estimate ``(y_k − y_{k−1}) / dt`` is the rate half a sample
    earlier. In a swing the pendulum accelerates at up to about 450 rad/s², so the
    Euler rates put the linearization half a sample off the measured angles: for the
    model's swing-up played on the nominal plant (ideal encoders), the gradient's θ̇2
    row from Euler rates is 2.7 times the plant's finite-difference gradient, from
    central ones within 10 % of it. The first and last samples keep their rates.
    """
    Y = np.array(measured, dtype=float)
    Y[1:-1, 2:] = (Y[2:, :2] - Y[:-2, :2]) / (2.0 * dt)
    return Y


def learning_direction(
    coefficients: np.ndarray, measured: np.ndarray, applied: np.ndarray, settings: ILCSettings
) -> tuple[np.ndarray, np.ndarray, float]:
    """The update direction of one trial (step 3 of Section 2.2).

    Parameters
    ----------
    coefficients : (N,) array
        λ of the trial.
    measured : (M+1, 4) array
        Measured (θ1, θ2, θ̇1, θ̇2), angles unwrapped, at samples 0 … M.
    applied : (M,) array
        The torque the plant received (N·m), saturated.
    settings : ILCSettings

    Returns
    -------
    d : (N,) ndarray
        Minimum-norm solution of ``[L; G] d = −[e; z]`` (the update is λ + η d).
    e : (4,) ndarray
        The measured end-point error.
    z : float
        Penalty of the commanded input Ψλ.
    """
    M = settings.steps
    Y = np.asarray(measured, dtype=float)[: M + 1]
    if Y.shape != (M + 1, 4):
        raise ValueError(f"measured must hold the M+1 = {M + 1} samples of the horizon, got {Y.shape}")
    X = momenta(Y, settings.packed)
    A, B = jacobians_along(X, applied[:M], settings.packed, settings.dt, settings.method)
    psi = settings.psi()
    e = endpoint_error(Y[M], settings)
    d, z = newton_direction_lambda(gradient(A, B, X[M], psi, settings), e, coefficients, psi, settings)
    return d, e, z


@dataclasses.dataclass(frozen=True)
class LearningOptions:
    """How the learning runs on the plant (beyond the model's :class:`ILCSettings`).

    Attributes
    ----------
    max_trials : int
        Trials at most, the open-loop one included (trial i follows i updates).
    step : float
        Learning step η of the update on the plant.
    max_input_step : float or None
        Cap (N·m) on the largest input change of one update; None: no cap.
    backtrack : bool
        Armijo's rule across trials (see the module docstring).
    duration : float
        Length (s) of a trial episode.
    stop_on_capture : bool
        Stop at the first capture; otherwise run all ``max_trials``.
    rates : {"centered", "measured"}
        Rates of the measured trajectory for the error and the linearization (see
        :func:`centered_velocities`); "measured" takes the env's estimates as they are.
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
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {getattr(self, name)!r}")
        if self.max_input_step is not None and not self.max_input_step > 0:
            raise ValueError(f"max_input_step must be > 0 N·m or None, got {self.max_input_step!r}")
        if self.rates not in ("centered", "measured"):
            raise ValueError(f"rates must be 'centered' or 'measured', got {self.rates!r}")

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
        See the module docstring.
    capture_time : float or None
        Time (s) of the balancer's final take-over, if captured.
    max_abs_torque : float
        Largest applied |u| (N·m) during the playback.
    step : float
        η of the update that led to this trial (0 for trial 0).
    base : int or None
        The trial whose direction that update followed (None for trial 0).
    direction : (N,) ndarray or None
        This trial's update direction d (:func:`learning_direction`); None if none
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
        return self.error_norm**2 + self.penalty

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form."""
        out = dataclasses.asdict(self)
        for name in _ARRAYS:
            if out[name] is not None:
                out[name] = np.asarray(out[name]).tolist()
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Trial:
        """Inverse of :meth:`to_dict`."""
        out = dict(data)
        for name in _ARRAYS:
            if out.get(name) is not None:
                out[name] = np.asarray(out[name], dtype=float)
        return cls(**out)


_ARRAYS = ("start", "coefficients", "end_error", "direction")


@dataclasses.dataclass
class TrialRecord:
    """A trial with its recordings (not saved)."""

    trial: Trial
    episode: EpisodeResult
    measured: np.ndarray  # (n+1, 4) measured (θ1, θ2, θ̇1, θ̇2), angles unwrapped, rates as chosen


class _ObservationRecorder(gym.Wrapper):
    """Keeps the observations of an episode, which run_episode does not return."""

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        self.observations = [obs]
        return obs, info

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        out = self.env.step(action)
        self.observations.append(out[0])
        return out


def make_env(
    settings: ILCSettings, options: LearningOptions, env_kwargs: Mapping[str, Any] | None = None
) -> gym.Env:
    """The learning plant: ``gym.make`` with :data:`DEFAULT_ENV`, `env_kwargs` and the trial length.

    Raises
    ------
    ValueError
        If the env's control period is not the settings' dt.
    """
    kwargs = {**DEFAULT_ENV, **dict(env_kwargs or {})}
    env = gym.make(rip_gym.ENV_ID, max_episode_steps=max(1, round(options.duration / settings.dt)), **kwargs)
    if not math.isclose(env.unwrapped.dt, settings.dt, rel_tol=1e-9):
        env.close()
        raise ValueError(f"the env's dt {env.unwrapped.dt} differs from the ILC settings' dt {settings.dt}")
    if options.duration < settings.horizon:
        env.close()
        raise ValueError(
            f"a trial ({options.duration} s) must last at least the horizon ({settings.horizon} s)"
        )
    return env


def trial_seed(seed: int, index: int) -> int:
    """Reset seed of trial `index` of a run with `seed` (distinct for distinct pairs)."""
    return int(np.random.SeedSequence([int(seed), int(index)]).generate_state(1)[0])


def run_trial(
    env: gym.Env,
    coefficients: np.ndarray,
    settings: ILCSettings,
    seed: int | None,
    balancer: LQRBalancer,
    index: int = 0,
    step: float = 0.0,
    base: int | None = None,
    rates: str = "centered",
    start: np.ndarray | None = None,
) -> TrialRecord:
    """Play ``u = Ψ λ`` on the plant, hand over to `balancer` after it, and measure.

    Parameters
    ----------
    env : gym.Env
        The plant (e.g. :func:`make_env`); its time limit sets the trial's length.
    coefficients : (N,) array
        λ.
    settings : ILCSettings
    seed : int or None
        Seed of the env's reset (the start's noise).
    balancer : LQRBalancer
        Built for `env` (and reused across trials).
    index, step, base : int, float, int or None
        Recorded in the :class:`Trial`.
    rates : {"centered", "measured"}
        The rates of the measured trajectory: central differences of the angles
        (:func:`centered_velocities`) or the env's own estimates.
    start : (4,) array or None
        Start exactly at this (θ1, θ2, θ̇1, θ̇2) instead of the reset's noisy hanging state.
    """
    lam = np.asarray(coefficients, dtype=float)
    inputs = settings.psi() @ lam
    recorder = _ObservationRecorder(env)
    policy = ILCHybridPolicy(env, inputs, balancer=balancer)
    options = None if start is None else {"state": np.asarray(start, dtype=float)}
    episode = run_episode(recorder, policy, seed=seed, options=options)
    obs_mode = env.unwrapped.obs_mode
    measured = measured_states([observation_to_state(o, obs_mode) for o in recorder.observations])
    if rates == "centered":
        measured = centered_velocities(measured, settings.dt)
    elif rates != "measured":
        raise ValueError(f"rates must be 'centered' or 'measured', got {rates!r}")
    M = settings.steps
    if len(episode.torques) < M:
        raise RuntimeError(f"the trial ended after {len(episode.torques)} samples, before the horizon's {M}")
    e = endpoint_error(measured[M], settings)
    z, _ = penalty(inputs, settings.gamma, settings.u_max)
    held = swing_up_time(episode.times, episode.states)
    captured = bool(episode.modes and episode.modes[-1] == BALANCE and held is not None)
    trial = Trial(
        index=index,
        seed=-1 if seed is None else int(seed),
        start=episode.states[0].copy(),
        coefficients=lam.copy(),
        end_error=e,
        error_norm=weighted_norm(e, settings),
        penalty=float(z),
        captured=captured,
        capture_time=_takeover_time(episode) if captured else None,
        max_abs_torque=max_abs_torque(episode.torques[:M]),
        step=float(step),
        base=base,
    )
    return TrialRecord(trial, episode, measured)


def _takeover_time(episode: EpisodeResult) -> float:
    """Time (s) of the sample from which the balancer is in charge to the end."""
    modes = episode.modes or ()
    k = len(modes)
    while k > 0 and modes[k - 1] == BALANCE:
        k -= 1
    return float(episode.times[k])


@dataclasses.dataclass
class LearningRun:
    """A learning run: its configuration, the open-loop solution and the trials so far.

    Attributes
    ----------
    settings : ILCSettings
    options : LearningOptions
    env_kwargs : dict
        Keywords of the plant (with :data:`DEFAULT_ENV`).
    seed : int
    open_loop : dict
        :meth:`ilc.openloop.OpenLoopResult.summary` of step 1.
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
        """The learned input u = Ψ λ (M,) in N·m (:meth:`learned_trial`)."""
        return self.settings.psi() @ self.learned_trial().coefficients

    def config(self) -> dict[str, Any]:
        """What a resumed run must agree on (everything but ``max_trials``)."""
        options = self.options.to_dict()
        options.pop("max_trials")
        return _normalized(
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
        return _normalized(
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
                    "inputs": (self.settings.psi() @ learned.coefficients).tolist(),
                },
            }
        )

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> LearningRun:
        """Inverse of :meth:`to_dict`.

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


def _normalized(data: Any) -> Any:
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
    """Read a run file written by :func:`save_run`.

    Raises
    ------
    ValueError
        If the file is not an ILC run file of this version.
    """
    with open(path, encoding="utf-8") as f:
        return LearningRun.from_dict(json.load(f))


def _next_trial(run: LearningRun, record: TrialRecord) -> tuple[np.ndarray, float, int]:
    """(λ, η, base) of the trial after `record`: a step from it, or back from the best trial.

    Computes and stores ``record.trial.direction`` when the step is from it.
    """
    settings, options = run.settings, run.options
    trial = record.trial
    earlier = [t for t in run.trials if t.index < trial.index and t.direction is not None]
    best = min(earlier, key=Trial.merit) if earlier else None
    if options.backtrack and best is not None and trial.merit() >= best.merit():
        # Armijo across trials: no improvement, so retry from the best trial with
        # half the smallest step tried from it so far.
        tried = [t.step for t in run.trials if t.base == best.index]
        eta = 0.5 * min(tried)
        return best.coefficients + eta * best.direction, eta, best.index
    d, _, _ = learning_direction(trial.coefficients, record.measured, record.episode.torques, settings)
    trial.direction = d
    eta = options.step * first_step(settings.psi() @ d, options.max_input_step)
    return trial.coefficients + eta * d, eta, trial.index


def _resumed(path: pathlib.Path, fresh: LearningRun) -> LearningRun:
    run = load_run(path)
    if run.config() != fresh.config():
        raise ValueError(
            f"{path} was made with other settings, options, env or seed; pass resume=False "
            "to overwrite it, or another path"
        )
    run.options = fresh.options  # max_trials may differ
    return run


def learn(
    settings: ILCSettings | None = None,
    options: LearningOptions | None = None,
    env_kwargs: Mapping[str, Any] | None = None,
    seed: int = 0,
    path: str | os.PathLike[str] | None = None,
    resume: bool = True,
    progress: bool | None = None,
    on_trial: Callable[[TrialRecord], None] | None = None,
) -> LearningRun:
    """Learn the swing-up on the plant (the module docstring's loop).

    Parameters
    ----------
    settings : ILCSettings or None
        The model problem; its ``params`` are also the balancer's model.
    options : LearningOptions or None
    env_kwargs : mapping or None
        Keywords of the plant's ``gym.make`` over :data:`DEFAULT_ENV` (e.g. ``params``
        for a mismatched plant); JSON-able, since they are saved.
    seed : int
        Seed of the run: trial i resets the env with ``trial_seed(seed, i)``.
    path : path or None
        The run file, written after the open-loop solve and after every trial.
    resume : bool
        If `path` exists, continue it (it must have the same settings, options
        except ``max_trials``, env and seed; else ``ValueError``); otherwise start
        afresh and overwrite it.
    progress : bool or None
        A progress bar over trials; None shows it only on a terminal.
    on_trial : callable or None
        Called with the :class:`TrialRecord` of every trial run by this call, after
        the run file is written (e.g. to keep the recordings, or to advance a
        progress bar of a sweep).

    Returns
    -------
    LearningRun
    """
    settings = settings or ILCSettings()
    options = options or LearningOptions()
    env_kwargs = _normalized({**DEFAULT_ENV, **dict(env_kwargs or {})})
    fresh = LearningRun(settings, options, env_kwargs, int(seed), {}, [], None)
    file = None if path is None else pathlib.Path(path)
    if file is not None and resume and file.exists():
        run = _resumed(file, fresh)
    else:
        run = fresh
        solution: OpenLoopResult = solve_open_loop(settings)
        run.open_loop = _normalized(solution.summary())
        run.next_coefficients = solution.coefficients
        _save(run, file)
    if run.finished or run.next_coefficients is None:
        return run
    env = make_env(settings, options, env_kwargs)
    try:
        balancer = LQRBalancer(env, params=settings.params)
        disable = None if progress is None else not progress
        with tqdm(
            total=options.max_trials,
            initial=len(run.trials),
            desc=f"ILC trials (seed {seed})",
            unit="trial",
            disable=disable,
        ) as bar:
            while not run.finished:
                index = len(run.trials)
                record = run_trial(
                    env,
                    run.next_coefficients,
                    settings,
                    trial_seed(seed, index),
                    balancer,
                    index,
                    run.next_step,
                    run.next_base,
                    options.rates,
                )
                run.trials.append(record.trial)
                if record.trial.captured and options.stop_on_capture:
                    run.next_coefficients, run.next_base = None, None
                else:  # also after the last trial, so that a resumption may go on
                    run.next_coefficients, run.next_step, run.next_base = _next_trial(run, record)
                _save(run, file)
                bar.update(1)
                bar.set_postfix(error=f"{record.trial.error_norm:.3g}", captured=record.trial.captured)
                if on_trial is not None:
                    on_trial(record)
    finally:
        env.close()
    return run


def _save(run: LearningRun, file: pathlib.Path | None) -> None:
    if file is not None:
        save_run(run, file)


def env_config(env: gym.Env) -> dict[str, Any]:
    """The ``gym.make`` keywords of `env`, with the settings the learning depends on explicit.

    The keywords given to ``gym.make`` (``env.spec.kwargs``) are kept; the plant's
    parameters, dt, torque limit, velocity estimator and observation layout are set
    to the env's resolved values, so that :func:`learn` runs its trials on exactly
    this configuration (its :data:`DEFAULT_ENV` does not replace them) and the run
    file stores them as plain JSON.
    """
    base = env.unwrapped
    kwargs = dict(env.spec.kwargs) if env.spec is not None else {}
    kwargs.pop("render_mode", None)  # trials are not drawn
    kwargs.update(
        params=base.params.as_dict(),
        dt=base.dt,
        torque_limit=base.torque_limit,
        velocity_estimator=base.sim.velocity_estimator,
        obs_mode=base.obs_mode,
    )
    return _normalized(kwargs)


def settings_for(env: gym.Env, **changes: Any) -> ILCSettings:
    """:class:`ILCSettings` for `env`: its dt, and its torque limit as the penalty's u_max.

    Parameters
    ----------
    env : gym.Env
        A rip-gym env.
    **changes
        Other fields of the settings (e.g. ``basis``).

    Raises
    ------
    ValueError
        If the horizon is not a whole number of the env's samples, or a field is invalid.
    """
    base = env.unwrapped
    return ILCSettings(**{"dt": base.dt, "u_max": base.torque_limit, **changes})


def learn_on(
    env: gym.Env,
    seed: int = 0,
    options: LearningOptions | None = None,
    settings: ILCSettings | None = None,
    **learn_kwargs: Any,
) -> LearningRun:
    """:func:`learn` with trials on the configuration of `env` (:func:`env_config`).

    Parameters
    ----------
    env : gym.Env
        The env whose configuration the trials run on (it is not stepped).
    seed : int
        The run's seed; the same seed gives the same trials and learned input.
    options : LearningOptions or None
    settings : ILCSettings or None
        None: :func:`settings_for` `env`.
    **learn_kwargs
        ``path``, ``resume``, ``progress``, ``on_trial`` of :func:`learn`.
    """
    settings = settings or settings_for(env)
    return learn(settings, options, env_config(env), seed, **learn_kwargs)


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
