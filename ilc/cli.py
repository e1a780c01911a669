"""Plugin ilc, layer 7: learn the ILC swing-up on the plant alone, one line per trial.

``rip-gym learn`` saves the run after every trial, to ``OUT/learned.json``
(`RUN_FILE`). The command's options and its action, for ``rip_gym.cli.main`` to
mount as a subcommand:

    from ilc.cli import configure_parser
    configure_parser(subparsers.add_parser("learn"))   # sets ``run`` as the action

The trials run on `ilc.trials.DEFAULT_ENV` (the paper's Euler velocity
estimates, angle observations) with the ``--env`` overrides on top; the ILC settings
take the env's dt and torque limit ([`ilc.learning.settings_for`][]) under the
``--preset`` (`ilc.learning.PRESETS`: ``default`` or ``paper``), whose basis
``--basis``, ``--basis-size`` and ``--pole`` change when given. The run file
([`ilc.runfile.save_run`][], written atomically after every trial) holds the
settings and the learned feedforward; ``rip-gym evaluate ilc --policy-arg
path=OUT/learned.json`` plays it.
"""

from __future__ import annotations

import argparse
import pathlib
import sys

from tqdm import tqdm

from ilc.learning import PRESETS, learn_on, options_for, settings_for
from ilc.runfile import LearningOptions, LearningRun, summary
from ilc.trials import DEFAULT_ENV, TrialRecord
from rip_gym.cli.options import add_examples, add_key_values, integer, output_folder, real
from rip_gym.envs.make import make_env

__all__ = ["DEFAULT_OUT", "DESCRIPTION", "RUN_FILE", "configure_parser", "format_trial", "run"]

#: What ``rip-gym learn --help`` says it does.
DESCRIPTION = (
    "Learn the ILC swing-up on the plant (Jung & Wen 2003, Section 2): one line per trial, "
    "the run saved after every trial."
)
#: Bases of ``--basis``: those whose fields are N and, for Laguerre, the pole a.
_CLI_BASES = ("fourier", "laguerre")
#: Default output folder of ``rip-gym learn``.
DEFAULT_OUT = "results/ilc"
#: The run file's name in the output folder.
RUN_FILE = "learned.json"


def configure_parser(parser: argparse.ArgumentParser) -> None:
    """Add the options of ``rip-gym learn`` to `parser` and set [`run`][ilc.cli.run] as its ``run``."""
    parser.description = parser.description or DESCRIPTION
    add_key_values(parser, "--env", "env keyword of the learning plant, repeatable (params.m2=0.05, dt=0.004)")
    parser.add_argument("--seed", type=integer(0), default=0, help="seed of the trials' starts (default 0)")
    parser.add_argument(
        "--out", type=output_folder, default=DEFAULT_OUT,
        help=f"output folder of the run file {RUN_FILE} (default {DEFAULT_OUT}); an existing one is "
        "continued with --resume, never overwritten",
    )  # fmt: skip
    parser.add_argument(
        "--resume", action="store_true", help=f"continue OUT/{RUN_FILE} if it exists (same configuration)"
    )
    default_trials = LearningOptions().max_trials
    parser.add_argument(
        "--max-trials", type=integer(1), default=default_trials, help=f"trials at most (default {default_trials})"
    )
    parser.add_argument(
        "--preset", choices=sorted(PRESETS), default="default",
        help="ILC settings and update: default (Laguerre N=30, capped update, the default) "
        "or paper (Section 5.1: Laguerre N=10, a=0.9 per sample, the paper's update)",
    )  # fmt: skip
    parser.add_argument(
        "--basis", choices=_CLI_BASES, default=None,
        help="basis of the input (default the preset's, laguerre)",
    )  # fmt: skip
    parser.add_argument(
        "--basis-size", type=integer(1), default=None,
        help="number of basis functions N (default the preset's: 30, paper 10)",
    )  # fmt: skip
    parser.add_argument(
        "--pole", type=real(0.0), default=None,
        help="Laguerre pole a (default the preset's, 0.9; ignored for fourier)",
    )  # fmt: skip
    parser.add_argument("--no-progress", action="store_true", help="no progress bar (the trial lines stay)")
    add_examples(
        parser,
        "rip-gym learn --max-trials 10 --out results/ilc",
        "rip-gym learn --preset paper --env params.m2=0.05 --out results/ilc-paper",
    )
    parser.set_defaults(run=run)


def format_trial(record: TrialRecord) -> str:
    """One line on a trial: its end-point error and whether the balancer captured it."""
    t = record.trial
    capture = f"yes, balancer from {t.capture_time:.2f} s" if t.captured else "no"
    return (
        f"trial {t.index}: ‖D e‖ = {t.error_norm:.4f} rad, max|u| {t.max_abs_torque:.3f} N·m, "
        f"step {t.step:.3g}, captured: {capture}"
    )


def run(args: argparse.Namespace) -> int:
    """Learn with the options of [`configure_parser`][ilc.cli.configure_parser]; print a line per trial and the file.

    Returns
    -------
    int
        0, also when not captured within ``--max-trials`` (the summary says so); 130
        if interrupted (the trials so far are saved: ``--resume`` goes on).

    Raises
    ------
    ValueError
        If ``--out`` holds a run and ``--resume`` is not given: as ``rip-gym train``,
        a run is continued or left alone, never overwritten.
    """
    path = pathlib.Path(args.out) / RUN_FILE
    if path.exists() and not args.resume:
        raise ValueError(f"{path} holds a run already: pass --resume to continue it, or another --out")
    env = make_env(args.env, **DEFAULT_ENV)  # only read for its configuration
    try:
        settings = settings_for(env, args.preset)
        settings = settings.replace(basis=_basis_fields(args, settings.basis.settings()))
        options = options_for(args.preset, max_trials=args.max_trials)
        try:
            learned = learn_on(
                env, args.seed, options, settings, path=path, resume=args.resume,
                progress=False if args.no_progress else None, on_trial=_print_trial,
            )  # fmt: skip
        except KeyboardInterrupt:
            print(f"rip-gym learn: interrupted; trials so far in {path} (see --resume)", file=sys.stderr)
            return 130
    finally:
        env.close()
    _report(learned, path)
    return 0


def _print_trial(record: TrialRecord) -> None:
    tqdm.write(format_trial(record))  # above the progress bar, which stays at the bottom


def _basis_fields(args: argparse.Namespace, preset: dict[str, object]) -> dict[str, object]:
    """The `preset` basis's settings with the ``--basis``, ``--basis-size`` and ``--pole`` given."""
    kind = args.basis or preset["kind"]
    fields: dict[str, object] = dict(preset) if kind == preset["kind"] else {"kind": kind}
    if args.basis_size is not None:
        fields["n_functions"] = args.basis_size
    fields.setdefault("n_functions", preset["n_functions"])
    if kind == "laguerre" and args.pole is not None:  # the only basis with a pole
        fields["pole"] = args.pole
    return fields


def _report(learned: LearningRun, out: pathlib.Path) -> None:
    print(summary(learned))
    if learned.trials and learned.captured_at is None:
        print(f"not captured within {learned.options.max_trials} trials; --resume --max-trials N goes on")
    print(f"run file: {out}")
