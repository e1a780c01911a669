"""Layer 5: the robustness suite, ``rip-gym robustness``: controllers scored on sweeps of one factor each.

A criterion sweeps one factor of the env over levels (the model criterion sweeps each of
ten parameters over its own levels) while every controller keeps its nominal model: a
policy builds its model from its own parameters, never from the env's. Each (criterion,
level) is a scenario of [`rip_gym.evaluation.compare.compare`][], run over the seeds
(the repetitions: the episodes' reset seeds, so each starts from its own small offset
from hanging at rest), so the suite has compare's cache (it resumes), progress bar,
worker pool or Ray, and batched episodes; levels that are the nominal env run once.

rip-gym's scores are built like DFKI's robustness leaderboard's (double_pendulum,
``src/python/double_pendulum/analysis/benchmark_scores.py``) but for every criterion: a
level counts when more than half of its repetitions succeed; a criterion's score is the
fraction of its levels that count, the model criterion's the fraction of all its
(parameter, level) cells; the overall score is the mean of the criteria's scores
([`scores`][rip_gym.evaluation.robustness.scores]). ``protocol="dfki"`` runs DFKI's six criteria as their code defines
them instead (`DFKI_CRITERIA`): each with DFKI's repetitions and rule (the majority for
the two noises only, the share of runs for the others), the overall score the mean of
the six, DFKI's measurement delay, response factor, torque noise before the limit,
velocity noise on the true state and random perturbations. Success is
``"held"``, rip-gym's swung up and held to the end ([`rip_gym.evaluation.evaluate`][]),
or ``"final"``, DFKI's rule on the final state alone ([`final_success`][rip_gym.evaluation.robustness.final_success]).

Each model-based policy also has a row told the level's actuator (`told_specs`,
``nmpc+actuator``: ``actuator="env"``), run on the levels with a delay or a lag; its other
cells are its blind row's, which a policy told an all-zero actuator is, bit for bit.

The compute budget is measured, not simulated: its levels are budgets, fractions of
dt, and a level counts when the policy's 99th-percentile step time, measured on the
nominal env one episode at a time (as a real-time controller runs) in this process after
the sweeps, fits in it. It depends on the machine and its load, so it is measured on every
run (not cached) and stands beside the overall score, not in it; the rest of the table is
the same bit for bit for the same seeds.

The criteria, their factors and ranges are `CRITERIA` (and `DFKI_CRITERIA`);
``describe(criterion)`` says them in a line.
"""

from __future__ import annotations

import csv
import dataclasses
import functools
import io
import json
import math
import os
import pathlib
import textwrap
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from rip_gym.envs.make import merged
from rip_gym.evaluation import evaluate as ev
from rip_gym.evaluation.compare import (
    NOMINAL,
    OK,
    check_scenario,
    compare,
    new_figure,
    problem_lines,
    save_figure,
    write_text,
)
from rip_gym.model.actuator import ACTUATOR_KEYS, TORQUE_LIMIT
from rip_gym.model.angles import wrap
from rip_gym.model.elementary import exp, log
from rip_gym.model.params import get_params
from rip_gym.policies.registry import check_policy_arguments, parse_policy_specs
from rip_gym.sim.sensors import DEFAULT_WASHOUT_CUTOFF

__all__ = [
    "COMPUTE_SCENARIO",
    "CRITERIA",
    "CURVE_SPREAD",
    "DEFAULT_OUT",
    "DEFAULT_POLICIES",
    "DFKI_CRITERIA",
    "DFKI_NOISE_REPETITIONS",
    "DFKI_OUT",
    "DFKI_PERTURBATIONS",
    "DFKI_PERTURBATION_EPISODE",
    "DFKI_PERTURBATION_RUNS",
    "DFKI_TORQUE_LIMIT",
    "DFKI_TORQUE_SCALE",
    "EPISODE",
    "FINAL_ANGLE",
    "FINAL_RATE",
    "LEVELS",
    "PROTOCOLS",
    "PROTOCOL_SUCCESS",
    "QUICK_DFKI_RUNS",
    "QUICK_LEVELS",
    "REPETITIONS",
    "SUCCESS_RULES",
    "Cell",
    "Criterion",
    "Sweep",
    "chosen_criteria",
    "criterion_score",
    "describe",
    "final_success",
    "format_leaderboard",
    "level_counts",
    "measurement_delay_periods",
    "load_leaderboard",
    "plan",
    "robustness",
    "scores",
    "told_specs",
    "write_figures",
    "write_leaderboard",
]

DEFAULT_OUT = "results/robustness"
#: Where ``--protocol dfki`` writes by default (its tasks are not rip-gym's: a cache of their own).
DFKI_OUT = "results/robustness-dfki"
#: ``--quick`` under DFKI's protocol: at most this many runs a level (their noises' 10, and
#: 10 of their 50 perturbation runs).
QUICK_DFKI_RUNS = 10
#: The shipped controllers (``excite``, ``zero``, ``td3`` without a shipped model and the
#: older ``nmpc-alone-washout`` are left out; name them in ``policies`` to add them).
DEFAULT_POLICIES = ("energy", "lqr", "nmpc", "nmpc-alone", "nmpc-robust", "ilc", "sac", "ppo")
#: The end of the label of a row told the level's actuator (``actuator="env"``): ``nmpc+actuator``.
TOLD_SUFFIX = "+actuator"
#: The env keywords that give a level an actuator to tell (a level without them gives an
#: all-zero one: the told policy is the blind one, bit for bit, and its cells are the blind's).
_ACTUATING = (*ACTUATOR_KEYS, "actuator", "randomize")
#: Levels of each sweep, as DFKI's N_var; ``--quick`` takes 5 (a subset of the 21).
LEVELS, QUICK_LEVELS = 21, 5
#: Repetitions (reset seeds 0 … 2) of every level; ``--quick`` takes 1.
REPETITIONS = 3
SUCCESS_RULES = ("held", "final")
#: DFKI's final-state rule (their leaderboard's eps = [0.35, 0.35, 1.0, 1.0] on the final
#: (θ1, θ2, θ̇1, θ̇2), check_only_final_state=True): pendulum within 0.35 rad of upright,
#: both joints slower than 1 rad/s. The arm's angle is not checked: a Furuta arm has no
#: goal angle, every one is an equilibrium.
FINAL_ANGLE, FINAL_RATE = 0.35, 1.0
#: The episode (s) every scenario keeps: the registered 1000 steps of 5 ms.
EPISODE = 5.0
#: The scenario of the measured compute times: the nominal env, one episode at a time.
COMPUTE_SCENARIO = "compute-budget"

