"""Layer 5: metrics of episodes, the same for every policy (controllers and stable-baselines3 models).

[`evaluate`][rip_gym.evaluation.evaluate.evaluate] runs seeded episodes ([`rip_gym.evaluation.episodes`][]: episode j
resets the env with ``seed + j``, one at a time or in batches) and reports
per-episode and aggregate metrics. The same seeds give the same numbers, except the
compute times.

Metrics of an episode, from the true state sampled every ``dt`` (t_0 = 0 the reset):

swung up (and held)
    The pendulum is within ``tolerance`` of upright, |wrap(θ2 − π/2)| < tolerance
    (default 0.2 rad), at every sample from some time t_up to the episode's last
    sample, and that held interval lasts at least ``min_hold`` (default 0.5 s, so
    that a pendulum passing through the top as the episode ends does not count).
time to swing up
    t_up, the first sample of that held interval; None if not swung up.
max |u|, ∫u² dt
    Of the applied (saturated) torque; the torque is held over each sample, so the
    integral is exactly ``dt Σ u_k²`` (N²·m²·s).
compute time
    Wall time of each ``policy.predict`` call (µs): median and 99th percentile.
return
    The sum of the env's rewards.
balance fraction, handovers
    For policies with a ``mode`` ([`HybridPolicy`][rip_gym.policies.hybrid.HybridPolicy]):
    the fraction of samples in ``"balance"`` and the number of mode changes.
estimate's error
    For a policy fed an estimator (``estimator=``): the RMS over the samples of
    ‖(θ̇1, θ̇2) − their estimates‖ (rad/s), in the swing-up (|wrap(θ2 − π/2)| ≥
    `CAPTURE_ANGLE`) and within the capture region (< `CAPTURE_ANGLE`);
    None where the episode has no such sample.
estimator restarts
    For a policy fed an estimator: the samples at which the estimator started again from
    its reading because its estimate had stopped being finite (``restarts``, shown when > 0).
runaway
    Whether the env's runaway guard ended the episode (a true speed beyond ±100 rad/s,
    an angle beyond ±1e8 rad, or a state not finite); the aggregate counts them
    (``runaways``).
"""

from __future__ import annotations

import itertools
import json
import math
import os
import pathlib
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

import numpy as np
from tqdm import tqdm

from rip_gym.checks import episode_seeds
from rip_gym.envs.make import make_env
from rip_gym.evaluation.episodes import EpisodeResult, record
from rip_gym.files import atomic_open
from rip_gym.model.angles import wrap
from rip_gym.policies.hybrid import BALANCE, DEFAULT_CAPTURE

__all__ = [
    "CAPTURE_ANGLE",
    "MIN_HOLD",
    "TOLERANCE",
    "aggregate_metrics",
    "compute_time_stats",
    "control_effort",
    "episode_metrics",
    "evaluate",
    "format_report",
    "held_from",
    "max_abs_torque",
    "mode_stats",
    "pooled_rms",
    "save_json",
    "swing_up_time",
    "upright_error",
    "velocity_errors",
]

#: Pendulum angle error (rad) within which it counts as upright.
TOLERANCE = 0.2
#: Shortest held interval (s) that counts as swung up.
MIN_HOLD = 0.5
#: Pendulum angle error (rad) within which an estimate's error counts as the capture region's:
#: the balancer's hand-over angle.
CAPTURE_ANGLE = DEFAULT_CAPTURE.angle


def upright_error(states: np.ndarray) -> np.ndarray:
    """|wrap(θ2 − π/2)| (rad) of each state row (…, 4)."""
    return np.abs(wrap(np.asarray(states, dtype=float)[..., 1] - np.pi / 2))


def held_from(inside: np.ndarray) -> int | None:
    """Index of the first sample of the final run of True that reaches the end, or None.

    >>> held_from(np.array([True, False, True, True]))
    2
    """
    inside = np.asarray(inside, dtype=bool)
    if inside.size == 0 or not inside[-1]:
        return None
    outside = np.flatnonzero(~inside)
    return int(outside[-1]) + 1 if outside.size else 0


