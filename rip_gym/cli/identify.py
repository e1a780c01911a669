"""Layer 7: ``rip-gym record`` and ``rip-gym identify``, record → identify → control from the command line.

``configure_record`` and ``configure_identify`` each fill a (sub)parser and set its
``run`` to a function ``(args) -> exit code``; bad input raises ``ValueError``.
"""

from __future__ import annotations

import argparse
import sys
import warnings

from rip_gym.cli.options import (
    add_deprecated_episodes,
    add_examples,
    add_key_values,
    add_policy,
    add_seeds,
    chosen_policy,
    chosen_seeds,
    output_file_ending,
    output_folder,
    policies_help,
    real,
)
from rip_gym.envs.make import make_env, parse_overrides
from rip_gym.identification import BASE, Identification, identify, load_runs, record, record_minari, write_csv
from rip_gym.identification.actuator import ActuatorFit
from rip_gym.identification.base import CONVENTION_FIELDS, base_of
from rip_gym.identification.fit import DEFAULT_CUTOFF, DEFAULT_HOLDOUT, DEFAULT_WINDOW
from rip_gym.policies.registry import make_policy

__all__ = ["configure_identify", "configure_record", "format_identification"]


def configure_record(parser: argparse.ArgumentParser) -> None:
    """Options of ``rip-gym record POLICY``."""
    parser.description = (
        "Record seeded episodes of a registered policy as CSV runs (t, u, theta1, theta2, theta1_dot, "
        "theta2_dot: the encoder angles as measured, unwrapped, and the applied torque), one file an "
        "episode, for rip-gym identify; optionally also as a Minari dataset. For identification use the "
        "excitation policy 'excite' with 20 s episodes: --env max_episode_steps=4000."
    )
    add_policy(parser, f"registered policy: {policies_help()}")
    add_seeds(parser, "the episodes, one file each (default 1)", None)
    add_deprecated_episodes(parser)
    add_key_values(parser, "--env", "env keyword, repeatable (max_episode_steps=4000, params=FILE, ...)")
    add_key_values(parser, "--policy-arg", "policy keyword, repeatable (signal='chirp', amplitude=0.15, ...)")
    parser.add_argument(
        "--out", type=output_folder, default="results/record",
        help="folder of the CSV runs (default results/record)",
    )  # fmt: skip
    parser.add_argument(
        "--minari", metavar="DATASET_ID",
        help="also save a Minari dataset (needs the minari extra), e.g. rip-gym/excite-v0; it goes to "
        "MINARI_DATASETS_PATH or ~/.minari/datasets, where minari.load_dataset finds it",
    )  # fmt: skip
    add_examples(
        parser,
        "rip-gym record excite --seeds 2 --env max_episode_steps=4000 --out runs/",
        "rip-gym record nmpc --seed 3 --env params.m2=0.052 --out runs/nmpc",
    )
    parser.set_defaults(run=run_record)


def run_record(args: argparse.Namespace) -> int:
    """Record the episodes and write them."""
    args.policy, seeds = chosen_policy(args), chosen_seeds(args, 1, "record")
    env = make_env(args.env)
    policy = make_policy(args.policy, env, **parse_overrides(args.policy_arg, "--policy-arg"))
    settings = {"policy": args.policy, "policy_args": " ".join(args.policy_arg), "env": " ".join(args.env)}
    if args.minari:
        runs, dataset = record_minari(
            policy, env, args.minari, seeds, 0, settings, algorithm_name=args.policy,
            author="rip-gym record", description=f"rip-gym record {args.policy}; " + "; ".join(
                f"{k}: {v}" for k, v in settings.items() if v
            ),
        )  # fmt: skip
    else:
        runs = record(policy, env, seeds, 0, settings)
    for j, run in enumerate(runs):
        path = write_csv(run, args.out / f"run_{j:03d}.csv")
        print(
            f"{path}: {len(run)} samples of {run.dt * 1e3:g} ms, max |u| {abs(run.u).max():.3f} N·m, "
            f"θ1 in [{run.theta1.min():.2f}, {run.theta1.max():.2f}] rad, "
            f"θ2 in [{run.theta2.min():.2f}, {run.theta2.max():.2f}] rad"
        )
    if args.minari:
        print(
            f"Minari dataset {dataset.id}: {dataset.total_episodes} episode(s), {dataset.total_steps} steps"
        )
    env.close()
    return 0


