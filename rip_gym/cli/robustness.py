"""Layer 7: ``rip-gym robustness``, controllers scored on sweeps of one factor each.

The suite and its scores are [`rip_gym.evaluation.robustness`][]'s.
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time

from rip_gym.cli.compare import exit_status, interrupted
from rip_gym.cli.options import (
    POLICY_SPECS_HELP,
    add_cached_output,
    add_examples,
    add_jobs,
    add_key_values,
    add_seeds,
    integer,
    policy_specs,
    seed_list,
)
from rip_gym.envs.make import parse_env_overrides
from rip_gym.evaluation.compare import OK
from rip_gym.evaluation.robustness import (
    CRITERIA,
    DEFAULT_OUT,
    DFKI_CRITERIA,
    DFKI_OUT,
    PROTOCOL_SUCCESS,
    PROTOCOLS,
    DEFAULT_POLICIES,
    LEVELS,
    QUICK_DFKI_RUNS,
    QUICK_LEVELS,
    REPETITIONS,
    SUCCESS_RULES,
    chosen_criteria,
    describe,
    format_leaderboard,
    load_leaderboard,
    robustness,
    write_figures,
    write_leaderboard,
)

__all__ = ["configure", "run"]


def _criteria(text: str) -> list[str]:
    names = [name.strip() for name in text.split(",") if name.strip()]
    known = {c.name for suite in PROTOCOLS.values() for c in suite}
    try:  # against every protocol's here; against the one asked for once it is known (run)
        if not names or not set(names) <= known:
            chosen_criteria(names)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None
    return names


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the options of ``rip-gym robustness`` to `parser` and set [`run`][rip_gym.cli.robustness.run] as its ``run``."""
    parser.description = (
        f"{parser.description}\n\nThe criteria (each {LEVELS} levels by default):\n"
        + "\n".join(f"  {describe(c)}" for c in CRITERIA)
        + "\n\nWith --protocol dfki, DFKI's six as their benchmark runs them:\n"
        + "\n".join(f"  {describe(c)}" for c in DFKI_CRITERIA)
    )
    parser.add_argument(
        "--protocol", choices=list(PROTOCOLS), default="rip-gym",
        help="rip-gym: the criteria above (default); dfki: DFKI's six criteria as their robustness v2 "
        f"benchmark defines them, on this plant (output default {DFKI_OUT})",
    )  # fmt: skip
    parser.add_argument(
        "--policies", type=policy_specs, metavar="A,B,...",
        help=f"{POLICY_SPECS_HELP} (default: {','.join(DEFAULT_POLICIES)})",
    )  # fmt: skip
    parser.add_argument(
        "--no-told", action="store_true",
        help="no rows told the level's actuator: by default each model-based policy also has one "
        "(nmpc+actuator: actuator='env', run on the levels with a delay or a lag)",
    )  # fmt: skip
    parser.add_argument(
        "--criteria",
        type=_criteria,
        metavar="A,B,...",
        help="comma-separated criteria, as listed above (default: all)",
    )
    parser.add_argument(
        "--quick", action="store_true",
        help=f"{QUICK_LEVELS} levels a sweep and 1 repetition, unless --levels or --seeds say otherwise",
    )  # fmt: skip
    parser.add_argument(
        "--levels", type=integer(2), metavar="N", help=f"levels of each sweep (default {LEVELS})"
    )
    add_seeds(parser, f"the repetitions of every level (default {REPETITIONS}; --quick: 1)", None)
    parser.add_argument(
        "--success", choices=SUCCESS_RULES,
        help="held: swung up and held to the end (rip-gym's, its default); final: the final state within "
        "DFKI's tolerance (0.35 rad of upright, both joints below 1 rad/s; --protocol dfki's default)",
    )  # fmt: skip
    parser.add_argument(
        "--redraw", action="store_true",
        help="run nothing: draw curves.png and scores.png again from OUT/leaderboard.json, a saved run's",
    )  # fmt: skip
    add_key_values(parser, "--env", "env keyword under every level's, repeatable (a level sets its own)")
    add_jobs(parser, "tasks")
    add_cached_output(parser, DEFAULT_OUT)
    add_examples(
        parser,
        "rip-gym robustness --quick",
        "rip-gym robustness --policies nmpc,nmpc:release=0.4,energy --criteria time-delay,perturbations",
    )
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """``rip-gym robustness``: run the suite, print the leaderboard, write the outputs.

    Returns the exit status of [`rip_gym.cli.compare.run`][], for the same reasons;
    raises ValueError for an unknown policy or a policy argument its entry point does
    not take, before anything runs.
    """
    dfki = args.protocol == "dfki"
    out = DFKI_OUT if dfki and args.out == DEFAULT_OUT else args.out
    if args.redraw:
        return _redraw(out)
    if dfki and args.seeds is not None:
        raise ValueError(
            "--seeds sets rip-gym's repetitions; --protocol dfki repeats each criterion as DFKI does "
            "(1, 10 or 50 runs; --quick: at most 10); allowed: --seed, the first reset seed"
        )
    chosen_criteria(args.criteria, args.protocol)
    count = 1 if args.quick else REPETITIONS
    repetitions = seed_list(count if args.seeds is None else args.seeds, args.seed)
    levels = args.levels or (QUICK_LEVELS if args.quick else LEVELS)
    start = time.perf_counter()
    try:
        board = robustness(
            args.policies or DEFAULT_POLICIES, args.criteria, levels, repetitions,
            args.success or PROTOCOL_SUCCESS[args.protocol], workers=args.workers, out=out,
            progress=False if args.no_progress else None, fresh=args.fresh, backend=args.backend,
            address=args.address, env=parse_env_overrides(args.env), protocol=args.protocol,
            max_repetitions=QUICK_DFKI_RUNS if dfki and args.quick else None, told=not args.no_told,
        )  # fmt: skip
    except KeyboardInterrupt:
        return interrupted("robustness", out)
    wall = time.perf_counter() - start
    print(format_leaderboard(board))
    results = board["results"]
    if not any(r["status"] == OK for r in results):
        print(f"\nno task ran; nothing written to {out}", file=sys.stderr)
        return 1
    episodes = sum(len(r.get("episodes", ())) for r in results)
    print(f"\n{len(board['rows'])} policies, {len(results)} tasks, {episodes} episodes in {wall:.1f} s")
    for name, path in write_leaderboard(board, out).items():
        print(f"{name}: {path}")
    return exit_status(results, args.policies is not None)


def _redraw(out: str) -> int:
    """``--redraw``: the figures of the run saved in `out`, drawn again; raises OSError or
    ValueError (exit 2, one line) if `out` holds no saved leaderboard."""
    board = load_leaderboard(pathlib.Path(out) / "leaderboard.json")
    for name, path in write_figures(board, out).items():
        print(f"{name}: {path}")
    return 0