def swing_up_time(
    times: np.ndarray, states: np.ndarray, tolerance: float = TOLERANCE, min_hold: float = MIN_HOLD
) -> float | None:
    """Time (s) from which the pendulum stays upright to the end; None if it does not.

    Parameters
    ----------
    times : (n,) ndarray
        Sample times (s).
    states : (n, 4) ndarray
        (θ1, θ2, θ̇1, θ̇2) at those times.
    tolerance : float
        Upright means |wrap(θ2 − π/2)| < tolerance (rad).
    min_hold : float
        The held interval, from its first sample to the last, must last this long (s).
    """
    start = held_from(upright_error(states) < tolerance)
    if start is None or times[-1] - times[start] < min_hold - 1e-9:  # 1e-9: k·dt rounding
        return None
    return float(times[start])


def control_effort(torques: np.ndarray, dt: float) -> float:
    """∫u² dt (N²·m²·s) of a torque held over each sample: ``dt Σ u_k²``."""
    u = np.asarray(torques, dtype=float)
    return float(dt * np.sum(u * u))


def max_abs_torque(torques: np.ndarray) -> float:
    """Largest |u| (N·m); 0 for an empty sequence."""
    u = np.asarray(torques, dtype=float)
    return float(np.max(np.abs(u))) if u.size else 0.0


def compute_time_stats(seconds: np.ndarray) -> tuple[float, float]:
    """(median, 99th percentile) of compute times given in s, returned in µs."""
    us = np.asarray(seconds, dtype=float) * 1e6
    if us.size == 0:
        return math.nan, math.nan
    return float(np.median(us)), float(np.percentile(us, 99))


def mode_stats(modes: Sequence[str]) -> tuple[float, int]:
    """(fraction of samples in ``"balance"``, number of mode changes)."""
    if not modes:
        return math.nan, 0
    changes = sum(a != b for a, b in itertools.pairwise(modes))
    return sum(m == BALANCE for m in modes) / len(modes), int(changes)


def episode_metrics(
    result: EpisodeResult, tolerance: float = TOLERANCE, min_hold: float = MIN_HOLD
) -> dict[str, Any]:
    """The metrics of one episode (see the module's docstring), as a JSON-able dict."""
    t_up = swing_up_time(result.times, result.states, tolerance, min_hold)
    median, p99 = compute_time_stats(result.compute_times)
    metrics = {
        "seed": result.seed,
        "steps": len(result.torques),
        "swung_up": t_up is not None,
        "swing_up_time": t_up,
        "max_abs_torque": max_abs_torque(result.torques),
        "control_effort": control_effort(result.torques, result.dt),
        "return": float(np.sum(result.rewards)),
        "compute_median_us": median,
        "compute_p99_us": p99,
        "terminated": result.terminated,
        "runaway": result.runaway,
    }
    if result.modes is not None:
        metrics["balance_fraction"], metrics["handovers"] = mode_stats(result.modes)
    if result.estimates is not None:
        metrics["velocity_error_swing"], metrics["velocity_error_capture"] = velocity_errors(result)
        metrics["estimator_restarts"] = result.restarts
    return metrics


def velocity_errors(result: EpisodeResult) -> tuple[float | None, float | None]:
    """RMS of the rates' estimation error (rad/s) in the swing-up and within the capture region.

    Raises
    ------
    ValueError
        If the episode has no estimates.
    """
    if result.estimates is None:
        raise ValueError("the episode has no estimates: its policy was not fed an estimator")
    truth = result.states[: len(result.estimates)]
    error = result.estimates[:, 2:] - truth[:, 2:]
    squared = error[:, 0] * error[:, 0] + error[:, 1] * error[:, 1]
    inside = np.abs(upright_error(truth)) < CAPTURE_ANGLE

    def rms(mask: np.ndarray) -> float | None:
        return float(np.sqrt(np.mean(squared[mask]))) if mask.any() else None

    return rms(~inside), rms(inside)


