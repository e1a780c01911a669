"""The calibration study: the settings the paper leaves open, scored by its observable claims.

Run: ``python -m experiments.calibrate [--out DIR] [--seeds N] [--ilc-seeds N] [--fresh]``
(default ``results/calibrate/``).

What is swept (each a :class:`Setting` field; the paper does not give it, or misprints it):

``Fv1``
    The arm's viscous friction (N·m·s/rad), the same value in the controllers' model
    and the plant's nominal set; printed 0.11409, a misprint (see
    ``rip_gym.model.params``).
``washout_cutoff``
    ω_c (rad/s) of the env's washout velocity estimate; not in the paper.
``observer_noise``
    Factor on the balancer's (and NMPC alone's observer's) process-noise weights
    ``rip_gym.estimation.kalman.ACCELERATION_NOISE``; not in the paper.
``Fc1``
    The arm's Coulomb friction (N·m), plant only (the controllers' model has none).
``mismatch``
    Size of the experiment plant's mismatch: factor s on the deviations of
    :data:`experiments.plants.EXPERIMENT_MISMATCH` (s = 1 is the experiment plant's m2 + 5 %,
    Fv1 × 1.5, Fc1 × 1.5; s = 0 the model itself, with Coulomb friction).
``velocity_estimator``
    The env's velocity estimates outside the observer's region: ``"washout"`` (the
    paper's); ``"exact"`` only in stage 3, which no rig has.

Each setting is scored on the paper's claims, each a number (:func:`score`):

(a) ``a_min_capture``: NMPC + balancer on the experiment plant, the smallest capture
    rate over T ∈ {0.30, 0.35, 0.40, 0.45} s × ts ∈ {4, 5, 6} ms ("consistent swing-up
    and capture"); met at ≥ 95 %.
(b) ``b_held``, ``b_balanced``, ``b_recovery``: NMPC alone as the paper ran it
    (``nmpc-alone``) on the experiment plant: the share held to the end, the mean time
    balanced before the first fall of those that fell, the mean time from that fall to
    the next swing-up ("in two of four runs the pendulum falls at about 3 s and is
    swung up again within 1 s"); met at 25–75 % held, ≥ 1 s balanced, ≤ 1.5 s recovery.
(c) ``c_arm_peak``, ``c_travel``: the median over seeds of the arm's peak speed (rad/s)
    before the first swing-up, on the simulated analytical model, and the largest arm
    travel (degrees from the start) of NMPC + balancer on the experiment plant; met at
    10–15 rad/s and ≤ 300°.
(d) ``d_held``, ``d_swings``: Figure 2, NMPC alone on the analytical model with ideal
    sensing (``nmpc-alone-washout``, which is then fed the exact state): the share held
    to the end and the mean half-swings before the swing-up; met when all are held.
(e), (f): ILC with the paper's settings (``experiments.ilc_paper.score_ilc``), with
    ``--ilc-seeds N``: captured within 3 learning iterations (≥ 90 %), Laguerre against Fourier.

The sweep has three stages. Stage 1 is the grid Fv1 × washout cutoff (heat maps); stage 2
varies the observer noise, Fc1 and the mismatch one at a time around stage 1's best
cell (the most claims met, ties to the nearest of the values before the study,
:data:`TODAY`). The default is chosen
from stages 1 and 2. Stage 3 is not a candidate: it shows what claim (b) would take
(exact velocities; and no mismatch or Coulomb friction besides). Every setting's
result is cached in ``<out>/cache/`` (atomically) as soon as it is done, so an
interrupted study resumes; ``--fresh`` starts over. Writes ``calibrate.md`` (the table,
also printed, and the chosen row), ``calibrate.csv`` and ``calibrate_heatmaps.png``.
"""

from __future__ import annotations