def configure_identify(parser: argparse.ArgumentParser) -> None:
    """Options of ``rip-gym identify RUN_OR_DIR ...``."""
    parser.description = (
        "Estimate the base parameters of the Appendix-B model (m11 at θ2 = 0 and ±90°, its sin 2θ2 part, "
        "the coupling m12, m22, m2·g·lc2 and the four friction coefficients) from recorded runs, with "
        "standard errors, and a full parameter set for params=FILE; print the fit on held-out data."
    )
    parser.add_argument("runs", nargs="+", metavar="RUN_OR_DIR", help="CSV run files, or folders of them")
    parser.add_argument("--holdout", type=real(0.0, strict=False), default=DEFAULT_HOLDOUT,
                        help=f"share of each run, at its end, held out to measure the fit (default {DEFAULT_HOLDOUT})")  # fmt: skip
    parser.add_argument("--validate", action="append", default=[], metavar="RUN_OR_DIR",
                        help="runs held out whole to measure the fit on (then all of RUN_OR_DIR are fitted)")  # fmt: skip
    parser.add_argument(
        "--reference", default="default", help="parameter preset or file: prior and convention"
    )
    parser.add_argument("--cutoff", type=real(0.0), default=DEFAULT_CUTOFF,
                        help=f"derivative filter cutoff of the linear stage, Hz (default {DEFAULT_CUTOFF:g})")  # fmt: skip
    parser.add_argument("--window", type=real(0.0), default=DEFAULT_WINDOW,
                        help=f"simulation windows of the fit, s (default {DEFAULT_WINDOW:g})")  # fmt: skip
    parser.add_argument("--linear", action="store_true", help="stage 1 (linear least squares) only")
    parser.add_argument(
        "--actuator", action="store_true",
        help="also fit the actuator between the logged command and the plant: its delay (fractional) and "
        "first-order lag, with standard errors; written as the params file's 'actuator' section, which "
        "--env actuator=FILE and --policy-arg actuator=FILE read",
    )  # fmt: skip
    json_file = output_file_ending(".json", "params=FILE recognizes a params file by it")
    parser.add_argument(
        "--json", type=json_file, metavar="OUT.json", help="write params, std, base, base_std and fit as JSON"
    )
    parser.add_argument(
        "--params-out", type=json_file, metavar="FILE.json", help="write a params file for params=FILE"
    )
    parser.add_argument(
        "--plot", type=output_file_ending(".png", "the plot is a PNG"), metavar="OUT.png",
        help="plot measured against re-simulated held-out angles",
    )  # fmt: skip
    add_examples(
        parser,
        "rip-gym identify runs/ --params-out rig.json --json identify.json --plot identify.png",
        "rip-gym identify runs/run_000.csv --actuator --params-out rig.json --validate runs/run_001.csv",
    )
    parser.set_defaults(run=run_identify)


def run_identify(args: argparse.Namespace) -> int:
    """Identify, print the estimates and the fit, write the requested files."""
    _check_outputs(args)
    runs = load_runs(args.runs)
    holdout = load_runs(args.validate) if args.validate else args.holdout
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        ident = identify(runs, holdout, reference=args.reference, cutoff=args.cutoff, window=args.window,
                         refine=not args.linear, actuator=args.actuator)  # fmt: skip
    print(format_identification(ident, len(runs)))
    for warning in caught:
        print(f"rip-gym identify: warning: {warning.message}", file=sys.stderr)
    if args.json:
        print(f"report: {ident.save(args.json)}")
    if args.params_out:
        also = ", --env actuator=FILE" if ident.actuator is not None else ""
        print(
            f"params: {ident.save(args.params_out, params_only=True)} (--env params=FILE, --policy-arg params=FILE{also})"
        )
    if args.plot:
        from rip_gym.identification.plot import plot_fit

        print(f"plot: {plot_fit(ident, args.plot, title='rip-gym identify: held-out data')}")
    return 0