_NOMINAL = get_params("default").as_dict()
_NOMINAL_DT = 0.005
# The pendulum joint's Coulomb friction is 0 in the model: where a criterion scales it,
# this stands in as its unit, an eighth of the arm's Fc1 (0.008 N·m).
_FC2_UNIT = 0.001
# Pushes: Gaussian pulses of σ = 50 ms (DFKI's 0.05-0.1 s), one a second on average on
# either joint (DFKI push both), from 2 s on, after every shipped controller's swing-up; the
# peak is swept. A push on the arm, against the motor's 0.45 N·m, is harmless up to 0.3 N·m;
# on the pendulum (its largest gravity torque is 0.022 N·m) one of 0.03 N·m already fells
# some, so the episodes that fail are those with a pendulum push.
_PUSHES = {"rate": 1.0, "width": 0.05, "joint": "either", "after": 2.0}


# --- criteria ----------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Sweep:
    """One factor over levels from `low` to `high`.

    Attributes
    ----------
    name : str
        The factor (``"m1"``, ``"velocity_noise"``).
    unit : str
        What a level is (``"× nominal"``, ``"rad/s std"``), for the curves' axes.
    low, high : float
        The first and last levels.
    env : callable or None
        ``env(level)``: the env keywords of a level (``{}`` for the nominal env); None
        for a measured criterion.
    geometric : bool
        Levels equally spaced in ratio rather than in difference.
    integer : bool
        Levels rounded to integers (encoder counts).
    """

    name: str
    unit: str
    low: float
    high: float
    env: Callable[[float], dict[str, Any]] | None
    geometric: bool = False
    integer: bool = False

    def levels(self, count: int) -> list[float]:
        """`count` levels from `low` to `high`; those of a smaller count that divides
        ``LEVELS - 1`` are among them, bit for bit (each level is the same fraction)."""
        fractions = [k / (count - 1) for k in range(count)] if count > 1 else [0.0]
        if self.geometric:
            # exp and log of rip_gym.model.elementary, not pow: a level's last bit must not move with the CPU
            ratio = log(self.high / self.low)
            ends = {0.0: self.low, 1.0: self.high}  # exactly, where exp(log) would round
            values = [ends.get(f, self.low * exp(f * ratio)) for f in fractions]
        else:
            values = [self.low + (self.high - self.low) * f for f in fractions]
        return [round(v) if self.integer else v for v in values]


@dataclasses.dataclass(frozen=True)
class Criterion:
    """A criterion of the suite: one sweep, or several whose cells are pooled (the model).

    Attributes
    ----------
    name : str
        Its name on the command line and in the table.
    source : str
        ``"DFKI"`` (their leaderboard's six) or ``"rip-gym"`` (where a Furuta rig differs).
    sweeps : tuple of Sweep
    measured : bool
        Scored from measured compute times (machine dependent), not from simulated successes.
    repetitions : int or None
        Episodes of each level (reset seeds from the run's first on); None: the run's seeds.
    majority : bool
        A level counts when more than half of its repetitions succeed, and the score is
        the fraction of levels that count; False: the score is the fraction of all its
        episodes that succeed (DFKI's rule but for the two noises).
    levels : int or None
        Levels of each sweep whatever the run asks (1: a single cell); None: the run's.
    """

    name: str
    source: str
    sweeps: tuple[Sweep, ...]
    measured: bool = False
    repetitions: int | None = None
    majority: bool = True
    levels: int | None = None


def _params_env(scales: Mapping[str, float], level: float) -> dict[str, Any]:
    """The plant with each parameter of `scales` set to ``scale * level``; {} if that is the nominal."""
    values = {name: scale * level for name, scale in scales.items()}
    return {} if all(values[n] == _NOMINAL[n] for n in values) else {"params": values}


def _keyword_env(name: str, off: float, level: float) -> dict[str, Any]:
    """The env keyword `name` at `level`; {} where `level` is the env's default `off`."""
    return {} if level == off else {name: level}


def _dt_env(level: float) -> dict[str, Any]:
    """A control period of `level` s over the same 5 s episode."""
    return {} if level == _NOMINAL_DT else {"dt": level, "max_episode_steps": round(EPISODE / level)}


def _pushes_env(level: float) -> dict[str, Any]:
    """Pushes of peak `level` N·m (`_PUSHES` otherwise); {} for none."""
    return {"pushes": {**_PUSHES, "peak": level}} if level else {}


def _relative(name: str, *fields: str) -> Sweep:
    """Parameters `fields` (default: `name`) scaled together over ±25 % of nominal."""
    scales = {f: _NOMINAL[f] for f in fields or (name,)}
    return Sweep(name, "× nominal", 0.75, 1.25, functools.partial(_params_env, scales))


def _absolute(name: str, unit: str, high: float) -> Sweep:
    """Parameter `name` set to 0 … `high` (friction: 0 nominal for Fc2, so not a ratio)."""
    return Sweep(name, unit, 0.0, high, functools.partial(_params_env, {name: 1.0}))


def _keyword(name: str, unit: str, low: float, high: float, off: float = 0.0, **spacing: bool) -> Sweep:
    return Sweep(name, unit, low, high, functools.partial(_keyword_env, name, off), **spacing)