def aggregate_metrics(episodes: Sequence[Mapping[str, Any]], compute_times: np.ndarray) -> dict[str, Any]:
    """Aggregate of per-episode metrics; compute times pooled over all steps (s).

    Swing-up times are averaged over the episodes that swung up (None if none did).
    """
    n = len(episodes)
    times = [e["swing_up_time"] for e in episodes if e["swung_up"]]
    returns = np.array([e["return"] for e in episodes], dtype=float)
    median, p99 = compute_time_stats(compute_times)
    out = {
        "episodes": n,
        "swung_up": len(times),
        "swung_up_rate": len(times) / n if n else math.nan,
        "runaways": sum(bool(e["runaway"]) for e in episodes),
        "swing_up_time_mean": float(np.mean(times)) if times else None,
        "swing_up_time_max": float(np.max(times)) if times else None,
        "max_abs_torque": max((e["max_abs_torque"] for e in episodes), default=math.nan),
        "control_effort_mean": float(np.mean([e["control_effort"] for e in episodes])) if n else math.nan,
        "return_mean": float(returns.mean()) if n else math.nan,
        "return_std": float(returns.std()) if n else math.nan,
        "compute_median_us": median,
        "compute_p99_us": p99,
    }
    if n and all("balance_fraction" in e for e in episodes):
        out["balance_fraction_mean"] = float(np.mean([e["balance_fraction"] for e in episodes]))
    if n and all("estimator_restarts" in e for e in episodes):
        out["estimator_restarts"] = sum(e["estimator_restarts"] for e in episodes)
    for key in ("velocity_error_swing", "velocity_error_capture"):
        pooled = pooled_rms(e.get(key) for e in episodes)
        if pooled is not None:
            out[key] = pooled
    return out


def pooled_rms(values: Iterable[float | None]) -> float | None:
    """The RMS of the episodes' RMS `values` (those not None); None if there is none."""
    present = [v for v in values if v is not None]
    return float(np.sqrt(np.mean(np.square(present)))) if present else None


def evaluate(
    policy: str | Callable[..., Any],
    env_kwargs: Mapping[str, Any] | None = None,
    episodes: int | Sequence[int] = 10,
    seed: int = 0,
    policy_kwargs: Mapping[str, Any] | None = None,
    tolerance: float = TOLERANCE,
    min_hold: float = MIN_HOLD,
    progress: bool | None = None,
    batch: int | None = None,
) -> dict[str, Any]:
    """Run seeded episodes of a policy and report the metrics.

    Parameters
    ----------
    policy : str or callable
        A registered policy name (``rip_gym.policies.registry``) or a factory
        ``(env, **policy_kwargs) -> policy``. It is built once and reset by each
        episode's first ``predict``.
    env_kwargs : mapping or None
        Keyword arguments of ``gym.make`` (incl. ``max_episode_steps``).
    episodes : int or sequence of int
        Number of episodes, episode j reset with seed ``seed + j``; or the seeds themselves.
    seed : int
        Seed of the first episode of a number of them.
    policy_kwargs : mapping or None
        Keyword arguments of the policy's entry point or factory.
    tolerance, min_hold : float
        Definition of swung up (rad, s); see the module's docstring.
    progress : bool or None
        Progress bar over episodes; None shows it only on a terminal.
    batch : int or None
        Episodes run at once on the native vector env, for a batched policy
        ([`rip_gym.evaluation.episodes.batch_size`][]): None picks it, 1 runs them one
        at a time; the metrics are the same but for the compute times.

    Returns
    -------
    dict
        ``{"policy", "policy_kwargs", "policy_info", "env", "seed", "settings",
        "episodes": [per-episode metrics], "aggregate": {...}}``, JSON-able (NaN where a
        metric has no value); ``policy_info`` is the policy's ``info`` dict, if it has
        one (e.g. ``learning_trials`` of ``ilc``), else empty.

    Raises
    ------
    ValueError
        For an unknown policy name (listing the allowed ones), bad env settings or
        episodes ([`rip_gym.checks.episode_seeds`][]).
    """
    from rip_gym.policies.registry import make_policy

    seeds = episode_seeds(episodes, seed)
    env_kwargs, policy_kwargs = dict(env_kwargs or {}), dict(policy_kwargs or {})
    env = make_env((), **env_kwargs)
    try:
        if isinstance(policy, str):
            agent, name = make_policy(policy, env, **policy_kwargs), policy
        else:
            agent, name = policy(env, **policy_kwargs), getattr(policy, "__name__", repr(policy))
        rows, compute = [], []
        disable = None if progress is None else not progress
        with tqdm(total=len(seeds), desc=f"evaluate {name}", unit="episode", disable=disable) as bar:
            for group in record(env, env_kwargs, agent, seeds, batch):
                for result in group:
                    rows.append({"episode": len(rows), **episode_metrics(result, tolerance, min_hold)})
                    compute.append(result.compute_times)
                bar.update(len(group))
    finally:
        env.close()
    return {
        "policy": name,
        "policy_kwargs": policy_kwargs,
        "policy_info": dict(getattr(agent, "info", None) or {}),  # e.g. ILC's learning trials
        "env": env_kwargs,
        "seed": seeds[0],
        "settings": {"tolerance": tolerance, "min_hold": min_hold},
        "episodes": rows,
        "aggregate": aggregate_metrics(rows, np.concatenate(compute)),
    }


