"""Plugin ilc, layer 5: iterative refinement on the plant (Jung & Wen, Section 2.2), saved and resumable.

The learning loop ([`learn`][ilc.learning.learn]):

1. Solve the open-loop swing-up on the model ([`ilc.openloop.solve_open_loop`][]).
2. **Trial**: play the input on the plant and record the measured trajectory
   ([`ilc.trials.run_trial`][]).
3. **Capture** ends the learning (see [`ilc.trials`][]).
4. **Update**: the Newton step of Section 2.1 with the measured end-point error and
   the model linearized along the measured trajectory
   ([`ilc.update.learning_direction`][]). Back to 2.

The step on the plant is ``λ ← λ + η d`` with η = ``LearningOptions.step``, capped so
that the input changes by at most ``LearningOptions.max_input_step`` (0.075 N·m) in one
update ([`rip_gym.model.shooting.first_step`][]). The cap is beyond the paper: near
the unstable upright the end state responds to the input linearly only over a small
range. On a plant with 10 % more m2, started exactly at rest, the error falls steadily
along the default basis's first update direction up to an input change of 0.04 N·m (to
42 % of the first trial's); with N = 20 Laguerre functions a step changing the input
by 0.06 N·m halves the error and one of 0.14 N·m more than doubles it, so an uncapped
Newton step can throw the pendulum over the top. Each trial is one experiment, so the
paper's Armijo rule is applied across trials (``backtrack``): when a trial's measured
merit ‖D e‖² + z is not below the best one so far, the next trial goes back to the
best trial's coefficients with half the smallest step tried from it.
(``experiments/ilc_convergence.py`` measures what the cap, the backtracking and the
rates each contribute.)

After every completed trial the run is written, atomically, to its JSON file
([`ilc.runfile`][]). [`learn`][ilc.learning.learn] with ``resume=True`` continues such a file from its
last completed trial. [`learn_on`][ilc.learning.learn_on] learns with trials on the configuration of a
given env ([`env_config`][ilc.learning.env_config], [`settings_for`][ilc.learning.settings_for]).

**Presets** (`PRESETS`, [`settings_for`][ilc.learning.settings_for] and [`options_for`][ilc.learning.options_for] take a
name): ``"default"`` is the defaults of [`ILCSettings`][ilc.openloop.ILCSettings] and
[`LearningOptions`][ilc.runfile.LearningOptions] (N = 30 Laguerre functions, the capped update).
``"paper"`` is Section 5.1 as printed: T = 1.5 s, Laguerre N = 10, a = 0.9, γ = 0.45,
u_max = 0.45 N·m, and the paper's update (the full Newton step η = 1 with Armijo's rule
across trials, no cap on the input change). Its basis is the reading of a = 0.9 that the
paper's formula gives at its sample time: the discrete recursion of Appendix A,
``L_{k+1} = Ω L_k``, advanced once per ts = 5 ms sample, so that a = 0.9 is the decay
per 5 ms (a continuous pole of p = −ln(0.9)/ts = 21 1/s; the bilinear map gives the
same 21 1/s). The paper names no other time unit for a, and Appendix A's discrete set
is indexed by the sample k of ``u_k = Ψ_k λ``. **On our experiment plant this reading
does not work as the paper reports**: the model solve stalls (the ten functions hold
99 % of their energy within the first 1.0 s of the 1.5 s horizon) and the learning
captures in none of 20 seeds. ``experiments/ilc_paper.py`` sweeps the other readings
(a per time unit τ = k ts, the recursion held k samples, the continuous basis of
eq. 17, a = 0.95) and finds none that captures within 3 iterations in ≥ 90 % of seeds
except in a window of τ too narrow to be a reading rather than a fit (see the README).
"""

from __future__ import annotations

import os
import pathlib
from collections.abc import Callable, Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from tqdm import tqdm

from ilc.basis import LaguerreBasis
from ilc.openloop import ILCSettings, OpenLoopResult, solve_open_loop
from ilc.runfile import LearningOptions, LearningRun, Trial, load_run, plain_json, save_run
from ilc.trials import DEFAULT_ENV, TrialRecord, run_trial, trial_env, trial_seed
from ilc.update import learning_direction
from rip_gym.model import linalg
from rip_gym.model.shooting import first_step
from rip_gym.policies.balancer import LQRBalancer

__all__ = ["PRESETS", "env_config", "learn", "learn_on", "options_for", "preset", "settings_for"]

#: Named learning configurations (see the module docstring): for each, the fields of
#: [`ILCSettings`][ilc.openloop.ILCSettings] and of [`LearningOptions`][ilc.runfile.LearningOptions] it sets over their defaults.
PRESETS: Mapping[str, tuple[Mapping[str, Any], Mapping[str, Any]]] = {
    "default": ({}, {}),
    "paper": (
        {"horizon": 1.5, "basis": LaguerreBasis(10, 0.9), "gamma": 0.45, "u_max": 0.45},
        {"step": 1.0, "max_input_step": None, "backtrack": True},
    ),
}


def preset(name: str) -> tuple[Mapping[str, Any], Mapping[str, Any]]:
    """The (settings fields, options fields) of the preset `name` of `PRESETS`.

    Raises
    ------
    ValueError
        For an unknown name, naming the allowed ones.
    """
    if name not in PRESETS:
        raise ValueError(f"unknown ILC preset {name!r}; allowed: {sorted(PRESETS)}")
    return PRESETS[name]