#: The criteria in the table's order: DFKI's six, then rip-gym's own. Ranges were chosen
#: by trying a few levels with the shipped controllers, so that a sweep goes from every
#: controller succeeding to most failing (see the README's "Robustness").
CRITERIA: tuple[Criterion, ...] = (
    Criterion("model", "DFKI", (
        _relative("m1"), _relative("lc1"), _relative("I33_1"),
        _absolute("Fv1", "N·m·s/rad", 3 * _NOMINAL["Fv1"]), _absolute("Fc1", "N·m", 3 * _NOMINAL["Fc1"]),
        _relative("m2"), _relative("lc2"), _relative("I2", "I11_2", "I22_2", "I33_2", "I23_2"),
        _absolute("Fv2", "N·m·s/rad", 3 * _NOMINAL["Fv2"]), _absolute("Fc2", "N·m", 3 * _FC2_UNIT),
    )),
    Criterion("velocity-noise", "DFKI", (_keyword("velocity_noise", "rad/s std", 0.0, 10.0),)),
    Criterion("torque-noise", "DFKI", (_keyword("torque_noise", "N·m std", 0.0, 0.5),)),
    Criterion("torque-response", "DFKI", (_keyword("torque_lag", "s", 0.0, 0.05),)),
    Criterion("time-delay", "DFKI", (_keyword("action_delay", "s", 0.0, 0.04),)),
    Criterion("perturbations", "DFKI", (Sweep("push_peak", "N·m", 0.0, 0.2, _pushes_env),)),
    Criterion("encoder-counts", "rip-gym", (
        _keyword("encoder_counts", "counts/turn", 256, 4096, off=1024, geometric=True, integer=True),
    )),
    Criterion("washout-cutoff", "rip-gym", (
        _keyword("washout_cutoff", "rad/s", 2.0, 2000.0, off=DEFAULT_WASHOUT_CUTOFF, geometric=True),
    )),
    Criterion("control-period", "rip-gym", (Sweep("dt", "s", 0.003, 0.008, _dt_env),)),
    Criterion("coulomb-friction", "rip-gym", (
        Sweep("Fc_scale", f"× (Fc1 {_NOMINAL['Fc1']:g}, Fc2 {_FC2_UNIT:g} N·m)", 0.0, 10.0,
              functools.partial(_params_env, {"Fc1": _NOMINAL["Fc1"], "Fc2": _FC2_UNIT})),
    )),
    Criterion("compute-budget", "rip-gym", (Sweep("budget", "× dt", 0.01, 1.0, None, geometric=True),),
              measured=True),
)  # fmt: skip

# --- DFKI's protocol ---------------------------------------------------------------------

#: DFKI's motor limit (N·m) in their robustness benchmarks, and the ratio by which
#: ``--protocol dfki`` scales each of their torque-valued ranges (torque noise, friction,
#: perturbation peaks) to our 0.45 N·m motor: the same share of the limit.
DFKI_TORQUE_LIMIT = 6.0
DFKI_TORQUE_SCALE = TORQUE_LIMIT / DFKI_TORQUE_LIMIT
#: DFKI's repetitions of a level of the two noise criteria (``benchmark.py``) and its
#: perturbation runs (``benchmark_controller.py``).
DFKI_NOISE_REPETITIONS, DFKI_PERTURBATION_RUNS = 10, 50
#: The perturbation runs' episode (s): DFKI's 10 s (6 centres 1 s apart need 7 s or more).
DFKI_PERTURBATION_EPISODE = 10.0
#: DFKI's perturbations: 3 full Gaussians a joint, centres at least 1 s apart, σ 0.05–0.1 s,
#: |peak| 0.5–5 N·m (scaled by `DFKI_TORQUE_SCALE`), signs random.
DFKI_PERTURBATIONS = {
    "count": 3, "spacing": 1.0, "width": [0.05, 0.1], "duration": DFKI_PERTURBATION_EPISODE,
    "peak": [0.5 * DFKI_TORQUE_SCALE, 5.0 * DFKI_TORQUE_SCALE],
}  # fmt: skip


def measurement_delay_periods(delay: float, dt: float = _NOMINAL_DT) -> int:
    """The periods by which DFKI's measurement delay of `delay` s makes the state old:
    ``int(delay/dt)``, its ``n_delay = int(delay/dt) + 1`` less the current sample."""
    return int(delay / dt)


def _measurement_delay_env(level: float) -> dict[str, Any]:
    """DFKI's measurement delay of `level` s as ``sensor_delay``: the observation whole
    periods old, the first one until then (DFKI: x0); {} for none."""
    periods = measurement_delay_periods(level)
    return {"sensor_delay": periods * _NOMINAL_DT} if periods else {}


def _true_velocity_noise_env(level: float) -> dict[str, Any]:
    """DFKI's velocity noise: `level` rad/s std on the true velocities (no estimator)."""
    return {"velocity_estimator": "exact", **({"velocity_noise": level} if level else {})}


def _command_noise_env(level: float) -> dict[str, Any]:
    """DFKI's torque noise: `level` N·m std on the command before the limit; {} for none."""
    return {"torque_noise_mode": "command", "torque_noise": level} if level else {}


def _perturbations_env(level: float) -> dict[str, Any]:
    """DFKI's random perturbations over a 10 s episode (`level` is their peak's upper end)."""
    perturbations = {**DFKI_PERTURBATIONS, "peak": [DFKI_PERTURBATIONS["peak"][0], level]}
    steps = round(DFKI_PERTURBATION_EPISODE / _NOMINAL_DT)
    return {"perturbations": perturbations, "max_episode_steps": steps}


def _signed(name: str, unit: str, high: float) -> Sweep:
    """Parameter `name` from −`high` to `high`, absolute, as DFKI sweeps friction."""
    return Sweep(name, unit, -high, high, functools.partial(_params_env, {name: 1.0}))


