"""Layer 7: what every subcommand shares: ``KEY=VALUE`` options and the policy list of ``--help``."""

from __future__ import annotations

import argparse

from rip_gym.policies.registry import policy_names

__all__ = ["add_key_values", "policies_help"]


def add_key_values(parser: argparse.ArgumentParser, option: str, text: str) -> None:
    """A repeatable ``option KEY=VALUE`` (parsed later by :mod:`rip_gym.envs.make`)."""
    parser.add_argument(option, action="append", default=[], metavar="KEY=VALUE", help=text)


def policies_help() -> str:
    """The registered policy names, comma-separated (found without importing any plugin)."""
    return ", ".join(policy_names())
