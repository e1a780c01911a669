"""NMPC alone that balances: the paper's three suspects measured one by one (issue 19).

The paper's NMPC alone held 2 of 4 runs on its rig and names three suspects for the others:
modelling error, "the relatively poor velocity estimation (estimated through washout
filter in this implementation)" and "poor estimate of the Coulomb friction". Ours, as the
paper ran it, holds none. This study takes them one at a time.

Run: ``python -m experiments.nmpc_alone [--out DIR] [--seeds N] [--duration S]``.

NMPC alone (no hand-over to the balancer; T = 0.4 s, ts = 5 ms, the paper's settings
otherwise) on the experiment plant of :mod:`experiments.plants` (m2 + 5 %, Fv1 and Fc1 ×
1.5, 1024-count encoders), seeds 0 … N−1 (default 50), 5 s episodes, in :data:`ROWS`:

- **sensing**: the paper's (washout, the linear observer's estimate near the top:
  ``nmpc-alone``), the env's washout everywhere, exact velocities, exact angles and
  velocities (ideal), and each estimator of :mod:`rip_gym.estimation` (``estimator=``),
  nmpc-robust's EKF among them and the UKF and the moving horizon in its place;
- **horizon**: the paper's fixed T, or shortened to ``nmpc.robust.HORIZON_NEAR`` within
  ``nmpc.robust.NEAR_THRESHOLD`` of upright (the paper's reference [20]);
- **the arm's friction**: the EKF's disturbance state, its torque taken off the NMPC's or
  not; the plant without Coulomb friction; the NMPC's model with it (smoothed);
- **modelling error**: the NMPC and its filter given the plant's own parameters.

Per row: held (upright from some time to the end, ≥ 0.5 s), the mean time up before the
first fall (a fall: below horizontal after a swing-up), the mean |θ̇2| as the pendulum first
enters the upright band, and the estimate's velocity error (RMS, rad/s) in the swing-up and
within the capture region (0.3 rad), where the policy has an estimator.

Then the hold rate against a velocity error injected near the top, with nothing else wrong:
ideal sensing and the NMPC given the plant's parameters, a bias δ added to θ̇2 within 0.3 rad
of upright, for the fixed and the shortened horizon; the washout's and the EKF's
(nmpc-robust's) capture-region errors and held rates are marked on it, and the paper's 2 of
4 as a line.

Cached per row in ``<out>/cache/nmpc_alone/`` (resumable); writes ``nmpc_alone.md`` (also
printed), ``nmpc_alone.csv``, ``nmpc_alone_episodes.csv`` and ``nmpc_alone.png``.
"""

from __future__ import annotations

import pathlib
from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from experiments.common import count_text, figure, fmt, markdown_table, mean_or_none, parser, save_figure
from experiments.episodes import DURATION
from experiments.nmpc_common import DEFAULT_OUT, Cell, run_cells, write_sweep
from experiments.plants import experiment_env, experiment_params
from nmpc.policy import NMPCPolicy
from nmpc.robust import ESTIMATOR, HORIZON_NEAR, NEAR_THRESHOLD
from rip_gym.estimation import Estimator
from rip_gym.evaluation.evaluate import CAPTURE_ANGLE, pooled_rms, upright_error
from rip_gym.policies.estimated import EstimatedPolicy, with_estimator
from rip_gym.policies.registry import register_policy