_T = DFKI_TORQUE_SCALE
#: DFKI's six criteria as their robustness v2 benchmark runs them (``--protocol dfki``), on
#: our plant, in their order. The model's parameters are their counterparts: m1r1 and
#: m2r2 as lc1 and lc2 at the masses held, I1 as I33_1, I2 as link 2's inertia tensor
#: scaled together, b as Fv and cf as Fc (their absolute ranges, negative included, scaled
#: by `DFKI_TORQUE_SCALE`); their motor inertia Ir has none.
DFKI_CRITERIA: tuple[Criterion, ...] = (
    Criterion("model", "DFKI", (
        _relative("lc1"), _relative("I33_1"),
        _signed("Fv1", "N·m·s/rad", 0.1 * _T), _signed("Fc1", "N·m", 0.2 * _T),
        _relative("lc2"), _relative("m2"), _relative("I2", "I11_2", "I22_2", "I33_2", "I23_2"),
        _signed("Fv2", "N·m·s/rad", 0.1 * _T), _signed("Fc2", "N·m", 0.2 * _T),
    ), repetitions=1, majority=False),
    Criterion("velocity-noise", "DFKI", (
        Sweep("velocity_noise", "rad/s std on the true velocities", 0.0, 0.5, _true_velocity_noise_env),
    ), repetitions=DFKI_NOISE_REPETITIONS),
    Criterion("torque-noise", "DFKI", (
        Sweep("torque_noise", "N·m std before the limit", 0.0, 1.1 * _T, _command_noise_env),
    ), repetitions=DFKI_NOISE_REPETITIONS),
    Criterion("torque-response", "DFKI", (
        Sweep("torque_response", "factor k", 0.1, 2.0,
              functools.partial(_keyword_env, "torque_response", None)),
    ), repetitions=1, majority=False),
    Criterion("time-delay", "DFKI", (
        Sweep("measurement_delay", "s, whole periods", 0.0, 0.04, _measurement_delay_env),
    ), repetitions=1, majority=False),
    Criterion("perturbations", "DFKI", (
        Sweep("perturbation_peak", "N·m, the |peak|'s upper end", 5.0 * _T, 5.0 * _T, _perturbations_env),
    ), repetitions=DFKI_PERTURBATION_RUNS, majority=False, levels=1),
)  # fmt: skip
#: The suites of ``--protocol``: rip-gym's ten criteria and the compute budget, or DFKI's six.
PROTOCOLS = {"rip-gym": CRITERIA, "dfki": DFKI_CRITERIA}
#: Each protocol's success rule.
PROTOCOL_SUCCESS = {"rip-gym": "held", "dfki": "final"}


def describe(criterion: Criterion) -> str:
    """What `criterion` sweeps, in a line: ``velocity-noise: velocity_noise 0–10 rad/s std``,
    and how it repeats and scores where it says so itself."""
    ranges = ", ".join(
        f"{s.name} {s.low:g}{'' if s.low == s.high else f'–{s.high:g}'} {s.unit}" for s in criterion.sweeps
    )
    if criterion.repetitions is not None:
        runs = f"{criterion.repetitions} run{'s' * (criterion.repetitions > 1)}"
        where = f"{criterion.levels} level of {runs}" if criterion.levels else f"{runs} a level"
        rule = (
            "a level counts on their majority" if criterion.majority else "scored as the share that succeed"
        )
        ranges += f" ({where}, {rule})"
    return f"{criterion.name} ({criterion.source}): {ranges}"


def chosen_criteria(names: Sequence[str] | None, protocol: str = "rip-gym") -> list[Criterion]:
    """The criteria of `protocol` named (all for None), in the table's order.

    Raises
    ------
    ValueError
        For an unknown protocol, an unknown name or none, listing the allowed ones.
    """
    if protocol not in PROTOCOLS:
        raise ValueError(f"unknown protocol {protocol!r}; allowed: {', '.join(PROTOCOLS)}")
    suite = PROTOCOLS[protocol]
    if names is None:
        return list(suite)
    allowed = [c.name for c in suite]
    unknown = [n for n in names if n not in allowed]
    if unknown:
        raise ValueError(f"unknown criteria {unknown}; allowed: {', '.join(allowed)}")
    if not names:
        raise ValueError(f"no criteria given; allowed: {', '.join(allowed)}")
    return [c for c in suite if c.name in names]


# --- cells and their scenarios -----------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Cell:
    """One level of one sweep of a criterion, run as `scenario` (None: a measured criterion),
    scored on its first `repetitions` episodes (None: all the run's seeds)."""

    criterion: str
    sweep: str
    level: float
    scenario: str | None
    repetitions: int | None = None


def plan(criteria: Sequence[Criterion], levels: int) -> tuple[list[Cell], dict[str, dict[str, Any]]]:
    """The cells of `criteria` at `levels` levels each (a criterion's own `levels` where it
    has one), and the scenarios that run them.

    Cells whose env keywords are the same share one scenario (``"nominal"`` for the
    nominal env: the zero level of every noise, the ×1 of a mass), so it runs once.
    """
    cells, scenarios, names = [], {}, {}
    for criterion in criteria:
        for sweep in criterion.sweeps:
            for level in sweep.levels(criterion.levels or levels):
                if sweep.env is None:
                    cells.append(Cell(criterion.name, sweep.name, level, None))
                    continue
                env = sweep.env(level)
                key = json.dumps(env, sort_keys=True)
                name = names.setdefault(key, NOMINAL if not env else f"{sweep.name}={level:.6g}")
                scenarios[name] = env
                cells.append(Cell(criterion.name, sweep.name, level, name, criterion.repetitions))
    return cells, scenarios


# --- scores ------------------------------------------------------------------------------


def final_success(state: Sequence[float]) -> bool:
    """DFKI's rule on a final state (θ1, θ2, θ̇1, θ̇2): |wrap(θ2 − π/2)| < `FINAL_ANGLE`
    and |θ̇1|, |θ̇2| < `FINAL_RATE`."""
    _, th2, dth1, dth2 = (float(v) for v in state)
    return abs(wrap(th2 - math.pi / 2)) < FINAL_ANGLE and abs(dth1) < FINAL_RATE and abs(dth2) < FINAL_RATE


def level_counts(successes: Sequence[bool]) -> bool:
    """Whether a level counts: more than half of its repetitions succeed (DFKI: mean > 0.5)."""
    return 2 * sum(map(bool, successes)) > len(successes)


def criterion_score(cells: Sequence[Sequence[bool] | None], majority: bool = True) -> float | None:
    """The fraction of `cells` (each its repetitions' successes) that count; None if one is
    missing (its task did not run). For the model criterion these are all its (parameter,
    level) cells, as DFKI's model score pools them. Without the `majority` rule: the
    fraction of all the cells' episodes that succeed (DFKI's model, responsiveness, delay
    and perturbation scores)."""
    if not cells or any(c is None for c in cells):
        return None
    if not majority:
        runs = [bool(ok) for c in cells for ok in c]  # type: ignore[union-attr]
        return sum(runs) / len(runs) if runs else None
    return sum(level_counts(c) for c in cells) / len(cells)  # type: ignore[arg-type]


