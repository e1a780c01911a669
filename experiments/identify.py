"""System identification on simulated rigs with hidden parameters (issue 11's goals).

Run: ``python -m experiments.identify [--rigs N] [--seeds N] [--seconds FIT VALIDATE] [--out DIR]``.
For each rig, drawn by :func:`hidden_rig` (masses and lengths ±20 % of ``"default"``, the
inertias scaled with them, each friction coefficient ×0.5–2):

1. 20 s of the ``excite`` multisine at 5 ms with 1024-count encoders, recorded from
   the env (the angles as measured, the applied torque), and a second 10 s run of
   another realization held out for the fit (``--seconds`` sets the two lengths);
2. :func:`rip_gym.identification.identify` on the first; its base parameters
   against the rig's, its free-simulation fit on the held-out run and its wall time;
3. NMPC + balancer (``make_policy("nmpc", env, params=...)``) on the rig, built
   from the identified parameters and from the true ones, over the same seeds.

One more rig is simulated independently of rip-gym's plant: :func:`independent_run`
integrates the Appendix-B equations in Lagrange form, written here from the paper's
formulas (``/work/shared/paper/NOTES.md``) rather than taken from ``rip_gym.model``,
with ``scipy.integrate.solve_ivp`` (DOP853, tight tolerances) and a smooth Coulomb law
Fc tanh(θ̇/ε); its angles are quantized to 1024 counts, the runs are written as CSV
files, read back, and identified like the others.

Writes ``identify.md`` (the tables), ``identify.csv`` (true against estimated, per
rig and base parameter), ``control.csv``, ``identify.png`` (measured against
re-simulated angles of one held-out run) and the independent rig's CSV runs, under
``results/identify/``.
"""

from __future__ import annotations

import argparse
import csv
import io
import math
import pathlib
import time
import warnings
from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
import scipy.integrate

import rip_gym
from experiments.machine import machine_summary
from rip_gym.evaluation.episodes import run_episode
from rip_gym.evaluation.evaluate import episode_metrics
from rip_gym.files import atomic_open
from rip_gym.identification import BASE, Identification, Run, base_of, identify, read_csv, record, write_csv
from rip_gym.identification.base import scales
from rip_gym.identification.plot import plot_fit
from rip_gym.model.params import PRESETS, PendulumParams
from rip_gym.policies.excite import ExcitationPolicy
from rip_gym.policies.registry import make_policy

__all__ = [
    "GOALS",
    "INCIDENTAL",
    "INERTIAL",
    "hidden_rig",
    "independent_run",
    "main",
    "base_errors",
    "relative_errors",
    "simulated_runs",
]

DT = 0.005
COUNTS = 1024
FIT_SECONDS = 20.0
VALIDATION_SECONDS = 10.0
#: Relative spread of the masses and lengths, and the range of the friction factors.
SPREAD = 0.2
FRICTION_RANGE = (0.5, 2.0)
#: The goals: largest relative error per group of base parameters, and the least fit (%).
GOALS = {"inertia and gravity": 0.03, "Fv1": 0.10, "Fc1": 0.20, "fit": 90.0, "seconds": 10.0}
INERTIAL = ("m11_0", "m11_90", "m12_s", "m22", "mgl")
#: Base parameters that are zero or nearly so on these rigs (products of inertia, the
#: pendulum's Coulomb friction, the arm's spring and constant torque): their error is taken over their size, not their value.
INCIDENTAL = ("m11_sc", "m12_c", "Fc2", "Ks1", "tau1")
#: Speed (rad/s) of the independent plant's smooth Coulomb law Fc tanh(θ̇/ε).
COULOMB_EPS = 0.01


def hidden_rig(rng: np.random.Generator, reference: PendulumParams = PRESETS["default"]) -> PendulumParams:
    """A rig unlike `reference`: each mass and length ×U(1 ± SPREAD), each link's inertias
    scaled by its mass × (centre-of-mass factor)², each friction coefficient ×U(0.5, 2)
    (log-uniform). A draw that is not physical (a centre of mass beyond its link's
    end) is drawn again."""
    while True:
        p = reference.as_dict()
        mass = {i: rng.uniform(1 - SPREAD, 1 + SPREAD) for i in (1, 2)}
        length = {name: rng.uniform(1 - SPREAD, 1 + SPREAD) for name in ("l1", "lc1", "l2", "lc2")}
        p["m1"] *= mass[1]
        p["m2"] *= mass[2]
        for name, factor in length.items():
            p[name] *= factor
        p["I33_1"] *= mass[1] * length["lc1"] ** 2
        for name in ("I11_2", "I22_2", "I33_2", "I12_2", "I13_2", "I23_2"):
            p[name] *= mass[2] * length["lc2"] ** 2
        for name in ("Fv1", "Fc1", "Fv2", "Fc2"):
            p[name] *= math.exp(rng.uniform(*np.log(FRICTION_RANGE)))
        try:
            return PendulumParams(**p)
        except ValueError:
            continue


