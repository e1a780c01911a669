"""Layer 7: ``rip-gym evaluate``, seeded episodes of a registered policy and their metrics."""

from __future__ import annotations

import argparse

from rip_gym.cli.options import (
    add_batch,
    add_deprecated_episodes,
    add_examples,
    add_key_values,
    add_policy,
    add_seeds,
    chosen_policy,
    chosen_seeds,
    describe_seeds,
    output_file,
    policies_help,
    real,
)
from rip_gym.envs.make import parse_env_overrides, parse_overrides
from rip_gym.evaluation import evaluate as evaluation

__all__ = ["EPISODES", "configure", "evaluate"]

#: Episodes when ``--seeds`` is not given.
EPISODES = 10


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the options of ``rip-gym evaluate`` to `parser` and set [`evaluate`][rip_gym.cli.evaluate.evaluate] as its ``run``."""
    add_policy(parser, f"registered policy: {policies_help()}")
    add_seeds(parser, f"the episodes (default {EPISODES})", None)
    add_deprecated_episodes(parser)
    add_key_values(parser, "--env", "env keyword, repeatable")
    add_key_values(
        parser, "--policy-arg", "policy keyword, repeatable (params.m2=0.05 sets the policy's model)"
    )
    tol, hold = evaluation.TOLERANCE, evaluation.MIN_HOLD
    parser.add_argument(
        "--tolerance", type=real(0.0), default=tol, help=f"upright tolerance, rad (default {tol})"
    )
    parser.add_argument(
        "--min-hold", type=real(0.0, strict=False), default=hold, help=f"shortest hold, s (default {hold})"
    )
    parser.add_argument(
        "--json", type=output_file, metavar="FILE", help="also write the metrics as JSON (atomically)"
    )
    add_batch(parser)
    add_examples(
        parser,
        "rip-gym evaluate nmpc --seeds 50 --env params.m2=0.05 --env encoder_counts=512",
        "rip-gym evaluate --policy ilc --policy-arg params=rig.json --json ilc.json",
    )
    parser.set_defaults(run=evaluate)


def evaluate(args: argparse.Namespace) -> int:
    """Seeded episodes of a registered policy; prints the metrics, optionally saves JSON; returns 0."""
    policy, seeds = chosen_policy(args), chosen_seeds(args, EPISODES, "evaluate")
    report = evaluation.evaluate(
        policy,
        parse_env_overrides(args.env),
        episodes=seeds,
        policy_kwargs=parse_overrides(args.policy_arg, "--policy-arg"),
        tolerance=args.tolerance,
        min_hold=args.min_hold,
        batch=args.batch,
    )
    print(
        f"policy {report['policy']}, {len(seeds)} episode(s), seeds {describe_seeds(seeds)}; swung up: "
        f"|wrap(θ2 − π/2)| < {args.tolerance:g} rad to the end, held >= {args.min_hold:g} s"
    )
    print(evaluation.format_report(report))
    if args.json:
        print(f"metrics: {evaluation.save_json(report, args.json)}")
    return 0