def scores(
    cells: Mapping[str, Sequence[Sequence[bool] | None]],
    overall: Sequence[str],
    majority: Mapping[str, bool] | None = None,
) -> dict[str, float | None]:
    """Each criterion's score ([`criterion_score`][rip_gym.evaluation.robustness.criterion_score] of its cells, with the rule
    `majority` names for it, default the majority rule) and ``"overall"``, the mean of the
    scores of the criteria `overall` names (None if one is None)."""
    rules = majority or {}
    out = {name: criterion_score(c, rules.get(name, True)) for name, c in cells.items()}
    counted = [out[name] for name in overall]
    out["overall"] = None if not counted or None in counted else float(np.mean(counted))
    return out


def _successes(result: Mapping[str, Any] | None, rule: str, first: int | None = None) -> list[bool] | None:
    """The successes of a task's episodes (its `first` ones; None: all) under `rule`; None if
    it did not run."""
    if result is None or result["status"] != OK:
        return None
    episodes = result["episodes"][:first]
    if rule == "held":
        return [bool(e["swung_up"]) for e in episodes]
    return [final_success(e["final_state"]) for e in episodes]


def _fits(timing: Mapping[str, Any] | None, budget: float) -> list[bool] | None:
    """Whether the measured p99 step time of `timing` fits in `budget` × dt; None if it did not run."""
    if timing is None or timing["status"] != OK:
        return None
    return [timing["aggregate"]["compute_p99_over_dt"] <= budget]


# --- the suite ---------------------------------------------------------------------------


def told_specs(policies: Sequence[str]) -> dict[str, str]:
    """The told rows of `policies`: ``{label: spec}`` for each policy whose entry point takes
    ``actuator`` and that is not told one already, the spec told the env's own
    (``{"nmpc+actuator": "nmpc:actuator=env"}``), in the order of `policies`."""
    told = {}
    for spec in parse_policy_specs(policies):
        if "actuator" in spec.kwargs:
            continue
        try:
            check_policy_arguments(spec.name, {**spec.kwargs, "actuator": "env"})
        except (ValueError, ImportError):  # not a model-based policy, or not installed here
            continue
        told[spec.text + TOLD_SUFFIX] = f"{spec.text}:actuator=env"
    return told


def _actuating(kwargs: Mapping[str, Any]) -> bool:
    """Whether a level's env keywords give it an actuator to tell."""
    return any(kwargs.get(key) for key in _ACTUATING)


def robustness(
    policies: Sequence[str] = DEFAULT_POLICIES,
    criteria: Sequence[str] | None = None,
    levels: int = LEVELS,
    seeds: Sequence[int] = tuple(range(REPETITIONS)),
    success: str | None = None,
    workers: int = 2,
    out: str | os.PathLike[str] | None = DEFAULT_OUT,
    progress: bool | None = None,
    fresh: bool = False,
    backend: str = "local",
    address: str | None = None,
    env: Mapping[str, Any] | None = None,
    protocol: str = "rip-gym",
    max_repetitions: int | None = None,
    told: bool = True,
) -> dict[str, Any]:
    """Run the suite: every policy at every level of every criterion, over the same seeds.

    Each model-based policy also has a row told the level's actuator (`told_specs`:
    ``nmpc+actuator``, ``actuator="env"``) beside its blind one: it runs the levels that have an
    actuator (a delay, a lag), and its other cells are the blind row's, which it is bit for bit
    there (told an all-zero actuator, a policy is the untold one).

    Parameters
    ----------
    policies : sequence of str
        Policy specs (``nmpc``, ``nmpc:release=0.5``; see [`compare`][rip_gym.evaluation.compare.compare]).
    criteria : sequence of str or None
        Names of the protocol's criteria (None: all).
    levels : int
        Levels of each sweep (>= 2).
    seeds : sequence of int
        The repetitions of every level: the episodes' reset seeds. A criterion with its own
        `repetitions` (DFKI's) takes that many seeds from the first of them on.
    success : {"held", "final"} or None
        rip-gym's rule (swung up and held to the end) or DFKI's ([`final_success`][rip_gym.evaluation.robustness.final_success]);
        None: the protocol's (`PROTOCOL_SUCCESS`).
    workers, out, progress, fresh, backend, address
        As for [`compare`][rip_gym.evaluation.compare.compare] (``out``'s ``cache/`` keeps every task; None: no cache).
    env : mapping or None
        Env keywords under every level's ([`rip_gym.envs.make.merged`][]: a level sets
        what it sweeps), the compute budget's env included; None: the default env.
    protocol : {"rip-gym", "dfki"}
        The suite (`PROTOCOLS`): rip-gym's criteria (`CRITERIA`), or DFKI's six as their
        benchmark defines them (`DFKI_CRITERIA`).
    max_repetitions : int or None
        At most this many runs a level of a criterion with its own repetitions (a quick
        run of DFKI's); None: theirs.
    told : bool
        Whether to add the told rows (none where no chosen level has an actuator).

    Returns
    -------
    dict
        The leaderboard ([`write_leaderboard`][rip_gym.evaluation.robustness.write_leaderboard] writes it): ``"settings"``,
        ``"criteria"`` (each with its sweeps and levels), ``"rows"`` (per policy, each
        criterion's score, ``"overall"`` and the measured ``"compute_p99_over_dt"``),
        ``"curves"`` (per policy, criterion and sweep: the success rate at each level,
        None where it did not run) and ``"results"`` (compare's, of every task).

    Raises
    ------
    ValueError
        For an unknown protocol, criterion, success rule or policy (or argument),
        ``levels < 2``, a level the env refuses, or what [`compare`][rip_gym.evaluation.compare.compare] refuses; all before
        anything runs.
    """
    chosen = chosen_criteria(criteria, protocol)
    success = PROTOCOL_SUCCESS[protocol] if success is None else success
    whole = isinstance(max_repetitions, int) and not isinstance(max_repetitions, bool)
    if max_repetitions is not None and not (whole and max_repetitions >= 1):
        raise ValueError(f"max_repetitions must be None or an integer >= 1, got {max_repetitions!r}")
    if success not in SUCCESS_RULES:
        raise ValueError(f"unknown success rule {success!r}; allowed: {', '.join(SUCCESS_RULES)}")
    if isinstance(levels, bool) or not isinstance(levels, int) or levels < 2:
        raise ValueError(f"levels must be an integer >= 2 (a sweep's two ends), got {levels!r}")
    parse_policy_specs(policies)
    cells, levels_env = plan(chosen, levels)
    scenarios = {name: merged(env or {}, level_env) for name, level_env in levels_env.items()}
    for name, kwargs in scenarios.items():  # an env keyword this rip-gym lacks fails here, not in a worker
        check_scenario(name, kwargs)
    cells = [dataclasses.replace(c, repetitions=len(_runs(c, seeds, max_repetitions))) if c.repetitions else c
             for c in cells]  # fmt: skip
    told_rows = told_specs(policies) if told and any(map(_actuating, scenarios.values())) else {}
    label_of = {spec: label for label, spec in told_rows.items()}
    results = []
    for runs, group in _by_runs(cells, scenarios, seeds, max_repetitions).items():
        results += compare(policies, group, list(runs), workers, out, progress, fresh, backend=backend,
                           address=address)  # fmt: skip
        acting = {name: kwargs for name, kwargs in group.items() if _actuating(kwargs)}
        if told_rows and acting:
            results += [{**r, "policy": label_of[r["policy"]]} for r in compare(
                list(told_rows.values()), acting, list(runs), workers, out, progress, fresh, backend=backend,
                address=address)]  # fmt: skip
    timings = _timings(policies, seeds, progress, env or {}) if any(c.measured for c in chosen) else []
    blind = {label: label.removesuffix(TOLD_SUFFIX) for label in told_rows}
    board = _board(chosen, levels, cells, results, timings, success, blind)
    board["settings"].update(
        seeds=list(seeds), policies=list(policies), env=dict(env or {}), protocol=protocol, told=list(told_rows)
    )
    return board