import dataclasses
import math
import pathlib
import shutil
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from experiments.common import (
    Job,
    figure,
    fmt,
    markdown_table,
    mean_or_none,
    parser,
    run_jobs,
    save_figure,
    write_csv,
    write_text,
)
from experiments.episodes import DURATION, episode_summary, phases, run_policy
from experiments.nmpc_common import cell_stats
from experiments.plants import EXPERIMENT_MISMATCH, experiment_env, simulation_env
from rip_gym.evaluation.episodes import EpisodeResult
from rip_gym.evaluation.evaluate import upright_error
from rip_gym.model.params import PendulumParams
from rip_gym.estimation.kalman import ACCELERATION_NOISE

__all__ = [
    "CLAIMS",
    "TODAY",
    "Setting",
    "claims_met",
    "experiment_plant",
    "model_params",
    "score",
    "simulation_plant",
]

DEFAULT_OUT = pathlib.Path("results/calibrate")
#: Bump when a score's definition changes, so that cached settings are recomputed.
CACHE_VERSION = 1
HORIZONS = (0.30, 0.35, 0.40, 0.45)  # s, claim (a)
SAMPLING_TIMES = (0.004, 0.005, 0.006)  # s
FV1 = (0.005, 0.01, 0.02, 0.029, 0.04, 0.05)
CUTOFFS = (20.0, 50.0, 100.0, 200.0, 300.0)
OBSERVER_NOISE = (0.5, 2.0)
FC1 = (0.004, 0.016)
MISMATCH = (0.0, 0.5, 2.0)


@dataclasses.dataclass(frozen=True)
class Setting:
    """One point of the study (see the module's docstring for each field); defaults: the values before it."""

    Fv1: float = 0.01
    washout_cutoff: float = 100.0
    observer_noise: float = 1.0
    Fc1: float = 0.008
    mismatch: float = 1.0
    velocity_estimator: str = "washout"

    def label(self) -> str:
        """A file-name-safe name of the setting."""
        return "_".join(
            f"{k}{v:g}" if isinstance(v, float) else f"{k}-{v}" for k, v in dataclasses.asdict(self).items()
        )


#: The values before the study (``RotaryInvertedPendulum-v0``): the ``"default"`` preset's
#: Fv1 and Fc1, the washout cutoff then, the balancer's weights, the experiment plant's mismatch.
TODAY = Setting()


def model_params(s: Setting) -> dict[str, float]:
    """The controllers' model: ``"default"`` with the setting's Fv1 (and Fc1, which the models leave out)."""
    return {"Fv1": s.Fv1, "Fc1": s.Fc1}


def experiment_plant(s: Setting, dt: float = 0.005) -> dict[str, Any]:
    """Env keywords of the experiment plant of `s` (:func:`experiments.plants.experiment_env`): the
    model × the scaled mismatch, the setting's washout cutoff and velocity estimates."""
    nominal = PendulumParams().replace(**model_params(s)).as_dict()
    params = {n: nominal[n] * (1.0 + s.mismatch * (f - 1.0)) for n, f in EXPERIMENT_MISMATCH.items()}
    return experiment_env(
        dt,
        params={**model_params(s), **params},
        washout_cutoff=s.washout_cutoff,
        velocity_estimator=s.velocity_estimator,
    )


def simulation_plant(s: Setting, dt: float = 0.005) -> dict[str, Any]:
    """Env keywords of the simulation of `s` (:func:`experiments.plants.simulation_env`): the
    controllers' model, no Coulomb friction, ideal sensing."""
    env = simulation_env(dt)
    return env | {"params": {**model_params(s), **env["params"]}}


def _observer(s: Setting) -> dict[str, Any]:
    return {"acceleration_noise": [s.observer_noise * a for a in ACCELERATION_NOISE]}


def arm_peak_before_swing_up(result: EpisodeResult) -> float:
    """The arm's peak speed |θ̇1| (rad/s) from the start to the first swing-up (or the whole episode)."""
    ups = phases(upright_error(result.states)).swing_ups
    end = ups[0] + 1 if ups else len(result.states)
    return float(np.abs(result.states[:end, 2]).max())