NEAR = {"horizon_near": HORIZON_NEAR, "near_threshold": NEAR_THRESHOLD}
EXACT = {"velocity_estimator": "exact"}
IDEAL = {"velocity_estimator": "exact", "encoder_counts": None}
NO_COULOMB = {"params": {**experiment_params(), "Fc1": 0.0, "Fc2": 0.0}}
KNOWN = {"params": experiment_params()}  # the NMPC's (and its filter's) model is the plant
TUNED = {"name": "ekf", "acceleration_noise": ESTIMATOR["acceleration_noise"]}
WITH_D = {**TUNED, "disturbance_noise": ESTIMATOR["disturbance_noise"]}
#: The rows: (label, suspect, policy, env overrides, policy keywords).
ROWS: tuple[tuple[str, str, str, Mapping[str, Any], Mapping[str, Any]], ...] = (
    ("washout, the observer near the top, T fixed (the paper's: nmpc-alone)", "—", "nmpc-alone", {}, {}),
    ("washout everywhere, T fixed", "—", "nmpc-alone-washout", {}, {}),
    ("washout as an estimator (its error measured), T fixed", "—", "nmpc-alone-washout", {}, {"estimator": "washout"}),
    ("washout, T shortened near the top", "horizon", "nmpc-alone-washout", {}, NEAR),
    ("exact velocities, T fixed", "velocity", "nmpc-alone-washout", EXACT, {}),
    ("exact velocities, T shortened", "velocity + horizon", "nmpc-alone-washout", EXACT, NEAR),
    ("ideal sensing, T fixed", "velocity, counts", "nmpc-alone-washout", IDEAL, {}),
    ("ideal sensing, T fixed, model known", "+ model", "nmpc-alone-washout", IDEAL, KNOWN),
    ("ideal sensing, T fixed, plant without Coulomb", "+ Coulomb", "nmpc-alone-washout", {**IDEAL, **NO_COULOMB}, {}),
    ("euler, T shortened", "velocity", "nmpc-alone-washout", {}, {**NEAR, "estimator": "euler"}),
    ("kalman (the observer), T shortened", "velocity", "nmpc-alone-washout", {}, {**NEAR, "estimator": "kalman"}),
    ("ekf (defaults), T shortened", "velocity", "nmpc-alone-washout", {}, {**NEAR, "estimator": "ekf"}),
    ("ekf (model trusted), T shortened", "velocity", "nmpc-alone-washout", {}, {**NEAR, "estimator": TUNED}),
    ("ekf + d, not compensated, T shortened", "friction", "nmpc-alone-washout", {}, {**NEAR, "estimator": WITH_D}),
    ("nmpc-robust: ekf + d compensated, T shortened", "all three", "nmpc-robust", {}, {}),
    ("nmpc-robust, T fixed", "horizon", "nmpc-robust", {}, {"horizon_near": None}),
    ("nmpc-robust, Coulomb in the NMPC's model", "friction", "nmpc-robust", {}, {"coulomb_width": 0.5}),
    ("nmpc-robust, plant without Coulomb", "friction", "nmpc-robust", NO_COULOMB, {}),
    ("nmpc-robust, model known", "model", "nmpc-robust", {}, {**KNOWN, "estimator": {**ESTIMATOR, **KNOWN}}),
    ("nmpc-robust with the ukf for the ekf", "velocity", "nmpc-robust", {}, {"estimator": {**ESTIMATOR, "name": "ukf"}}),
    ("nmpc-robust with the mhe for the ekf", "velocity", "nmpc-robust", {}, {"estimator": {**ESTIMATOR, "name": "mhe"}}),
)
#: The biases (rad/s) injected into θ̇2 near the top.
INJECTED = (0.0, 0.05, 0.1, 0.2, 0.3, 0.5, 1.0)
#: The paper's NMPC alone: held in 2 of 4 runs.
PAPER_HELD = 0.5
META = ("row", "suspect")


class Injected(Estimator):
    """The measured state, with `bias` rad/s added to θ̇2 within the capture region."""

    name = "injected"

    def __init__(self, env: gym.Env, bias: float) -> None:
        self.bias = float(bias)
        super().__init__(env.unwrapped.dt)

    def _estimate(self, measured: np.ndarray, starts: np.ndarray, out: np.ndarray) -> None:
        out[:] = measured
        out[upright_error(measured) < CAPTURE_ANGLE, 3] += self.bias


def injected_nmpc(env: gym.Env, bias: float = 0.0, **nmpc: Any) -> EstimatedPolicy:
    """NMPC alone fed the measured state with :class:`Injected`'s bias near the top."""
    return with_estimator(NMPCPolicy(env, **nmpc), env, Injected(env, bias))


register_policy("nmpc-alone-injected", injected_nmpc)


def make_cells() -> list[Cell]:
    """The ablation's rows, then the injected errors for each horizon."""
    cells = [
        Cell(f"row{i:02d}", policy, experiment_env(**env), dict(kwargs), {"row": label, "suspect": suspect})
        for i, (label, suspect, policy, env, kwargs) in enumerate(ROWS)
    ]
    for horizon, kwargs in (("T fixed", {}), ("T shortened", NEAR)):
        cells += [
            Cell(f"injected_{horizon[2:]}_{bias:g}", "nmpc-alone-injected", experiment_env(**IDEAL),
                 {**KNOWN, **kwargs, "bias": bias},
                 {"row": f"ideal sensing, model known, + {bias:g} rad/s near the top, {horizon}",
                  "suspect": "injected", "bias": bias, "horizon": horizon})
            for bias in INJECTED
        ]  # fmt: skip
    return cells