def _runs(cell: Cell, seeds: Sequence[int], cap: int | None) -> tuple[int, ...]:
    """The reset seeds of `cell`'s episodes: the run's, or its criterion's own count of them
    (at most `cap`) from the run's first seed on."""
    if cell.repetitions is None:
        return tuple(seeds)
    count = cell.repetitions if cap is None else min(cell.repetitions, cap)
    return tuple(range(seeds[0], seeds[0] + count))


def _by_runs(
    cells: Sequence[Cell], scenarios: Mapping[str, dict[str, Any]], seeds: Sequence[int], cap: int | None
) -> dict[tuple[int, ...], dict[str, dict[str, Any]]]:
    """The scenarios grouped by the seeds they run: each scenario the longest its cells ask
    (a cell scores the first of them), so a scenario shared by criteria runs once."""
    wanted: dict[str, tuple[int, ...]] = {}
    for cell in cells:
        if cell.scenario is not None:
            runs = _runs(cell, seeds, cap)
            if len(runs) > len(wanted.get(cell.scenario, ())):
                wanted[cell.scenario] = runs
    groups: dict[tuple[int, ...], dict[str, dict[str, Any]]] = {}
    for name, runs in wanted.items():
        groups.setdefault(runs, {})[name] = scenarios[name]
    return groups


def _timings(
    policies: Sequence[str], seeds: Sequence[int], progress: bool | None, env: Mapping[str, Any]
) -> list[dict[str, Any]]:
    """The compute times of a real-time controller: one rig, one episode at a time, the
    policies one after another in this process, so that no task of ours competes for a
    core; measured afresh every run (not cached), as they are the machine's now."""
    scenario = {COMPUTE_SCENARIO: dict(env)}
    return compare(policies, scenario, seeds, workers=1, out=None, progress=progress, batch=1)


def _board(
    chosen: Sequence[Criterion],
    levels: int,
    cells: Sequence[Cell],
    results: Sequence[Mapping[str, Any]],
    timings: Sequence[Mapping[str, Any]],
    success: str,
    blind: Mapping[str, str] | None = None,
) -> dict[str, Any]:
    """The leaderboard of [`robustness`][rip_gym.evaluation.robustness.robustness] from the tasks' results; a told row
    (`blind`: its label → the blind row's) takes the blind row's task where it ran none."""
    blind = blind or {}
    by_task = {(r["policy"], r["scenario"]): r for r in results}
    for label, of in blind.items():
        by_task.update({(label, s): r for (p, s), r in list(by_task.items()) if p == of and (label, s) not in by_task})
    timing = {r["policy"]: r for r in timings}
    timing.update({label: timing[of] for label, of in blind.items() if of in timing})
    told_of = {of: label for label, of in blind.items()}
    labels = [row for p in dict.fromkeys(r["policy"] for r in [*results, *timings]) if p not in blind
              for row in (p, told_of.get(p)) if row is not None]  # fmt: skip
    counted = [c.name for c in chosen if not c.measured]
    majority = {c.name: c.majority for c in chosen}
    rows, curves = [], {}
    for label in labels:
        outcome = {
            cell: _fits(timing.get(label), cell.level) if cell.scenario is None
            else _successes(by_task.get((label, cell.scenario)), success, cell.repetitions)
            for cell in cells
        }  # fmt: skip
        pooled = {c.name: [outcome[cell] for cell in cells if cell.criterion == c.name] for c in chosen}
        measured = timing.get(label)
        p99 = measured["aggregate"]["compute_p99_over_dt"] if measured and measured["status"] == OK else None
        rows.append({"policy": label, **scores(pooled, counted, majority), "compute_p99_over_dt": p99})
        curves[label] = _curves(chosen, cells, outcome)
    return {
        "settings": {"success": success, "levels": levels, "tolerance": ev.TOLERANCE, "min_hold": ev.MIN_HOLD,
                     "final_angle": FINAL_ANGLE, "final_rate": FINAL_RATE},
        "criteria": [_criterion_json(c, levels) for c in chosen],
        "rows": rows,
        "curves": curves,
        "results": [*results, *timings],
    }  # fmt: skip


def _curves(
    chosen: Sequence[Criterion], cells: Sequence[Cell], outcome: Mapping[Cell, list[bool] | None]
) -> dict[str, dict[str, list[float | None]]]:
    """Per criterion and sweep, the success rate at each level (None where it did not run)."""
    return {
        c.name: {
            s.name: [None if outcome[cell] is None else float(np.mean(outcome[cell]))
                     for cell in cells if (cell.criterion, cell.sweep) == (c.name, s.name)]
            for s in c.sweeps
        }
        for c in chosen
    }  # fmt: skip


