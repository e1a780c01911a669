"""Layer 7: ``rip-gym compare``, every policy in every scenario over the same seeds ([`rip_gym.evaluation.compare`][])."""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Mapping, Sequence
from typing import Any

from rip_gym.cli.options import (
    POLICY_SPECS_HELP,
    add_batch,
    add_cached_output,
    add_examples,
    add_jobs,
    add_key_values,
    add_seeds,
    existing_file,
    policy_specs,
    seed_list,
)
from rip_gym.envs.make import merged, parse_env_overrides
from rip_gym.evaluation.compare import (
    DEFAULT_OUT,
    FAILED,
    OK,
    SKIPPED,
    check_scenario,
    compare,
    default_policies,
    format_table,
    load_scenarios,
    write_outputs,
)

__all__ = ["configure", "exit_status", "interrupted", "run", "with_env"]


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the options of ``rip-gym compare`` to `parser` and set [`run`][rip_gym.cli.compare.run] as its ``run``."""
    parser.add_argument(
        "--policies", type=policy_specs, metavar="A,B,...",
        help=f"{POLICY_SPECS_HELP} (default: every registered controller but td3, which ships no model: add "
        "td3:path=MODEL.zip; those that cannot be built here are skipped)",
    )  # fmt: skip
    parser.add_argument(
        "--scenarios", type=existing_file, metavar="FILE", help="TOML file of scenarios (default: the shipped ones)"
    )
    add_seeds(parser, "the episodes of every policy and scenario", 20)
    add_key_values(parser, "--env", "env keyword of every scenario, repeatable, on top of the scenario's own")
    add_jobs(parser, "tasks")
    add_cached_output(parser, DEFAULT_OUT)
    add_batch(parser)
    add_examples(
        parser,
        "rip-gym compare --policies nmpc,nmpc:release=0.4,energy,sac --seeds 5",
        "rip-gym compare --seeds 0-9 --workers 4 --out results/compare-10",
    )
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """``rip-gym compare``: run the comparison, print the table, write the outputs.

    Returns
    -------
    int
        0 if every task ran, or was skipped (a model or package missing here) without
        having been asked for by ``--policies``; 1 if a task failed, a requested
        policy was skipped, or nothing ran (then no output is written, so an earlier
        run's stays); 130 if interrupted (finished tasks stay in ``OUT/cache``).

    Raises
    ------
    ValueError
        For a bad scenario file, an unknown policy or a policy argument its entry point does not take.
    """
    episodes = seed_list(args.seeds, args.seed)
    scenarios = with_env(load_scenarios(args.scenarios), args.env)
    policies = args.policies or default_policies()
    start = time.perf_counter()
    try:
        results = compare(
            policies, scenarios, episodes, workers=args.workers, out=args.out,
            progress=False if args.no_progress else None, fresh=args.fresh, batch=args.batch,
            backend=args.backend, address=args.address,
        )  # fmt: skip
    except KeyboardInterrupt:
        return interrupted("compare", args.out)
    wall = time.perf_counter() - start
    print(format_table(results))
    ran = sorted({r["policy"] for r in results if r["status"] == OK})
    if not ran:
        print(f"\nno task ran; nothing written to {args.out}", file=sys.stderr)
        return 1
    print(f"\n{len(ran)} policies × {len(scenarios)} scenarios × {len(episodes)} seeds in {wall:.1f} s")
    for name, path in write_outputs(results, args.out, scenarios).items():
        print(f"{name}: {path}")
    return exit_status(results, args.policies is not None)


def with_env(scenarios: Mapping[str, Mapping[str, Any]], items: Sequence[str]) -> dict[str, dict[str, Any]]:
    """`scenarios` with the ``--env`` `items` on top of each ([`rip_gym.envs.make.merged`][]),
    each checked to build an env (ValueError naming the scenario otherwise)."""
    env = parse_env_overrides(items)
    out = {name: merged(kwargs, env) for name, kwargs in scenarios.items()}
    for name, kwargs in out.items() if env else ():
        check_scenario(name, kwargs, source="--env")
    return out


def interrupted(command: str, out: object) -> int:
    """Say that `command` was interrupted and where its finished tasks are; 130, the exit status."""
    print(f"rip-gym {command}: interrupted; finished tasks are in {out}/cache: run again to resume", file=sys.stderr)
    return 130


def exit_status(results: Sequence[Mapping[str, Any]], requested: bool) -> int:
    """1 if a task failed, or was skipped when its policy was asked for (`requested`:
    ``--policies`` given); else 0."""
    failed = any(r["status"] == FAILED for r in results)
    return 1 if failed or (requested and any(r["status"] == SKIPPED for r in results)) else 0