def rig_env(params: PendulumParams, seconds: float, **settings: Any) -> gym.Env:
    """The env on the rig (1024-count encoders and washout rates, its defaults) for `seconds`."""
    return gym.make(rip_gym.ENV_ID, params=params, max_episode_steps=round(seconds / DT), dt=DT, **settings)


def simulated_runs(
    params: PendulumParams, seed: int, lengths: tuple[float, float] = (FIT_SECONDS, VALIDATION_SECONDS)
) -> tuple[Run, Run]:
    """An excitation run to fit and one of another realization to validate on, of `lengths`
    seconds (by default 20 s and 10 s)."""
    runs = []
    for k, seconds in enumerate(lengths):
        env = rig_env(params, seconds, obs_mode="angles")
        runs += record(ExcitationPolicy(env, seed=2 * seed + k), env, 1, seed=2 * seed + k)
    return runs[0], runs[1]


def _mass(p: PendulumParams, th2: float) -> tuple[np.ndarray, np.ndarray]:
    """M(θ2) and dM/dθ2 from the paper's formulas (NOTES.md, Appendix B)."""
    s, c = math.sin(th2), math.cos(th2)
    m11 = p.m1 * p.lc1**2 + p.I33_1 + p.m2 * (p.l1**2 + p.lc2**2 * c * c) + p.I22_2 * s * s + p.I33_2 * c * c
    m11 += 2 * s * c * p.I23_2
    m12 = -p.m2 * p.l1 * p.lc2 * s + p.I12_2 * s + p.I13_2 * c
    m22 = p.m2 * p.lc2**2 + p.I11_2
    d11 = 2 * s * c * (p.I22_2 - p.I33_2 - p.m2 * p.lc2**2) + 2 * (c * c - s * s) * p.I23_2
    d12 = -p.m2 * p.l1 * p.lc2 * c + p.I12_2 * c - p.I13_2 * s
    return np.array([[m11, m12], [m12, m22]]), np.array([[d11, d12], [d12, 0.0]])


def _lagrange(p: PendulumParams, x: np.ndarray, u: float) -> np.ndarray:
    """ẋ of x = (θ1, θ2, θ̇1, θ̇2): M θ̈ = (u, 0) − Ṁ θ̇ + ½ (0, θ̇ᵀ M' θ̇) − G − F, smooth Coulomb."""
    w = x[2:]
    mass, dmass = _mass(p, x[1])
    friction = np.array([p.Fv1, p.Fv2]) * w + np.array([p.Fc1, p.Fc2]) * np.tanh(w / COULOMB_EPS)
    gravity = np.array([0.0, p.m2 * p.g * p.lc2 * math.cos(x[1])])
    rhs = np.array([u, 0.0]) - dmass @ w * w[1] + np.array([0.0, 0.5 * w @ dmass @ w]) - gravity - friction
    return np.concatenate([w, np.linalg.solve(mass, rhs)])


def independent_run(params: PendulumParams, seconds: float, seed: int, torque_limit: float = 0.45) -> Run:
    """The excitation run on a plant integrated by ``solve_ivp``, not by rip-gym's simulator.

    The ``excite`` policy closes its centring loop on the quantized angles and on
    Euler-difference rates through a first-order low-pass (time constant 10 ms); the
    torque is held over each 5 ms step, as a real-time loop applies it.
    """
    env = rig_env(params, seconds)  # only for the policy's dt and torque limit
    policy = ExcitationPolicy(env, seed=seed)
    rng = np.random.default_rng(seed)
    x = np.array([0.0, -np.pi / 2, 0.0, 0.0]) + rng.uniform(-0.05, 0.05, 4)
    q = 2 * np.pi / COUNTS
    n = round(seconds / DT)
    t, u, y = DT * np.arange(n), np.empty(n), np.empty((n, 2))
    rate, pole = np.zeros(2), math.exp(-DT / 0.01)
    for k in range(n):
        y[k] = q * np.round(x[:2] / q)
        if k:
            rate = pole * rate + (1 - pole) * (y[k] - y[k - 1]) / DT
        u[k] = np.clip(policy.act(np.concatenate([y[k], rate])), -torque_limit, torque_limit)
        sol = scipy.integrate.solve_ivp(
            lambda _, s, torque=u[k]: _lagrange(params, s, torque),
            (0.0, DT),
            x,
            method="DOP853",
            rtol=1e-9,
            atol=1e-12,
        )
        x = sol.y[:, -1]
    return Run(
        t=t, u=u, theta1=y[:, 0], theta2=y[:, 1], settings={"source": "experiments.identify solve_ivp"}
    )