def _criterion_json(criterion: Criterion, levels: int) -> dict[str, Any]:
    count = criterion.levels or levels
    sweeps = [{"name": s.name, "unit": s.unit, "geometric": s.geometric, "levels": s.levels(count)}
              for s in criterion.sweeps]  # fmt: skip
    return {"name": criterion.name, "source": criterion.source, "measured": criterion.measured,
            "description": describe(criterion), "sweeps": sweeps, "repetitions": criterion.repetitions,
            "majority": criterion.majority}  # fmt: skip


# --- output ------------------------------------------------------------------------------


def _columns(board: Mapping[str, Any]) -> list[str]:
    """The score columns: overall first (on screen beside the policy however many criteria
    follow), the simulated criteria, then the measured ones."""
    criteria = board["criteria"]
    return (
        ["overall"]
        + [c["name"] for c in criteria if not c["measured"]]
        + [c["name"] for c in criteria if c["measured"]]
    )


def _score_cell(value: float | None) -> str:
    return "-" if value is None else f"{value:.3f}"


def format_leaderboard(board: Mapping[str, Any]) -> str:
    """The leaderboard as a Markdown table (a row per policy, a column per criterion and
    the overall score), what it means below it, and the tasks that did not run."""
    columns = _columns(board)
    measured = {c["name"] for c in board["criteria"] if c["measured"]}
    header = [f"{name} †" if name in measured else name for name in columns]
    lines = ["| policy | " + " | ".join(header) + " |", "|---|" + "---:|" * len(columns)]
    lines += [
        f"| {r['policy']} | " + " | ".join(_score_cell(r[c]) for c in columns) + " |" for r in board["rows"]
    ]
    return "\n".join([*lines, "", *_notes(board, measured), *problem_lines(board["results"])])


def _notes(board: Mapping[str, Any], measured: set[str]) -> list[str]:
    settings = board["settings"]
    seeds = settings["seeds"]
    rule = (
        f"swung up and held to the end (|wrap(θ2 − π/2)| < {settings['tolerance']:g} rad, "
        f">= {settings['min_hold']:g} s)"
        if settings["success"] == "held"
        else f"DFKI's final-state rule (|wrap(θ2 − π/2)| < {settings['final_angle']:g} rad, "
        f"|θ̇1|, |θ̇2| < {settings['final_rate']:g} rad/s at the end; the arm's angle is not checked, "
        "as DFKI's eps checks joint 1's: a Furuta arm has no goal angle)"
    )  # fmt: skip
    episodes = sum(len(r.get("episodes", ())) for r in board["results"])
    if settings.get("protocol", "rip-gym") == "dfki":
        score = (
            f"Score, DFKI's (benchmark_scores.py): the two noises, the fraction of their "
            f"{settings['levels']} levels at which more than half of the repetitions succeed; the "
            "others, the fraction of their runs that succeed (model: one run a (parameter, level) "
            f"cell); overall: the mean of the six. Reset seeds from {seeds[0]} on."
        )
    else:
        score = (
            f"Score: the fraction of a criterion's {settings['levels']} levels (model: of all its "
            f"(parameter, level) cells) at which more than half of {len(seeds)} repetitions (reset seeds "
            f"{', '.join(map(str, seeds))}) succeed; overall: the mean of the simulated criteria."
        )
    notes = [
        f"{score} Success: {rule}. {episodes} episodes.",
        "",
        *[f"- {c['description']}" for c in board["criteria"]],
    ]
    if measured:
        notes += [
            "",
            (
                "† measured, machine dependent, not in overall: a level (a budget, a fraction of dt) counts "
                "when the policy's p99 step time, one episode at a time on the nominal env, fits in it."
            ),
        ]
    return notes


def _csv_text(board: Mapping[str, Any]) -> str:
    columns = [*_columns(board), "compute_p99_over_dt"]
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(["policy", *columns])
    for r in board["rows"]:
        writer.writerow([r["policy"], *("" if r[c] is None else r[c] for c in columns)])
    return buffer.getvalue()


def write_leaderboard(board: Mapping[str, Any], out: str | os.PathLike[str]) -> dict[str, pathlib.Path]:
    """Write ``leaderboard.md``, ``.csv``, ``.json``, ``curves.png`` and ``scores.png`` into
    `out`, each atomically; the tasks' results stay in ``out/cache``.

    Returns
    -------
    dict
        ``{"table", "csv", "json", "curves", "scores"}`` → path.
    """
    out = pathlib.Path(out)
    summary = {k: v for k, v in board.items() if k != "results"}
    return {
        "table": write_text(format_leaderboard(board) + "\n", out / "leaderboard.md"),
        "csv": write_text(_csv_text(board), out / "leaderboard.csv"),
        "json": ev.save_json(summary, out / "leaderboard.json"),
        **write_figures(board, out),
    }


def write_figures(board: Mapping[str, Any], out: str | os.PathLike[str]) -> dict[str, pathlib.Path]:
    """Write ``curves.png`` and ``scores.png`` of `board` (a leaderboard, or its
    ``leaderboard.json`` read back by [`load_leaderboard`][rip_gym.evaluation.robustness.load_leaderboard]) into `out`, each atomically.

    Returns
    -------
    dict
        ``{"curves", "scores"}`` → path.
    """
    out = pathlib.Path(out)
    return {
        "curves": save_figure(_curves_figure(board), out / "curves.png"),
        "scores": save_figure(_scores_figure(board), out / "scores.png"),
    }