def _check_outputs(args: argparse.Namespace) -> None:
    """Raise ValueError, before the fit, for outputs that could not all be written."""
    given = [(option, path) for option, path in (("--json", args.json), ("--params-out", args.params_out),
                                                  ("--plot", args.plot)) if path is not None]  # fmt: skip
    for k, (option, path) in enumerate(given):
        for other, same in given[k + 1 :]:
            if path.resolve() == same.resolve():
                raise ValueError(f"{option} and {other} name the same file, {path}: give each its own")
    if args.actuator and args.linear:
        raise ValueError("--actuator is fitted by the simulation-error stage, which --linear leaves out; give one")
    if args.plot is not None and args.holdout == 0 and not args.validate:
        raise ValueError("--plot shows the held-out data, and there is none: --holdout 0 without --validate")


def format_identification(ident: Identification, runs: int) -> str:
    """The estimates ± standard errors beside the reference's, the derived set and the fit."""
    reference = dict(zip(BASE, base_of(ident.reference)))
    stage = "linear least squares and simulation error" if ident.fit["refined"] else "linear least squares"
    lines = [
        f"identified from {runs} run(s) by {stage} in {ident.fit['time_s']:.2f} s",
        f"{'base parameter':<15}{'estimate':>12}  {'± std':<10}{'reference':>12}{'ratio':>8}",
    ]
    for name in BASE:
        value, std, ref = ident.base[name], ident.base_std[name], reference[name]
        ratio = f"{value / ref:8.3f}" if ref else f"{'-':>8}"
        flag = "  (not excited)" if name in ident.not_excited else ""
        lines.append(f"{name:<15}{value:12.5g}  ± {std:<8.2g}{ref:12.5g}{ratio}{flag}")
    kept = ", ".join(CONVENTION_FIELDS)
    lines.append(f"parameter set ({kept} kept from the reference; see rip_gym.identification.base):")
    fields = [
        f"{name} {value:.5g}" + (f" ± {ident.std[name]:.2g}" if ident.std[name] is not None else "")
        for name, value in ident.params.as_dict().items()
        if name not in CONVENTION_FIELDS
    ]
    lines += ["  " + ", ".join(fields[i : i + 4]) for i in range(0, len(fields), 4)]
    fit = ident.fit
    if ident.actuator is not None:
        lines += _actuator_lines(ident.actuator)
    if fit["windows"]:
        percent = ", ".join(
            f"{label} {fit[name]:.1f} %" if fit[name] is not None else f"{label} - (does not move)"
            for name, label in (("theta1", "θ1"), ("theta2", "θ2"))
        )
        lines.append(
            f"fit on held-out data (free simulation, {fit['windows']} window(s) of {fit['window_s']:g} s): {percent}"
        )
    else:
        lines.append(f"fit on held-out data: none (no held-out window of {fit['window_s']:g} s)")
    return "\n".join(lines)


def _actuator_lines(fit: ActuatorFit) -> list[str]:
    """The fitted actuator, and what the data do not determine."""
    lines = [
        f"actuator: action_delay {1e3 * fit.delay:.3f} ± {1e3 * fit.delay_std:.2g} ms, "
        f"torque_lag {1e3 * fit.lag:.3f} ± {1e3 * fit.lag_std:.2g} ms (correlation {fit.correlation:+.3f})",
        "  sensor_delay: not determined (a record of commands and angles shows only the sum of the "
        "measurement's and the command's delays); the sum is action_delay, sensor_delay written as 0",
    ]
    if not fit.told_apart:
        lines.append(f"  the data do not tell the delay from the lag: only their sum, "
                     f"{1e3 * (fit.delay + fit.lag):.3f} ± {1e3 * fit.total_std:.2g} ms, is determined")  # fmt: skip
    return lines