def arm_travel(result: EpisodeResult) -> float:
    """The arm's largest excursion (degrees) from its start angle."""
    return float(np.degrees(np.abs(result.states[:, 0] - result.states[0, 0]).max()))


#: ``run(policy, env_kwargs, seeds, policy_kwargs) -> rows`` of the scores: one :func:`episode_row` per seed.
Runner = Callable[[str, Mapping[str, Any], Sequence[int], Mapping[str, Any]], list[dict[str, Any]]]


def episode_row(result: EpisodeResult) -> dict[str, Any]:
    """What the scores read of an episode: its :func:`~experiments.episodes.episode_summary`, ``arm_peak``
    (:func:`arm_peak_before_swing_up`) and ``arm_travel`` (:func:`arm_travel`)."""
    return {**episode_summary(result), "arm_peak": arm_peak_before_swing_up(result), "arm_travel": arm_travel(result)}


def run_rows(
    policy: str, env_kwargs: Mapping[str, Any], seeds: Sequence[int], policy_kwargs: Mapping[str, Any]
) -> list[dict[str, Any]]:
    """The scores' :data:`Runner`: :func:`episode_row` of each seed's :data:`DURATION` episode."""
    return [episode_row(r) for r in run_policy(policy, env_kwargs, seeds, DURATION, policy_kwargs)]


def score_a(s: Setting, seeds: Sequence[int], run: Runner = run_rows) -> dict[str, Any]:
    """Claim (a): capture rates of NMPC + balancer over the T × ts grid, and the arm's travel."""
    rates, travel = {}, 0.0
    for T in HORIZONS:
        for ts in SAMPLING_TIMES:
            kwargs = {"params": model_params(s), "swing_up": {"horizon": T}, "balancer": _observer(s)}
            rows = run("nmpc", experiment_plant(s, ts), seeds, kwargs)
            rates[f"T{T:g}_ts{ts * 1e3:g}"] = cell_stats(rows)["held_rate"]
            if (T, ts) == (0.40, 0.005):
                travel = max(r["arm_travel"] for r in rows)
    return {"a_min_capture": min(rates.values()), "a_capture": rates, "c_travel": travel}