def relative_errors(ident: Identification, truth: PendulumParams) -> dict[str, float]:
    """(estimate − true)/true per base parameter; for the :data:`INCIDENTAL` ones, the
    error over the parameter's size (``base.scales``)."""
    return base_errors(ident.base, ident.reference, truth)


def base_errors(base: Mapping[str, float], reference: PendulumParams, truth: PendulumParams) -> dict[str, float]:
    """:func:`relative_errors` of estimated base parameters `base` (by name), fitted with `reference`."""
    true, size = base_of(truth), scales(reference)
    return {n: (base[n] - t) / (s if n in INCIDENTAL else abs(t)) for n, t, s in zip(BASE, true, size)}


def goals_met(errors: dict[str, float], ident: Identification, seconds: float) -> dict[str, bool]:
    """Each goal of :data:`GOALS` for one rig."""
    fit = min(ident.fit["theta1"] or -np.inf, ident.fit["theta2"] or -np.inf)
    return {
        "inertia and gravity": max(abs(errors[n]) for n in INERTIAL) <= GOALS["inertia and gravity"],
        "Fv1": abs(errors["Fv1"]) <= GOALS["Fv1"],
        "Fc1": abs(errors["Fc1"]) <= GOALS["Fc1"],
        "fit": fit >= GOALS["fit"],
        "seconds": seconds <= GOALS["seconds"],
    }


def control_successes(truth: PendulumParams, model: PendulumParams, seeds: Sequence[int]) -> int:
    """Episodes of 5 s in which NMPC + balancer built on `model` swings the rig up and holds it."""
    env = rig_env(truth, 5.0, obs_mode="angles")
    policy = make_policy("nmpc", env, params=model)
    return sum(episode_metrics(run_episode(env, policy, seed=s))["swung_up"] for s in seeds)


def _identify_timed(run: Run, validation: Run) -> tuple[Identification, float, list[str]]:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        started = time.perf_counter()
        ident = identify([run], holdout=[validation])
        seconds = time.perf_counter() - started
    return ident, seconds, [str(w.message) for w in caught]


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rigs", type=int, default=6, help="simulated rigs (default 6)")
    parser.add_argument("--seeds", type=int, default=5, help="control episodes per rig and model (default 5)")
    parser.add_argument("--out", default="results/identify", help="output folder")
    parser.add_argument("--seed", type=int, default=0, help="seed of the rigs (default 0)")
    parser.add_argument("--seconds", type=float, nargs=2, default=(FIT_SECONDS, VALIDATION_SECONDS),
                        metavar=("FIT", "VALIDATE"),
                        help=f"each rig's runs (default {FIT_SECONDS:g} and {VALIDATION_SECONDS:g})")  # fmt: skip
    args = parser.parse_args(argv)
    out = pathlib.Path(args.out)
    rng = np.random.default_rng(args.seed)
    # Compile first, so that the times are the fit's.
    identify([simulated_runs(PRESETS["default"], 0, args.seconds)[0]], holdout=0.2)
    rows, control, first = [], [], None
    rigs = [hidden_rig(rng) for _ in range(args.rigs + 1)]
    for i, truth in enumerate(rigs):
        independent = i == args.rigs
        if independent:
            for k, seconds in enumerate(args.seconds):
                write_csv(
                    independent_run(truth, seconds, seed=1000 + k), out / "independent" / f"run_{k}.csv"
                )
            run, validation = (read_csv(out / "independent" / f"run_{k}.csv") for k in range(2))
        else:
            run, validation = simulated_runs(truth, seed=i, lengths=args.seconds)
        ident, seconds, messages = _identify_timed(run, validation)
        first = first or ident
        errors = relative_errors(ident, truth)
        met = goals_met(errors, ident, seconds)
        rows.append({"rig": "independent" if independent else str(i), "truth": truth, "ident": ident,
                     "errors": errors, "seconds": seconds, "met": met, "warnings": messages})  # fmt: skip
        seeds = range(args.seeds)
        control.append({
            "rig": rows[-1]["rig"],
            "true": control_successes(truth, truth, seeds),
            "identified": control_successes(truth, ident.params, seeds),
            "default": control_successes(truth, PRESETS["default"], seeds),
            "episodes": args.seeds,
        })  # fmt: skip
        print(_rig_line(rows[-1], control[-1]), flush=True)
    _write(out, rows, control)
    plot_fit(first, out / "identify.png", title="rig 0: held-out run, measured and re-simulated")
    print(f"tables: {out / 'identify.md'}")
    return 0


