"""Layer 7: ``rip-gym compare``, every policy in every scenario over the same seeds (:mod:`rip_gym.evaluation.compare`)."""

from __future__ import annotations

import argparse
import time

from rip_gym.evaluation.compare import DEFAULT_OUT, compare, format_table, load_scenarios, write_outputs
from rip_gym.policies.registry import policy_names

__all__ = ["configure", "run"]


def _names(text: str) -> list[str]:
    return [name.strip() for name in text.split(",") if name.strip()]


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the options of ``rip-gym compare`` to `parser` and set :func:`run` as its ``run``."""
    parser.add_argument(
        "--policies",
        type=_names,
        metavar="A,B,...",
        help="comma-separated policy names (default: all registered)",
    )
    parser.add_argument(
        "--scenarios", metavar="FILE", help="TOML file of scenarios (default: the shipped ones)"
    )
    parser.add_argument("--seeds", type=int, default=20, help="episodes per policy and scenario (default 20)")
    parser.add_argument(
        "--seed", type=int, default=0, help="seed of the first episode; episode j uses seed + j"
    )
    parser.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    parser.add_argument("--out", default=DEFAULT_OUT, help=f"output folder (default {DEFAULT_OUT})")
    parser.add_argument("--fresh", action="store_true", help="ignore the cached results in OUT/cache")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """``rip-gym compare``: run the comparison, print the table, write the outputs.

    Raises
    ------
    ValueError
        For a bad scenario file, an unknown policy, ``--seeds < 1`` or ``--workers < 1``.
    """
    if args.seeds < 1:
        raise ValueError(f"--seeds must be >= 1, got {args.seeds}")
    scenarios = load_scenarios(args.scenarios)
    policies = args.policies or policy_names()
    start = time.perf_counter()
    results = compare(
        policies,
        scenarios,
        range(args.seed, args.seed + args.seeds),
        workers=args.workers,
        out=args.out,
        progress=False if getattr(args, "no_progress", False) else None,
        fresh=args.fresh,
    )
    wall = time.perf_counter() - start
    paths = write_outputs(results, args.out, scenarios)
    print(format_table(results))
    print(f"\n{len(policies)} policies × {len(scenarios)} scenarios × {args.seeds} seeds in {wall:.1f} s")
    for name, path in paths.items():
        print(f"{name}: {path}")
    return 0