def alone_stats(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Held share, mean time balanced before the first fall and mean recovery time of NMPC-alone
    episodes (their :func:`~experiments.episodes.episode_summary` rows)."""
    stats = cell_stats(rows)
    fell = [r for r in rows if r["first_fall_time"] is not None and r["first_swing_up_time"] is not None]
    return {
        "held": stats["held_rate"],
        "balanced": mean_or_none(r["first_fall_time"] - r["first_swing_up_time"] for r in fell),
        "recovery": mean_or_none(r["recovery_time"] for r in rows),
        "swung_up": stats["swung_up_rate"],
    }


def score_b(s: Setting, seeds: Sequence[int], policy: str = "nmpc-alone", run: Runner = run_rows) -> dict[str, Any]:
    """Claim (b): NMPC alone on the experiment plant (:func:`alone_stats`), keys prefixed ``b_``."""
    kwargs = {"params": model_params(s), **(_observer(s) if policy == "nmpc-alone" else {})}
    stats = alone_stats(run(policy, experiment_plant(s), seeds, kwargs))
    prefix = "b_" if policy == "nmpc-alone" else "b_washout_"
    return {prefix + k: v for k, v in stats.items()}


def score_cd(s: Setting, seeds: Sequence[int], run: Runner = run_rows) -> dict[str, Any]:
    """Claims (c) and (d): NMPC alone on the analytical model: arm peak speed, held share, swings."""
    rows = run("nmpc-alone-washout", simulation_plant(s), seeds, {"params": model_params(s)})
    stats = cell_stats(rows)
    return {
        "c_arm_peak": float(np.median([r["arm_peak"] for r in rows])),
        "d_held": stats["held_rate"],
        "d_swings": stats["swings_mean"],
        "d_swing_up_time": stats["first_swing_up_time_mean"],
    }


def score(s: Setting, seeds: Sequence[int], run: Runner = run_rows) -> dict[str, Any]:
    """The NMPC claims' numbers, (a)-(d), for one setting (see the module's docstring); JSON-able.

    `run` runs the episodes (:func:`run_rows`; a test gives recorded ones).
    """
    out = {**score_a(s, seeds[:20], run), **score_b(s, seeds, run=run)}
    out |= score_b(s, seeds, "nmpc-alone-washout", run)
    return out | score_cd(s, seeds[:20], run)


#: The fields of a setting that ILC's runs depend on (it reads Euler differences, not washout).
ILC_FIELDS = ("Fv1", "Fc1", "mismatch")


#: Each claim: its test on a score.
CLAIMS: Mapping[str, Callable[[Mapping[str, Any]], bool]] = {
    "a": lambda r: r["a_min_capture"] >= 0.95,
    "b": lambda r: (
        0.25 <= r["b_held"] <= 0.75
        and (r["b_balanced"] or 0.0) >= 1.0
        and (r["b_recovery"] or math.inf) <= 1.5
    ),
    "c": lambda r: 10.0 <= r["c_arm_peak"] <= 15.0 and r["c_travel"] <= 300.0,
    "d": lambda r: r["d_held"] == 1.0,
    "e": lambda r: r.get("e_captured_within_3", 0.0) >= 0.9,
    "f": lambda r: r.get("f_laguerre_better", False),
}


def claims_met(result: Mapping[str, Any]) -> str:
    """The letters of the claims a score meets, e.g. ``"abd"``."""
    return "".join(k for k, test in CLAIMS.items() if test(result))


# --- the sweep ------------------------------------------------------------------------


def stage1() -> list[Setting]:
    """The grid Fv1 × washout cutoff, the other fields those of :data:`TODAY`."""
    return [dataclasses.replace(TODAY, Fv1=f, washout_cutoff=c) for f in FV1 for c in CUTOFFS]


def stage2(best: Setting) -> list[Setting]:
    """Observer noise, Fc1 and mismatch varied one at a time around `best`."""
    return [
        *(dataclasses.replace(best, observer_noise=v) for v in OBSERVER_NOISE),
        *(dataclasses.replace(best, Fc1=v) for v in FC1),
        *(dataclasses.replace(best, mismatch=v) for v in MISMATCH),
    ]


def stage3(best: Setting) -> list[Setting]:
    """What NMPC alone would need: exact velocities, and a plant without Coulomb friction and mismatch."""
    exact = dataclasses.replace(best, velocity_estimator="exact")
    return [exact, dataclasses.replace(exact, mismatch=0.0, Fc1=0.0)]


def _distance(s: Setting) -> float:
    """How far `s` lies from :data:`TODAY`, on log scales (mismatch: linear)."""
    logs = [
        math.log(getattr(s, f) / getattr(TODAY, f))
        for f in ("Fv1", "washout_cutoff", "observer_noise", "Fc1")
    ]
    return math.hypot(*logs, s.mismatch - TODAY.mismatch)


def best(rows: Sequence[Mapping[str, Any]]) -> Mapping[str, Any]:
    """The row meeting the most claims; ties to the one nearest :data:`TODAY`."""
    return min(rows, key=lambda r: (-len(r["met"]), _distance(r["setting"])))


def run_settings(
    settings: Sequence[Setting], seeds: Sequence[int], cache: pathlib.Path, desc: str, ilc_seeds: int = 0,
) -> list[dict[str, Any]]:  # fmt: skip
    """Score every setting (cached per setting in `cache`), with a progress bar over settings.

    With `ilc_seeds` > 0, claims (e) and (f) are scored on that many learning runs
    (:func:`score_ilc`), cached apart by the :data:`ILC_FIELDS` alone, so settings that
    differ only in sensing share them.
    """
    config = {"version": CACHE_VERSION, "seeds": list(seeds)}
    jobs = [
        Job(
            cache / f"{s.label()}.json",
            config | {"setting": dataclasses.asdict(s)},
            lambda _, s=s: score(s, seeds),
            1,
        )
        for s in settings
    ]
    results = run_jobs(jobs, desc, "setting")
    if ilc_seeds > 0:
        fields = [{f: getattr(s, f) for f in ILC_FIELDS} for s in settings]
        ilc_jobs = [
            Job(cache / ("ilc_" + "_".join(f"{k}{v:g}" for k, v in f.items()) + ".json"),
                {"version": CACHE_VERSION, "ilc": f, "seeds": ilc_seeds},
                lambda _, s=s: score_ilc(s, ilc_seeds), 1)
            for s, f in zip(settings, fields)
        ]  # fmt: skip
        results = [r | i for r, i in zip(results, run_jobs(ilc_jobs, desc + " (ILC)", "setting"))]
    return [{"setting": s, **r, "met": claims_met(r)} for s, r in zip(settings, results)]


COLUMNS = (
    "Fv1", "washout_cutoff", "observer_noise", "Fc1", "mismatch", "velocity_estimator", "met",
    "a_min_capture", "b_held", "b_balanced", "b_recovery", "b_washout_held", "b_washout_balanced",
    "c_arm_peak", "c_travel", "d_held", "d_swings", "d_swing_up_time",
    "e_captured_within_3", "f_fourier_captured_within_3", "f_laguerre_better",
)  # fmt: skip
HEADERS = (
    "Fv1", "ω_c", "obs.", "Fc1", "mism.", "velocities", "met", "(a) min capture", "(b) held",
    "(b) balanced s", "(b) recovery s", "(b) washout held", "(c) arm peak rad/s", "(c) travel °", "(d) held",
    "(d) swings",
    "(e) ≤3 it.", "(f) Laguerre vs Fourier",
)  # fmt: skip


def _row(r: Mapping[str, Any]) -> list[Any]:
    s = r["setting"]
    return [
        f"{s.Fv1:g}", f"{s.washout_cutoff:g}", f"{s.observer_noise:g}", f"{s.Fc1:g}", f"{s.mismatch:g}",
        s.velocity_estimator, r["met"] or "–", f"{r['a_min_capture']:.0%}", f"{r['b_held']:.0%}",
        fmt(r["b_balanced"]), fmt(r["b_recovery"]), f"{r['b_washout_held']:.0%}", f"{r['c_arm_peak']:.1f}",
        f"{r['c_travel']:.0f}", f"{r['d_held']:.0%}", fmt(r["d_swings"], ".1f"),
        fmt(r.get("e_captured_within_3"), ".0%"), _versus(r),
    ]  # fmt: skip


def _versus(r: Mapping[str, Any]) -> str | None:
    """Claim (f)'s cell: Laguerre's and Fourier's capture within 3 iterations."""
    if "f_fourier_captured_within_3" not in r:
        return None
    return f"{r['e_captured_within_3']:.0%} vs {r['f_fourier_captured_within_3']:.0%}"