def _rig_line(row: dict[str, Any], ctrl: dict[str, Any]) -> str:
    e, fit = row["errors"], row["ident"].fit
    worst = max(INERTIAL, key=lambda n: abs(e[n]))
    return (
        f"rig {row['rig']}: worst inertial {worst} {e[worst]:+.2%}, Fv1 {e['Fv1']:+.2%}, Fc1 {e['Fc1']:+.2%}; "
        f"fit θ1 {fit['theta1']:.1f} % θ2 {fit['theta2']:.1f} %; {row['seconds']:.2f} s; "
        f"NMPC swung up {ctrl['identified']}/{ctrl['episodes']} identified, {ctrl['true']}/{ctrl['episodes']} true, "
        f"{ctrl['default']}/{ctrl['episodes']} default"
        + (f"; warnings: {row['warnings']}" if row["warnings"] else "")
    )


def _write(out: pathlib.Path, rows: list[dict[str, Any]], control: list[dict[str, Any]]) -> None:
    table = io.StringIO()
    writer = csv.writer(table)
    writer.writerow(["rig", "parameter", "true", "estimate", "std", "linear", "relative_error"])
    for row in rows:
        true = dict(zip(BASE, base_of(row["truth"])))
        ident = row["ident"]
        for n in BASE:
            writer.writerow([row["rig"], n, f"{true[n]:.6g}", f"{ident.base[n]:.6g}", f"{ident.base_std[n]:.3g}",
                             f"{ident.linear[n]:.6g}", f"{row['errors'][n]:.3e}"])  # fmt: skip
    ctrl = io.StringIO()
    cw = csv.writer(ctrl)
    cw.writerow(["rig", "episodes", "true", "identified", "default"])
    for c in control:
        cw.writerow([c["rig"], c["episodes"], c["true"], c["identified"], c["default"]])
    for name, text in (("identify.csv", table.getvalue()), ("control.csv", ctrl.getvalue()),
                       ("identify.md", _markdown(rows, control))):  # fmt: skip
        with atomic_open(out / name) as fh:
            fh.write(text.encode())


def _markdown(rows: list[dict[str, Any]], control: list[dict[str, Any]]) -> str:
    lines = [
        f"Machine: {machine_summary()}",
        "",
        "Relative error of each base parameter (estimate − true)/true, %:",
        "",
    ]
    lines.append("| rig | " + " | ".join(BASE) + " | fit θ1 % | fit θ2 % | time s | goals |")
    lines.append("|---" * (len(BASE) + 5) + "|")
    for row in rows:
        fit = row["ident"].fit
        goals = (
            "all"
            if all(row["met"].values())
            else "missed: " + ", ".join(k for k, v in row["met"].items() if not v)
        )
        lines.append(
            f"| {row['rig']} | "
            + " | ".join(f"{100 * row['errors'][n]:+.2f}" for n in BASE)
            + f" | {fit['theta1']:.1f} | {fit['theta2']:.1f} | {row['seconds']:.2f} | {goals} |"
        )
    lines += ["", f"({', '.join(INCIDENTAL)} are zero or nearly so on these rigs: their error is over their size, "
              + "`rip_gym.identification.base.scales`.)", "",
              "NMPC + balancer swung up and held, of the episodes per rig:", "",
              "| rig | true parameters | identified | `\"default\"` |", "|---|---|---|---|"]  # fmt: skip
    lines += [f"| {c['rig']} | {c['true']}/{c['episodes']} | {c['identified']}/{c['episodes']} | "
              f"{c['default']}/{c['episodes']} |" for c in control]  # fmt: skip
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    raise SystemExit(main())
