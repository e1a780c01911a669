"""Layer 5: policies compared across scenarios: ``rip-gym compare``.

A scenario is a named set of env keyword arguments (``rip_gym/evaluation/scenarios.toml``, or a
user's TOML file of the same form: one table per scenario). Every policy runs the
same seeded episodes in every scenario (episode j of a scenario resets with
``seed + j``, as in [`rip_gym.evaluation.evaluate.evaluate`][]), so the same seeds give the
same table, compute times excepted.

A policy is named by a spec, its name with the arguments of its entry point
(``nmpc:release=0.5``; [`rip_gym.policies.registry.parse_policy_spec`][]), so that
variants of one controller stand side by side; every spec is checked before anything
runs. Each (policy, scenario) pair is one task, run in a worker process with all its
seeds, so that a policy's model or gains are built once per task. A policy that
cannot be built here (a missing model file: ``PolicyUnavailable``; a missing package:
``ImportError``) is reported as skipped, any other error as failed, each with the
reason, rather than stopping the comparison.

Metrics are those of [`rip_gym.evaluation.evaluate`][] (the count of episodes the env's
runaway guard ended among them, in a column and a line below the table, not as
warnings), plus the fraction of time balanced,
[`upright_fraction`][rip_gym.evaluation.compare.upright_fraction], computed from the true states for every policy (hybrid
policies also report their own ``"balance"``-mode fraction, which counts time in
the balancer, not time upright), and the 99th-percentile compute time as a share of
the control period ``dt``, the budget of a real-time controller.

Output, in ``--out``: ``table.md`` (also printed), ``results.csv``,
``results.json``, ``success.png`` (success rate per scenario) and
``trajectories.png`` (the pendulum's angle from upright in the first seed of the nominal
scenario, a panel per policy);
``cache/`` keeps each task's result, keyed on everything that decides it (the env
keywords, the seeds, the metrics' settings, the policy's arguments and its [`policy_fingerprint`][rip_gym.evaluation.compare.policy_fingerprint]:
rip-gym's version and source, the source of the policy's package, the model files it
loads), so that an interrupted or extended comparison reruns only what is missing
and a changed policy or model is run again (``--fresh`` ignores the cache).

What a task prints (ILC's learning line, a policy's warnings) is kept in its result's
``output`` (in ``results.json``), not printed through the progress bar.

Ctrl-C or SIGTERM stops the workers at once (they ignore Ctrl-C themselves and die
with their parent, even one killed by SIGKILL) and keeps every finished task in the
cache.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import hashlib
import importlib.util
import io
import json
import math
import os
import pathlib
import pickle
import re
import sys
import traceback
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
from tqdm import tqdm

from rip_gym.envs.make import make_env
from rip_gym.evaluation import evaluate as ev
from rip_gym.evaluation.episodes import record
from rip_gym.files import atomic_open
from rip_gym.jobs import run_jobs
from rip_gym.model.angles import wrap
from rip_gym.policies.base import PolicyUnavailable
from rip_gym.policies.registry import (
    entry_point,
    load_entry_point,
    make_policy,
    parse_policy_spec,
    parse_policy_specs,
    policy_names,
    registrations,
    restore,
)
from rip_gym.sim.plant import VELOCITY_BOUND
from rip_gym.sim.simulator import ANGLE_RANGE

__all__ = [
    "DEFAULT_OUT",
    "NOMINAL",
    "NOT_BY_DEFAULT",
    "SCENARIOS_FILE",
    "Task",
    "bar_figure",
    "compare",
    "default_policies",
    "format_table",
    "load_scenarios",
    "new_figure",
    "plot_success",
    "plot_trajectories",
    "policy_fingerprint",
    "problem_lines",
    "run_task",
    "save_figure",
    "success_figure",
    "trajectories_figure",
    "upright_fraction",
    "write_outputs",
    "write_text",
]

#: The scenarios shipped with the package.
SCENARIOS_FILE = pathlib.Path(__file__).with_name("scenarios.toml")
DEFAULT_OUT = "results/compare"
#: Registered controllers a comparison runs only when named: ``td3`` ships no model (train one
#: with ``rip-gym train td3``, then name it: ``--policies energy,...,td3:path=results/train/td3/model.zip``).
NOT_BY_DEFAULT = ("td3",)
#: The scenario whose first episode is plotted per policy.
NOMINAL = "nominal"
# Part of the cache key: bump it when a change alters the results of the same settings.
_CACHE_VERSION = 4

OK, SKIPPED, FAILED = "ok", "skipped", "failed"


# --- scenarios ---------------------------------------------------------------------------


def _toml() -> Any:
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        try:
            import tomli as tomllib
        except ModuleNotFoundError:
            raise ImportError(
                "reading scenario files needs Python >= 3.11 (tomllib) or the tomli package (pip install tomli)"
            ) from None
    return tomllib


def load_scenarios(path: str | os.PathLike[str] | None = None) -> dict[str, dict[str, Any]]:
    """The scenarios of a TOML file: ``{name: env keyword arguments}``, checked.

    Parameters
    ----------
    path : path or None
        A TOML file with one table per scenario (see ``rip_gym/evaluation/scenarios.toml``);
        None for the shipped scenarios.

    Raises
    ------
    ValueError
        If the file is not TOML, has no scenarios, or a scenario is not a table or
        does not build an env (an unknown keyword, a bad value); the message names
        the file and the scenario.
    ImportError
        On Python 3.10 without ``tomli``.
    """
    path = pathlib.Path(SCENARIOS_FILE if path is None else path)
    toml = _toml()
    try:
        data = toml.loads(path.read_text(encoding="utf-8"))
    except toml.TOMLDecodeError as err:
        raise ValueError(f"scenario file {path}: not valid TOML: {err}") from None
    if not data:
        raise ValueError(f"scenario file {path} has no scenarios (one [table] of env keywords each)")
    for name, kwargs in data.items():
        if not isinstance(kwargs, dict):  # ValueError, as for any bad scenario (exit code 2)
            raise ValueError(  # noqa: TRY004
                f"scenario file {path}: scenario {name!r} must be a table of env keywords, got {kwargs!r}"
            )
        check_scenario(name, kwargs, source=path)
    return data


def check_scenario(name: str, env_kwargs: Mapping[str, Any], source: Any = None) -> None:
    """Raise ValueError naming the scenario (and `source`) if `env_kwargs` do not build an env.

    The env is built here, once, so that a misspelt key or bad value fails before
    any worker starts, with the scenario's name rather than a worker's traceback.
    """

    try:
        make_env(**env_kwargs).close()
    except (ValueError, TypeError) as err:
        where = f"scenario file {source}: " if source is not None else ""
        raise ValueError(f"{where}scenario {name!r}: {err}") from None


def default_policies() -> list[str]:
    """The policies of a comparison that names none: every registered controller
    ([`policy_names`][rip_gym.policies.registry.policy_names]) but those of `NOT_BY_DEFAULT`."""
    return [name for name in policy_names(controllers=True) if name not in NOT_BY_DEFAULT]


# --- one task: a policy in a scenario over all seeds --------------------------------------


def upright_fraction(states: np.ndarray, tolerance: float = ev.TOLERANCE) -> float:
    """Fraction of the samples with the pendulum within `tolerance` (rad) of upright.

    Parameters
    ----------
    states : (n, 4) ndarray
        (θ1, θ2, θ̇1, θ̇2) sampled every dt; θ2 may be unwrapped.
    tolerance : float
        Upright means |wrap(θ2 − π/2)| < tolerance, as in [`rip_gym.evaluation.evaluate`][].

    Returns
    -------
    float
        In [0, 1]; NaN for no samples. The samples are equally spaced, so this is
        the fraction of the episode's time.
    """
    inside = ev.upright_error(states) < tolerance
    return float(inside.mean()) if inside.size else math.nan


@dataclasses.dataclass(frozen=True)
class Task:
    """One policy in one scenario, over all seeds.

    Attributes
    ----------
    policy : str
        A policy spec: a registered name, with the arguments of its entry point if any
        (``nmpc:release=0.5``).
    scenario : str
        The scenario's name.
    env : dict
        Its env keyword arguments (``gym.make``'s, incl. ``max_episode_steps``).
    seeds : tuple of int
        The episodes' reset seeds.
    fingerprint : str
        [`policy_fingerprint`][rip_gym.evaluation.compare.policy_fingerprint] of the policy, so a changed policy misses the cache.
    """

    policy: str
    scenario: str
    env: dict[str, Any]
    seeds: tuple[int, ...]
    fingerprint: str = ""

    def settings(self) -> dict[str, Any]:
        """Everything the result depends on (the cache key's input)."""
        return {
            "version": _CACHE_VERSION,
            "policy": self.policy,
            "policy_kwargs": parse_policy_spec(self.policy).kwargs,
            "fingerprint": self.fingerprint,
            "env": self.env,
            "seeds": list(self.seeds),
            "tolerance": ev.TOLERANCE,
            "min_hold": ev.MIN_HOLD,
        }

    def key(self) -> str:
        """A file name for the cached result, unique to the settings."""
        digest = hashlib.sha256(
            json.dumps(self.settings(), sort_keys=True, default=repr).encode()
        ).hexdigest()
        stem = re.sub(r"[^\w.-]", "_", f"{self.policy}--{self.scenario}")
        return f"{stem}--{digest[:16]}.json"


def run_task(task: Task, batch: int | None = None) -> dict[str, Any]:
    """Run all episodes of a task (`batch` of them at once: [`rip_gym.evaluation.episodes.record`][]);
    the result is JSON-able.

    Returns
    -------
    dict
        ``{"policy", "scenario", "env", "seeds", "status", "reason", "output"}`` and, when
        ``status`` is ``"ok"``: ``"policy_info"`` (the policy's ``info``, if any),
        ``"dt"``, ``"episodes"`` (per-episode metrics), ``"aggregate"`` and
        ``"trajectory"`` (``{"seed", "t", "theta2"}`` of the first episode). ``"skipped"``:
        the policy cannot be built here (``PolicyUnavailable``, ``ImportError``);
        ``"failed"``: any other error. ``reason`` says why (None if ok), for a failure
        with where it was raised. ``output`` is what the task printed to stdout and
        stderr (ILC's learning line, a policy's warnings), kept here rather than printed
        through the comparison's progress bar.
    """
    output = io.StringIO()
    with contextlib.redirect_stdout(output), contextlib.redirect_stderr(output):
        result = _run_task(task, batch)
    return {**result, "output": output.getvalue()}


def _run_task(task: Task, batch: int | None) -> dict[str, Any]:
    head = {"policy": task.policy, "scenario": task.scenario, "env": task.env, "seeds": list(task.seeds)}
    env = make_env(**task.env)
    try:
        try:
            spec = parse_policy_spec(task.policy)
            agent = make_policy(spec.name, env, **spec.kwargs)
            body = _run_episodes(env, task, agent, batch)
        except (PolicyUnavailable, ImportError) as err:  # not here: a missing model file or package
            return {**head, "status": SKIPPED, "reason": f"{type(err).__name__}: {err}"}
        except Exception as err:  # noqa: BLE001 -- one broken policy must not lose the others' results
            return {**head, "status": FAILED, "reason": _failure(err)}
    finally:
        env.close()
    # e.g. ILC's learning trials, as rip_gym.evaluation.evaluate.evaluate reports them
    info = dict(getattr(agent, "info", None) or {})
    return {**head, "status": OK, "reason": None, "policy_info": info, **body}


def _failure(err: BaseException) -> str:
    """The error and the innermost frame that raised it, one line."""
    frame = traceback.extract_tb(err.__traceback__)[-1]
    return f"{type(err).__name__}: {err} (at {frame.filename}:{frame.lineno}, in {frame.name})"


def _sources(module: str) -> list[pathlib.Path]:
    """The Python files of the top-level package (or the single module) that holds `module`."""
    top = module.split(".")[0]
    loaded = sys.modules.get(top)
    if loaded is not None:
        places = list(getattr(loaded, "__path__", [])) or [getattr(loaded, "__file__", None)]
    else:
        spec = importlib.util.find_spec(top)
        places = (list(spec.submodule_search_locations or []) or [spec.origin]) if spec else []
    files: list[pathlib.Path] = []
    for place in filter(None, places):
        place = pathlib.Path(place)
        files += sorted(place.rglob("*.py")) if place.is_dir() else [place]
    return files


def policy_fingerprint(name: str) -> str:
    """SHA-256 of what decides a policy's results besides the env and the seeds.

    That is rip-gym's version and source code, the source of the package its entry
    point lives in (``nmpc``, a plugin's, a script's), and the files its factory names
    in a ``data_files`` attribute (the shipped models).

    Raises
    ------
    ValueError
        For an unknown policy name.
    """
    import rip_gym

    entry = entry_point(name)
    module = entry.partition(":")[0] if isinstance(entry, str) else getattr(entry, "__module__", "")
    try:
        factory = load_entry_point(entry) if isinstance(entry, str) else entry
    except ImportError:  # the task will be skipped; its code cannot have changed
        factory = None
    digest = hashlib.sha256(f"rip-gym {rip_gym.__version__}\n{entry!r}\n".encode())
    files = dict.fromkeys([*_sources("rip_gym"), *(_sources(module) if module else [])])
    for path in [*files, *map(pathlib.Path, getattr(factory, "data_files", ()))]:
        digest.update(f"{path.name}\n".encode())
        digest.update(path.read_bytes() if path.is_file() else b"(missing)")
    return digest.hexdigest()


def _run_episodes(env: Any, task: Task, agent: Any, batch: int | None) -> dict[str, Any]:
    rows, compute, trajectory = [], [], None
    for group in record(env, task.env, agent, task.seeds, batch):
        for result in group:
            rows.append({
                **ev.episode_metrics(result),
                "upright_fraction": upright_fraction(result.states),
                "final_state": result.states[-1].tolist(),  # for a rule on the end alone (rip-gym robustness)
            })  # fmt: skip
            compute.append(result.compute_times)
            if trajectory is None:
                trajectory = {
                    "seed": result.seed,
                    "t": result.times.tolist(),
                    "theta2": result.states[:, 1].tolist(),
                }
    dt = float(env.unwrapped.dt)
    aggregate = ev.aggregate_metrics(rows, np.concatenate(compute))
    aggregate["upright_fraction_mean"] = float(np.mean([r["upright_fraction"] for r in rows]))
    # The budget of a real-time controller: a step's compute must fit in one dt.
    aggregate["compute_p99_over_dt"] = aggregate["compute_p99_us"] * 1e-6 / dt
    return {"dt": dt, "episodes": rows, "aggregate": aggregate, "trajectory": trajectory}


# --- all tasks ---------------------------------------------------------------------------


def compare(
    policies: Sequence[str],
    scenarios: Mapping[str, Mapping[str, Any]],
    seeds: Sequence[int],
    workers: int = 2,
    out: str | os.PathLike[str] | None = DEFAULT_OUT,
    progress: bool | None = None,
    fresh: bool = False,
    batch: int | None = None,
    backend: str = "local",
    address: str | None = None,
) -> list[dict[str, Any]]:
    """Run every policy in every scenario over the same seeds.

    Parameters
    ----------
    policies : sequence of str
        Policy specs: registered names, each with the arguments of its entry point if
        any (``nmpc:release=0.5``; [`rip_gym.policies.registry.parse_policy_spec`][]).
    scenarios : mapping
        ``{name: env keyword arguments}`` ([`load_scenarios`][rip_gym.evaluation.compare.load_scenarios]).
    seeds : sequence of int
        The reset seed of each episode, the same in every task.
    workers : int
        Worker processes (CPUs of a local Ray instance); 1 runs the tasks in this
        process with the local backend.
    out : path or None
        Folder whose ``cache/`` keeps each successful task's result; None for no cache.
    progress : bool or None
        Progress bar over the tasks; None shows it only on a terminal.
    fresh : bool
        Ignore (and overwrite) cached results.
    batch : int or None
        Episodes of a task run at once on the native vector env, for a batched policy
        (None: automatic, 1: one at a time); the results are the same but for the
        compute times, so the cache serves either.
    backend : {"local", "ray"}
        Where the tasks run ([`rip_gym.jobs.run_jobs`][]): a local process pool, or
        Ray; the results and the cache are the same.
    address : str or None
        The Ray cluster (``backend="ray"``); None starts a local Ray instance.

    Returns
    -------
    list of dict
        [`run_task`][rip_gym.evaluation.compare.run_task]'s results, scenario by scenario, policy by policy.

    Raises
    ------
    ValueError
        For a malformed policy spec, an unknown policy name or argument, a policy given
        twice, no seeds, or ``workers < 1``; all before anything runs.
    """
    specs = parse_policy_specs(policies)
    if not seeds:
        raise ValueError("give at least one seed")
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    if workers > 1 and backend == "local":  # Ray sends callables by value (cloudpickle)
        _check_sendable(registrations())
    prints = {s.name: policy_fingerprint(s.name) for s in specs}
    tasks = [
        Task(spec.text, name, dict(kw), tuple(seeds), prints[spec.name])
        for name, kw in scenarios.items()
        for spec in specs
    ]
    cache = None if out is None else pathlib.Path(out) / "cache"
    results: list[dict[str, Any] | None] = [None if fresh else _cached(cache, t) for t in tasks]
    todo = [i for i, r in enumerate(results) if r is None]
    disable = None if progress is None else not progress
    bar = tqdm(total=len(tasks), initial=len(tasks) - len(todo), desc="compare", unit="task", disable=disable)
    with bar:
        # A worker finds rip-gym's own policies and the installed plugins' by itself; the
        # run-time registrations (a script's, --import's) it is given.
        jobs = [(tasks[i], batch) for i in todo]
        for k, result in run_jobs(run_task, jobs, workers, backend, address, restore, (registrations(),)):
            i = todo[k]
            results[i] = result
            if cache is not None and result["status"] == OK:  # a skip may be fixed later (a model trained)
                ev.save_json(result, cache / tasks[i].key())
            bar.set_postfix_str(f"{tasks[i].policy} / {tasks[i].scenario}")
            bar.update()
    return results  # type: ignore[return-value]


def _cached(cache: pathlib.Path | None, task: Task) -> dict[str, Any] | None:
    if cache is None:
        return None
    try:
        return json.loads((cache / task.key()).read_text(encoding="utf-8"))
    except (OSError, ValueError):  # absent or unreadable: run it again
        return None


def _check_sendable(entries: Mapping[str, Any]) -> None:
    """Raise ValueError for a run-time registration that worker processes cannot receive."""
    for name, entry in entries.items():
        try:
            pickle.dumps(entry)
        except (pickle.PicklingError, AttributeError, TypeError) as err:
            raise ValueError(
                f"policy {name!r} is registered as {entry!r}, which worker processes cannot "
                f"import ({err}): register it as 'module:attr' or as a module-level function, "
                "or run with workers=1"
            ) from None


# --- output ------------------------------------------------------------------------------

# (Markdown header, CSV column, value of a result, format)
_COLUMNS: tuple[tuple[str, str, Callable[[Mapping[str, Any]], Any], str], ...] = (
    ("policy", "policy", lambda r: r["policy"], "{}"),
    ("scenario", "scenario", lambda r: r["scenario"], "{}"),
    ("success", "success_rate", lambda r: r["aggregate"]["swung_up_rate"], "{:.0%}"),
    ("t_up s", "swing_up_time_mean", lambda r: r["aggregate"]["swing_up_time_mean"], "{:.2f}"),
    ("balanced", "upright_fraction_mean", lambda r: r["aggregate"]["upright_fraction_mean"], "{:.0%}"),
    ("runaways", "runaways", lambda r: r["aggregate"]["runaways"], "{:d}"),
    ("max \\|u\\| N·m", "max_abs_torque", lambda r: r["aggregate"]["max_abs_torque"], "{:.3f}"),
    ("∫u²dt", "control_effort_mean", lambda r: r["aggregate"]["control_effort_mean"], "{:.4f}"),
    ("median µs", "compute_median_us", lambda r: r["aggregate"]["compute_median_us"], "{:.1f}"),
    ("p99 µs", "compute_p99_us", lambda r: r["aggregate"]["compute_p99_us"], "{:.1f}"),
    ("p99 / dt", "compute_p99_over_dt", lambda r: r["aggregate"]["compute_p99_over_dt"], "{:.1%}"),
)
# CSV only: the hybrids' own balance-mode fraction, absent for the others.
_CSV_EXTRA = (
    ("balance_mode_fraction_mean", lambda r: r["aggregate"].get("balance_fraction_mean")),
    ("episodes", lambda r: r["aggregate"]["episodes"]),
    ("dt", lambda r: r["dt"]),
)


def format_table(results: Sequence[Mapping[str, Any]]) -> str:
    """The results as a Markdown table, the skipped and failed tasks listed below it."""
    done = [r for r in results if r["status"] == OK]
    lines = [
        "| " + " | ".join(c[0] for c in _COLUMNS) + " |",
        "|" + "|".join("---" if c[3] == "{}" else "---:" for c in _COLUMNS) + "|",
    ]
    lines += ["| " + " | ".join(_cell(get(r), fmt) for _, _, get, fmt in _COLUMNS) + " |" for r in done]
    if done:
        seeds = done[0]["seeds"]
        lines += [
            "",
            (
                f"{len(seeds)} episodes per row (seeds {_span(seeds)}); success: swung up and held "
                f"(|wrap(θ2 − π/2)| < {ev.TOLERANCE:g} rad to the end, >= {ev.MIN_HOLD:g} s); t_up: mean "
                "over the successes; balanced: fraction of time within that tolerance; runaways: episodes "
                "the env's runaway guard ended; max |u|: over all episodes; ∫u²dt: mean; compute: per "
                "step, pooled over the episodes; p99 / dt: of the control period."
            ),
        ]
        lines += _runaway_lines(done)
    lines += problem_lines(results)
    return "\n".join(lines)


def _runaway_lines(done: Sequence[Mapping[str, Any]]) -> list[str]:
    """One line counting the episodes that ran away, and where; none if none did."""
    counts = [(r, r["aggregate"]["runaways"]) for r in done if r["aggregate"]["runaways"]]
    if not counts:
        return []
    where = ", ".join(f"{r['policy']} / {r['scenario']} {n}" for r, n in counts)
    total = sum(n for _, n in counts)
    return [
        "",
        f"{total} episode{'s' if total != 1 else ''} ended by the env's runaway guard (a true speed beyond "
        f"±{VELOCITY_BOUND:g} rad/s, an angle beyond ±{ANGLE_RANGE:g} rad, or a state not finite): {where}.",
    ]


def _span(seeds: Sequence[int]) -> str:
    """``0…9`` for consecutive seeds, else the list (``rip-gym compare --seeds 0,3,5``)."""
    consecutive = list(seeds) == list(range(seeds[0], seeds[0] + len(seeds)))
    return f"{seeds[0]}…{seeds[-1]}" if consecutive else ", ".join(map(str, seeds))


def problem_lines(results: Sequence[Mapping[str, Any]]) -> list[str]:
    """A "Not run:" block listing the skipped and failed tasks, one line per (status,
    policy, reason) with the scenarios it holds for (a missing model is the same in
    every scenario); no lines if every task ran."""
    groups: dict[tuple[str, str, str], list[str]] = {}
    for r in results:
        if r["status"] != OK:
            groups.setdefault((r["status"], r["policy"], r["reason"]), []).append(r["scenario"])
    lines = [
        f"- {status} {policy} ({', '.join(sc)}): {reason}" for (status, policy, reason), sc in groups.items()
    ]
    return ["", "Not run:", *lines] if lines else []


def _cell(value: Any, fmt: str) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    return fmt.format(value)


def _csv_text(results: Sequence[Mapping[str, Any]]) -> str:
    names = [c[1] for c in _COLUMNS[2:]] + [c[0] for c in _CSV_EXTRA]
    getters = [c[2] for c in _COLUMNS[2:]] + [c[1] for c in _CSV_EXTRA]
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(["policy", "scenario", "status", "reason", *names])
    for r in results:
        values = [get(r) for get in getters] if r["status"] == OK else [None] * len(getters)
        writer.writerow(
            [r["policy"], r["scenario"], r["status"], r["reason"] or ""]
            + ["" if v is None else v for v in values]
        )
    return buffer.getvalue()


def write_text(text: str, path: pathlib.Path) -> pathlib.Path:
    """Write `text` (UTF-8) to `path`, atomically."""
    with atomic_open(path) as fh:
        fh.write(text.encode("utf-8"))
    return path


def write_outputs(
    results: Sequence[Mapping[str, Any]], out: str | os.PathLike[str], scenarios: Mapping[str, Any]
) -> dict[str, pathlib.Path]:
    """Write the table (Markdown), CSV, JSON and plots into `out`, each atomically.

    Returns
    -------
    dict
        ``{"table", "csv", "json", "success", "trajectories"}`` → path; no
        ``"trajectories"`` without a successful task in the nominal scenario.
    """
    out = pathlib.Path(out)
    summary = {
        "settings": {"tolerance": ev.TOLERANCE, "min_hold": ev.MIN_HOLD},
        "scenarios": dict(scenarios),
        # The trajectories stay in the cache: the summary is for reading and diffing.
        "results": [{k: v for k, v in r.items() if k != "trajectory"} for r in results],
    }
    paths = {
        "table": write_text(format_table(results) + "\n", out / "table.md"),
        "csv": write_text(_csv_text(results), out / "results.csv"),
        "json": ev.save_json(summary, out / "results.json"),
        "success": plot_success(results, out / "success.png"),
    }
    nominal = [r for r in results if r["scenario"] == NOMINAL and r["status"] == OK]
    if nominal:
        paths["trajectories"] = plot_trajectories(nominal, out / "trajectories.png")
    return paths


# --- plots -------------------------------------------------------------------------------


def new_figure(size: tuple[float, float], rows: int = 1, columns: int = 1) -> tuple[Any, Any]:
    """A figure of `size` (inches) and its axes, one or a (`rows`, `columns`) array."""
    # An own Agg canvas, not pyplot: no backend or global state (see rip_gym.plotting).
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    return fig, fig.subplots(rows, columns, squeeze=rows * columns == 1)


def save_figure(fig: Any, path: pathlib.Path) -> pathlib.Path:
    """Write `fig` to `path` as PNG, atomically."""
    with atomic_open(path) as fh:
        fig.savefig(fh, format="png")
    return path


def plot_success(results: Sequence[Mapping[str, Any]], path: str | os.PathLike[str]) -> pathlib.Path:
    """Grouped bars of the success rate (%): one group per scenario, one bar per policy,
    each labelled with its value (so that a 0 % bar is seen too)."""
    return save_figure(success_figure(results), pathlib.Path(path))


def success_figure(results: Sequence[Mapping[str, Any]]) -> Any:
    """The matplotlib figure of `plot_success`."""
    done = [r for r in results if r["status"] == OK]
    rate = {(r["policy"], r["scenario"]): r["aggregate"]["swung_up_rate"] for r in done}
    return bar_figure(
        list(dict.fromkeys(r["scenario"] for r in results)),
        list(dict.fromkeys(r["policy"] for r in done)),
        lambda policy, scenario: 100 * rate.get((policy, scenario), math.nan),
        "success rate (%)",
        "swung up and held, per scenario",
    )


def bar_figure(groups: Sequence[str], series: Sequence[str], value: Callable[[str, str], float],
               ylabel: str, title: str) -> Any:  # fmt: skip
    """Grouped bars of percentages: a group per `groups` entry, a bar per `series` entry
    of height ``value(series, group)`` (NaN: none), each labelled with its value."""
    fig, ax = new_figure((max(6.0, 1.2 * len(groups) * math.sqrt(max(len(series), 1))), 4.0))
    width = 0.8 / max(len(series), 1)
    x = np.arange(len(groups))
    import matplotlib  # here, not at the top: every compare worker imports this module, none draws

    # beyond the default cycle's 10 colours a series would share another's
    colors = matplotlib.colormaps["tab20"].colors if len(series) > 10 else [None] * len(series)
    for k, name in enumerate(series):
        heights = [value(name, group) for group in groups]
        bars = ax.bar(x + (k - (len(series) - 1) / 2) * width, heights, width, label=name, color=colors[k % 20])
        ax.bar_label(bars, fmt="%.0f", fontsize="x-small", padding=1)
    ax.set_xticks(x, groups)
    ax.set_ylim(0, 112)  # room for the labels of 100 % bars
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, axis="y", linewidth=0.4, alpha=0.5)
    if series:
        ax.legend(fontsize="small", loc="upper left", bbox_to_anchor=(1.01, 1.0))  # clear of the bars
    return fig


def plot_trajectories(results: Sequence[Mapping[str, Any]], path: str | os.PathLike[str]) -> pathlib.Path:
    """The pendulum's angle from upright in each result's first episode, a panel per policy
    ([`trajectories_figure`][rip_gym.evaluation.compare.trajectories_figure])."""
    return save_figure(trajectories_figure(results), pathlib.Path(path))


def trajectories_figure(results: Sequence[Mapping[str, Any]]) -> Any:
    """The matplotlib figure of [`plot_trajectories`][rip_gym.evaluation.compare.plot_trajectories].

    Each panel shows |wrap(θ2 − π/2)| in degrees over time: 0 upright, 180 hanging,
    the band the upright tolerance. Unlike θ2 wrapped, it is continuous through a full
    turn (a pendulum spinning draws a zigzag, not a streak across the plot), and the
    panels keep ten policies' lines apart. The panels share both axes.
    """
    columns = 2 if len(results) > 3 else 1
    rows = max(1, math.ceil(len(results) / columns))
    fig, axes = new_figure((5.0 * columns + 0.6, 0.7 + 1.45 * rows), rows, columns)
    panels = np.ravel(axes)
    for ax, r in zip(panels, results):
        trajectory = r["trajectory"]
        error = np.degrees(np.abs(wrap(np.asarray(trajectory["theta2"], dtype=float) - np.pi / 2)))
        ax.axhspan(0.0, math.degrees(ev.TOLERANCE), color="tab:green", alpha=0.15, linewidth=0)
        ax.plot(trajectory["t"], error, color="tab:blue", linewidth=1.0)
        t_up = r["episodes"][0]["swing_up_time"]
        held = f"held from {t_up:.2f} s" if t_up is not None else "not held"
        ax.set_title(f"{r['policy']}: {held}", fontsize="medium", loc="left")
        ax.set_ylim(-8.0, 188.0)  # a line at upright clear of the axis
        ax.set_yticks([0, 90, 180])
        ax.grid(True, linewidth=0.4, alpha=0.5)
    for ax in panels[len(results):]:  # an odd count leaves the last cell empty
        ax.set_axis_off()
    for ax in panels[1:len(results)]:
        ax.sharex(panels[0])
    for ax in np.reshape(axes, (rows, columns))[:, 0]:
        ax.set_ylabel("from upright (deg)")
    last_row = max(0, len(results) - columns)
    for ax in panels[:last_row]:
        ax.tick_params(labelbottom=False)
    for ax in panels[last_row:len(results)]:
        ax.set_xlabel("time (s)")
    if results:
        first = results[0]
        fig.suptitle(
            f"pendulum angle from upright, scenario {first['scenario']}, seed {first['trajectory']['seed']} "
            f"(0° upright, 180° hanging; band: the tolerance, {ev.TOLERANCE:g} rad)"
        )
    return fig