def table(rows: Sequence[Mapping[str, Any]]) -> str:
    """The study's Markdown table, one row per setting."""
    return markdown_table(HEADERS, map(_row, rows))


def flat(r: Mapping[str, Any]) -> dict[str, Any]:
    """A row for the CSV: the setting's fields and the scores."""
    return {**dataclasses.asdict(r["setting"]), **{k: v for k, v in r.items() if k != "setting"}}


#: The heat maps: score, title, colour range (None: the data's).
HEAT = (
    ("a_min_capture", "(a) NMPC + balancer: min capture", (0.0, 1.0)),
    ("b_held", "(b) NMPC alone: held", (0.0, 1.0)),
    ("b_balanced", "(b) NMPC alone: balanced before fall (s)", (None, None)),
    ("c_arm_peak", "(c) arm peak speed (rad/s)", (None, None)),
)


def plot_heatmaps(rows: Sequence[Mapping[str, Any]], path: pathlib.Path) -> pathlib.Path:
    """Heat maps of stage 1 (Fv1 × washout cutoff), one panel per score of :data:`HEAT`."""
    fv, cut = sorted({r["setting"].Fv1 for r in rows}), sorted({r["setting"].washout_cutoff for r in rows})
    by = {(r["setting"].Fv1, r["setting"].washout_cutoff): r for r in rows}
    fig, axes = figure(1, len(HEAT), size=(4.0 * len(HEAT), 3.8))
    for ax, (key, title, (low, high)) in zip(axes[0], HEAT):
        grid = np.array([[by[f, c][key] if by[f, c][key] is not None else np.nan for c in cut] for f in fv])
        image = ax.imshow(grid, cmap="viridis", origin="lower", aspect="auto", vmin=low, vmax=high)
        for i in range(len(fv)):
            for j in range(len(cut)):
                ax.text(j, i, f"{grid[i, j]:.2g}", ha="center", va="center", fontsize=7, color="w")
        ax.set_xticks(range(len(cut)), [f"{c:g}" for c in cut])
        ax.set_yticks(range(len(fv)), [f"{f:g}" for f in fv])
        ax.set_xlabel("washout cutoff ω_c (rad/s)")
        ax.set_ylabel("Fv1 (N·m·s/rad)")
        ax.set_title(title, fontsize=9)
        fig.colorbar(image, ax=ax)
    return save_figure(fig, path)