_COLUMNS = (  # (header, key, format)
    ("episode", "episode", "{}"),
    ("seed", "seed", "{}"),
    ("swung up", "swung_up", "{}"),
    ("t_up s", "swing_up_time", "{:.3f}"),
    ("max|u| N·m", "max_abs_torque", "{:.3f}"),
    ("∫u²dt", "control_effort", "{:.4f}"),
    ("return", "return", "{:.2f}"),
    ("median µs", "compute_median_us", "{:.1f}"),
    ("p99 µs", "compute_p99_us", "{:.1f}"),
    ("balance", "balance_fraction", "{:.0%}"),
    ("v err swing", "velocity_error_swing", "{:.3f}"),
    ("v err capture", "velocity_error_capture", "{:.3f}"),
    ("restarts", "estimator_restarts", "{}"),
    ("runaway", "runaway", "{}"),
)


def format_report(report: Mapping[str, Any]) -> str:
    """The per-episode and aggregate metrics of [`evaluate`][rip_gym.evaluation.evaluate.evaluate] as a text table."""
    agg = report["aggregate"]
    summary = {
        "episode": "all",
        "seed": "",
        "swung_up": f"{agg['swung_up']}/{agg['episodes']} ({agg['swung_up_rate']:.0%})",
        "swing_up_time": agg["swing_up_time_mean"],
        "max_abs_torque": agg["max_abs_torque"],
        "control_effort": agg["control_effort_mean"],
        "return": agg["return_mean"],
        "compute_median_us": agg["compute_median_us"],
        "compute_p99_us": agg["compute_p99_us"],
        "balance_fraction": agg.get("balance_fraction_mean"),
        "velocity_error_swing": agg.get("velocity_error_swing"),
        "velocity_error_capture": agg.get("velocity_error_capture"),
        "estimator_restarts": agg.get("estimator_restarts"),
        "runaway": f"{agg['runaways']}/{agg['episodes']}",
    }
    # The hybrids' balance mode, an estimator's errors (rad/s RMS), its restarts and runaways if there were any.
    estimated = any("velocity_error_swing" in e for e in report["episodes"])
    shown = {"balance_fraction": "balance_fraction_mean" in agg, "runaway": agg["runaways"] > 0,
             "velocity_error_swing": estimated, "velocity_error_capture": estimated,
             "estimator_restarts": agg.get("estimator_restarts", 0) > 0}  # fmt: skip
    columns = [c for c in _COLUMNS if shown.get(c[1], True)]
    table = [[header for header, _, _ in columns]]
    for row in [*report["episodes"], summary]:
        table.append([_cell(row.get(key), fmt) for _, key, fmt in columns])
    widths = [max(len(r[i]) for r in table) for i in range(len(columns))]
    lines = ["  ".join(cell.rjust(w) for cell, w in zip(r, widths)) for r in table]
    lines.insert(1, "  ".join("-" * w for w in widths))
    lines.insert(len(lines) - 1, lines[1])
    return "\n".join(lines)


def _cell(value: Any, fmt: str) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    if isinstance(value, (bool, str)):
        return str(value)
    return fmt.format(value)


def save_json(data: Any, path: str | os.PathLike[str]) -> pathlib.Path:
    """Write `data` as JSON atomically (``rip_gym.files.atomic_open``: temp file + ``os.replace``).

    A reader never sees a half-written file, and an interrupted write leaves any
    previous file intact. NaN is written as null, so that the file is strict JSON.
    """
    text = json.dumps(_nan_to_none(data), indent=2, allow_nan=False, default=repr) + "\n"
    with atomic_open(path) as f:
        f.write(text.encode("utf-8"))
    return pathlib.Path(path)


def _nan_to_none(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {str(k): _nan_to_none(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_nan_to_none(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