def row_stats(result: Mapping[str, Any]) -> dict[str, Any]:
    """The study's columns of a row beyond :func:`experiments.nmpc_common.cell_stats`."""
    episodes = result["episodes"]
    up = [e["first_fall_time"] - e["first_swing_up_time"] for e in episodes if e["first_fall_time"] is not None]
    rms = {key: pooled_rms(e[key] for e in episodes) for key in ("velocity_error_swing", "velocity_error_capture")}
    return {"up_before_fall_mean": mean_or_none(up), "top_speed_mean": mean_or_none(e["top_speed"] for e in episodes), **rms}


def table(results: Sequence[Mapping[str, Any]]) -> str:
    """Markdown: the ablation's rows, then the injected errors."""
    headers = ["NMPC alone on the experiment plant", "suspect", "held", "time up before the first fall (s)",
               "|θ̇2| entering the top (rad/s)", "velocity error, swing-up / capture region (rad/s)"]  # fmt: skip
    rows = []
    for r in results:
        s = row_stats(r)
        errors = "—" if s["velocity_error_swing"] is None else (
            f"{fmt(s['velocity_error_swing'])} / {fmt(s['velocity_error_capture'])}"
        )
        rows.append([r["row"], r["suspect"], count_text(r["held_rate"], r["n"]), fmt(s["up_before_fall_mean"], ".3f"),
                     fmt(s["top_speed_mean"], ".1f"), errors])  # fmt: skip
    n = results[0]["n"] if results else 0
    return f"### NMPC alone, the paper's three suspects ({n} seeded episodes each)\n\n" + markdown_table(headers, rows) + "\n"


def plot(results: Sequence[Mapping[str, Any]], path: pathlib.Path) -> pathlib.Path:
    """Left: held per row of the ablation; right: held against the velocity error injected near the top."""
    ablation = [r for r in results if r["suspect"] != "injected"]
    fig, axes = figure(1, 2, size=(13.0, 5.0))
    ax = axes[0, 0]
    ax.barh(range(len(ablation)), [r["held_rate"] for r in ablation], color="tab:blue")
    ax.set_yticks(range(len(ablation)), [r["row"] for r in ablation], fontsize=7)
    ax.invert_yaxis()
    ax.set(xlim=(0, 1), xlabel="swung up and held", title="the suspects one at a time")
    ax.axvline(PAPER_HELD, color="k", linestyle=":", linewidth=1, label="the paper: 2 of 4")
    ax.legend(fontsize=7, loc="lower right")
    ax = axes[0, 1]
    for horizon in ("T fixed", "T shortened"):
        curve = [r for r in results if r.get("horizon") == horizon]
        ax.plot([r["bias"] for r in curve], [r["held_rate"] for r in curve], "o-", label=f"ideal, model known, + bias: {horizon}")
    marks = (("washout as an estimator (its error measured), T fixed", "s"),
             ("nmpc-robust: ekf + d compensated, T shortened", "*"))
    for label, marker in marks:
        r = next(r for r in results if r["row"] == label)
        error = row_stats(r)["velocity_error_capture"]
        if error is not None:
            ax.plot([error], [r["held_rate"]], marker, markersize=10, label=f"{label.split(' (')[0].split(':')[0]}: its RMS error")
    ax.axhline(PAPER_HELD, color="k", linestyle=":", linewidth=1, label="the paper's NMPC alone: 2 of 4")
    ax.set(xlabel="velocity error near the top (rad/s)", ylabel="swung up and held", ylim=(-0.02, 1.02),
           title="held against the velocity error near the top")  # fmt: skip
    ax.legend(fontsize=7)
    ax.grid(True, linewidth=0.4, alpha=0.5)
    fig.suptitle("NMPC alone on the experiment plant (1024-count encoders, T = 0.4 s)")
    return save_figure(fig, path)


def main(argv: Sequence[str] | None = None) -> int:
    """Run (or resume) the study, print and write the table, the CSVs and the figure."""
    args = parser(__doc__, DEFAULT_OUT, seeds=50, duration=DURATION).parse_args(argv)
    cells = make_cells()
    results = run_cells(cells, range(args.seeds), args.duration, args.out / "cache" / "nmpc_alone", "nmpc_alone")
    write_sweep(results, META, table(results), args.out / "nmpc_alone", plot, args.out / "nmpc_alone.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