def score_ilc(s: Setting, seeds: int) -> dict[str, Any]:
    """Claims (e) and (f): ILC with the paper's settings on the experiment plant (Euler velocities)."""
    from experiments import ilc_paper  # only with --ilc-seeds: the learning runs take longest

    plant = experiment_plant(s) | {"velocity_estimator": "euler"}
    lag, four = (
        ilc_paper.score_ilc(model_params(s), plant, range(seeds), preset="paper", basis=basis)
        for basis in ("laguerre", "fourier")
    )
    return {
        "e_captured_within_3": lag["captured_within_3"],
        "f_fourier_captured_within_3": four["captured_within_3"],
        "f_laguerre_better": lag["captured_within_3"] > four["captured_within_3"],
    }


def main(argv: Sequence[str] | None = None) -> int:
    """Run (or resume) both stages; print and write the table, the CSV and the heat maps."""
    p = parser(__doc__, DEFAULT_OUT, seeds=50)
    p.add_argument(
        "--ilc-seeds", type=int, default=0, help="ILC learning runs per setting for (e), (f) (0: skip)"
    )
    p.add_argument("--fresh", action="store_true", help="drop the cache and start over")
    args = p.parse_args(argv)
    cache = args.out / "cache"
    if args.fresh:
        shutil.rmtree(cache, ignore_errors=True)
    seeds, ilc = range(1000, 1000 + args.seeds), args.ilc_seeds
    first = run_settings(stage1(), seeds, cache, "stage 1", ilc)
    second = run_settings(stage2(best(first)["setting"]), seeds, cache, "stage 2", ilc)
    chosen = best([*first, *second])
    third = run_settings(stage3(chosen["setting"]), seeds, cache, "stage 3", ilc)
    rows = [*first, *second, *third]
    text = "\n".join([
        f"# Calibration study ({len(seeds)} seeds for (b), 20 for the others; seeds from {seeds[0]})", "",
        "## Stage 1: Fv1 × washout cutoff", "", table(first), "",
        "## Stage 2: one at a time around stage 1's best", "", table(second), "",
        "## Stage 3: what NMPC alone would need (not candidates)", "", table(third), "",
        "## Chosen (the most claims met in stages 1-2, nearest the values before the study)", "",
        table([chosen]), "",
    ])  # fmt: skip
    print(text)
    for path in (
        write_text(text, args.out / "calibrate.md"),
        write_csv(map(flat, rows), COLUMNS, args.out / "calibrate.csv"),
        plot_heatmaps(first, args.out / "calibrate_heatmaps.png"),
    ):
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