def options_for(name: str = "default", **changes: Any) -> LearningOptions:
    """[`LearningOptions`][ilc.runfile.LearningOptions] of the preset `name`, with `changes` (e.g. ``max_trials``) over it."""
    return LearningOptions(**{**preset(name)[1], **changes})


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
    eta = options.step * first_step(linalg.matmul(settings.psi(), d), options.max_input_step)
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
        Keywords of the plant's ``gym.make`` over `DEFAULT_ENV` (e.g. ``params``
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
        Called with the [`TrialRecord`][ilc.trials.TrialRecord] of every trial run by this call, after
        the run file is written (e.g. to keep the recordings, or to advance a
        progress bar of a sweep).

    Returns
    -------
    LearningRun
    """
    settings = settings or ILCSettings()
    options = options or LearningOptions()
    env_kwargs = plain_json({**DEFAULT_ENV, **dict(env_kwargs or {})})
    fresh = LearningRun(settings, options, env_kwargs, int(seed), {}, [], None)
    file = None if path is None else pathlib.Path(path)
    if file is not None and resume and file.exists():
        run = _resumed(file, fresh)
    else:
        run = fresh
        solution: OpenLoopResult = solve_open_loop(settings)
        run.open_loop = plain_json(solution.summary())
        run.next_coefficients = solution.coefficients
        _save(run, file)
    if not (run.finished or run.next_coefficients is None):
        _run_trials(run, file, progress, on_trial)
    return run


def _run_trials(
    run: LearningRun,
    file: pathlib.Path | None,
    progress: bool | None,
    on_trial: Callable[[TrialRecord], None] | None,
) -> None:
    """Steps 2-4 of the loop until the run is finished; the run file after every trial."""
    settings, options = run.settings, run.options
    env = trial_env(settings, options, run.env_kwargs)
    try:
        balancer = LQRBalancer(env, params=settings.params)
        disable = None if progress is None else not progress
        with tqdm(
            total=options.max_trials,
            initial=len(run.trials),
            desc=f"ILC trials (seed {run.seed})",
            unit="trial",
            disable=disable,
        ) as bar:
            while not run.finished:
                index = len(run.trials)
                record = run_trial(
                    env, run.next_coefficients, settings, trial_seed(run.seed, index), balancer,
                    index, run.next_step, run.next_base, options.rates,
                )  # fmt: skip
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


def _save(run: LearningRun, file: pathlib.Path | None) -> None:
    if file is not None:
        save_run(run, file)


def env_config(env: gym.Env) -> dict[str, Any]:
    """The ``gym.make`` keywords of `env`, with the settings the learning depends on explicit.

    The keywords given to ``gym.make`` (``env.spec.kwargs``) are kept; the plant's
    parameters, dt, torque limit, velocity estimator and observation layout are set
    to the env's resolved values, so that [`learn`][ilc.learning.learn] runs its trials on exactly
    this configuration (its `DEFAULT_ENV` does not replace them) and the run
    file stores them as plain JSON. A rig's are those of its simulation as the host
    models it (``RigEnv.simulated_kwargs``: its ``params``, period, sensing), not the
    rig's own keywords: the trials run on the model, the rig's truth is unknown.
    """
    base = env.unwrapped
    if hasattr(base, "simulated_kwargs"):
        return plain_json(base.simulated_kwargs())
    kwargs = dict(env.spec.kwargs) if env.spec is not None else {}
    kwargs.pop("render_mode", None)  # trials are not drawn
    kwargs.update(
        params=base.params.as_dict(),
        dt=base.dt,
        torque_limit=base.torque_limit,
        velocity_estimator=base.sim.velocity_estimator,
        obs_mode=base.obs_mode,
    )
    return plain_json(kwargs)


def settings_for(env: gym.Env, name: str = "default", **changes: Any) -> ILCSettings:
    """[`ILCSettings`][ilc.openloop.ILCSettings] for `env`: its dt, its torque limit as the penalty's u_max, the preset `name`.

    Parameters
    ----------
    env : gym.Env
        A rip-gym env.
    name : str
        A preset of `PRESETS`; its fields override the env's (``"paper"`` sets
        u_max = 0.45 N·m, the paper's).
    **changes
        Other fields of the settings (e.g. ``basis``), applied last.

    Raises
    ------
    ValueError
        For an unknown preset, if the horizon is not a whole number of the env's
        samples, or if a field is invalid.
    """
    base = env.unwrapped
    return ILCSettings(**{"dt": base.dt, "u_max": base.torque_limit, **preset(name)[0], **changes})


def learn_on(
    env: gym.Env,
    seed: int = 0,
    options: LearningOptions | None = None,
    settings: ILCSettings | None = None,
    **learn_kwargs: Any,
) -> LearningRun:
    """[`learn`][ilc.learning.learn] with trials on the configuration of `env` ([`env_config`][ilc.learning.env_config]).

    Parameters
    ----------
    env : gym.Env
        The env whose configuration the trials run on (it is not stepped).
    seed : int
        The run's seed; the same seed gives the same trials and learned input.
    options : LearningOptions or None
    settings : ILCSettings or None
        None: [`settings_for`][ilc.learning.settings_for] `env`.
    **learn_kwargs
        ``path``, ``resume``, ``progress``, ``on_trial`` of [`learn`][ilc.learning.learn].
    """
    settings = settings or settings_for(env)
    return learn(settings, options, env_config(env), seed, **learn_kwargs)