def load_leaderboard(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The leaderboard saved by [`write_leaderboard`][rip_gym.evaluation.robustness.write_leaderboard] as ``leaderboard.json`` (all but
    the tasks' results), for [`write_figures`][rip_gym.evaluation.robustness.write_figures] to draw again without a run.

    Raises
    ------
    OSError
        If `path` cannot be read.
    ValueError
        If there is none at `path`, or it is not a saved leaderboard, naming what it lacks.
    """
    try:
        board = json.loads(pathlib.Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ValueError(f"no saved leaderboard at {path}: a run of rip-gym robustness writes one") from None
    except json.JSONDecodeError as err:
        raise ValueError(f"{path} is not a saved leaderboard (not JSON: {err})") from None
    if not isinstance(board, dict):
        raise ValueError(f"{path} is not a saved leaderboard: not a JSON object")
    missing = [key for key in ("settings", "criteria", "rows", "curves") if key not in board]
    if missing:
        raise ValueError(f"{path} is not a saved leaderboard: it lacks {', '.join(missing)}")
    return board


#: Vertical offset (percentage points) between two controllers' lines in curves.png: at
#: 0 % or 100 %, most of them, they would hide one another.
CURVE_SPREAD = 2.5
_MARKERS = "os^vD<>pXh*P"


def _curves_figure(board: Mapping[str, Any]) -> Any:
    """A subplot per sweep: success rate (%) against the level, a line per policy, each
    with its own marker and offset by `CURVE_SPREAD` from the next."""
    from matplotlib.ticker import NullFormatter

    panels = [(c, s) for c in board["criteria"] for s in c["sweeps"]]
    columns = min(4, len(panels))
    rows = math.ceil(len(panels) / columns)
    # 2.8 in a panel at 100 dpi: four panels and the legend in 1280 px
    fig, axes = new_figure((2.8 * columns + 1.6, 2.4 * rows), rows, columns)
    axes = np.atleast_1d(axes).ravel()  # one panel comes back as a lone Axes
    labels = list(board["curves"])
    shifts = {label: (k - (len(labels) - 1) / 2) * CURVE_SPREAD for k, label in enumerate(labels)}
    margin = 5 + CURVE_SPREAD * len(labels) / 2
    # a told row in its blind row's colour, dashed, with its own marker
    blind = list(dict.fromkeys(label.removesuffix(TOLD_SUFFIX) for label in labels))
    colours = {label: f"C{blind.index(label.removesuffix(TOLD_SUFFIX)) % 10}" for label in labels}
    for ax, (criterion, sweep) in zip(axes, panels):
        for k, label in enumerate(labels):
            rates = board["curves"][label][criterion["name"]][sweep["name"]]
            shifted = [math.nan if v is None else 100 * v + shifts[label] for v in rates]
            ax.plot(sweep["levels"], shifted, marker=_MARKERS[k % len(_MARKERS)], markersize=3.5, linewidth=1.0,
                    color=colours[label], linestyle="--" if label.endswith(TOLD_SUFFIX) else "-", label=label)  # fmt: skip
        if sweep["geometric"]:
            ax.set_xscale("log")
            # labels at the decades only: within one decade, the minor ones overlap
            ax.xaxis.set_minor_formatter(NullFormatter())
        else:  # Fv2's 0.00005 steps as × 1e-4: five labels of 7 digits overlap in a panel
            ax.ticklabel_format(axis="x", style="sci", scilimits=(-3, 4))
            ax.xaxis.get_offset_text().set_fontsize("x-small")
        title = (
            criterion["name"] if len(criterion["sweeps"]) == 1 else f"{criterion['name']}: {sweep['name']}"
        )
        ax.set_title(title, fontsize="small")
        ax.set_xlabel(f"{sweep['name']} ({sweep['unit']})", fontsize="x-small")
        ax.set_ylim(-margin, 100 + margin)
        ax.set_yticks([0, 25, 50, 75, 100])
        ax.tick_params(labelsize="x-small")
        ax.grid(True, linewidth=0.4, alpha=0.5)
    for ax in axes[len(panels) :]:
        ax.set_visible(False)
    axes[0].set_ylabel("success (%)", fontsize="x-small")
    handles, names = axes[0].get_legend_handles_labels()
    if handles:
        title = f"each line {CURVE_SPREAD:g} points\nabove the one before,\nso that equal\nones show"
        fig.legend(handles, names, fontsize="small", loc="outside right upper", title=title,
                   title_fontsize="x-small")  # fmt: skip
    return fig


def _scores_figure(board: Mapping[str, Any]) -> Any:
    """A heatmap of the scores: a row per policy, a column per score of the table (overall
    first, the measured ones marked †), the score written in each cell."""
    columns = _columns(board)
    measured = {c["name"] for c in board["criteria"] if c["measured"]}
    policies = [r["policy"] for r in board["rows"]]
    values = [[math.nan if r[c] is None else r[c] for c in columns] for r in board["rows"]]
    grid = np.array(values, dtype=float).reshape(len(policies), len(columns))
    # 0.85 in a column and 0.4 a row at 100 dpi: 13 columns fit in 1280 px at full size
    width = 2.0 + 0.85 * len(columns)
    fig, ax = new_figure((width, 1.6 + 0.4 * max(len(policies), 1)))
    ax.imshow(np.ma.masked_invalid(grid), cmap=_score_colours(), vmin=0.0, vmax=1.0, aspect="auto")
    for (i, j), value in np.ndenumerate(grid):
        ax.text(j, i, _score_cell(None if math.isnan(value) else value), ha="center", va="center")
    ax.set_xticks(range(len(columns)), [f"{n} †" if n in measured else n for n in columns],
                  rotation=30, ha="left", rotation_mode="anchor")  # fmt: skip
    ax.xaxis.tick_top()
    ax.set_yticks(range(len(policies)), policies)
    ax.tick_params(length=0)
    # white rules set overall and the measured columns apart from the simulated criteria
    for edge in (0.5, len(columns) - len(measured) - 0.5):
        if 0 < edge < len(columns) - 1:
            ax.axvline(edge, color="white", linewidth=4)
    ax.set_xlabel(
        _fill(
            f"robustness scores (success: {board['settings']['success']}): the fraction of a criterion's "
            "levels that count" + ("; † measured, not in overall" if measured else ""),
            width,
        )
    )
    return fig


def _fill(text: str, inches: float) -> str:
    """`text` broken into lines that fit a figure `inches` wide (about 12 characters an inch
    of matplotlib's default font at 10 pt)."""
    return textwrap.fill(text, max(20, int(12 * inches)))


def _score_colours() -> Any:
    """Light red (0) through yellow to green (1): black text reads on all of it (a contrast
    of 8.6 at the red end, 8.8 at the green)."""
    from matplotlib.colors import LinearSegmentedColormap

    return LinearSegmentedColormap.from_list("scores", ["#f08a7a", "#fee08b", "#5dbb63"])
