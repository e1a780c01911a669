"""Layer 7: what every subcommand shares: checked option types, one-line errors, the policy list.

Every bad value is refused while the arguments are parsed, before any work starts or any
file is written: one line on stderr naming the option, what was given and what is
allowed, and exit status 2.

The conventions every subcommand keeps: the policy is the first word (``rip-gym
evaluate nmpc``) or ``--policy NAME`` ([`add_policy`][rip_gym.cli.options.add_policy]), and its keywords are
``--policy-arg KEY=VALUE``; the env's keywords are ``--env KEY=VALUE``
([`add_key_values`][rip_gym.cli.options.add_key_values]); ``--seeds`` is a count N from ``--seed`` on, or the seeds
themselves, ``A-B`` or ``A,B,...`` ([`add_seeds`][rip_gym.cli.options.add_seeds], [`chosen_seeds`][rip_gym.cli.options.chosen_seeds]); ``--out``
is a folder ([`output_folder`][rip_gym.cli.options.output_folder]); ``--help`` ends with two examples
([`add_examples`][rip_gym.cli.options.add_examples]). No option is taken by an abbreviation (``--seed`` is not
``--seeds``), and an argument a command does not know is refused pointing to that
command's ``--help`` ([`chosen_parser`][rip_gym.cli.options.chosen_parser]).
"""

from __future__ import annotations

import argparse
import math
import os
import pathlib
import sys
import tempfile
import textwrap
from collections.abc import Callable
from typing import Any, NoReturn

from rip_gym.jobs import BACKENDS
from rip_gym.policies.registry import parse_policy_spec, policy_names, split_policy_specs
from rip_gym.training.sweep import parse_seeds

__all__ = [
    "POLICY_SPECS_HELP",
    "SEEDS_HELP",
    "HelpFormatter",
    "OneLineParser",
    "add_batch",
    "add_cached_output",
    "add_deprecated_episodes",
    "add_examples",
    "add_jobs",
    "add_key_values",
    "add_policy",
    "add_seeds",
    "chosen_parser",
    "chosen_policy",
    "chosen_seeds",
    "describe_seeds",
    "existing_file",
    "integer",
    "output_file",
    "output_file_ending",
    "output_folder",
    "policies_help",
    "policy_specs",
    "real",
    "seed_list",
    "seeds",
]


class OneLineParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line (no usage block), exit status 2, and
    that takes no abbreviation of an option (its subcommands' parsers are of its class)."""

    def __init__(self, *args: Any, allow_abbrev: bool = False, **kwargs: Any) -> None:
        super().__init__(*args, allow_abbrev=allow_abbrev, **kwargs)

    def error(self, message: str) -> NoReturn:
        print(f"{self.prog}: error: {message} (see {self.prog} --help)", file=sys.stderr)
        sys.exit(2)


def chosen_parser(parser: argparse.ArgumentParser, args: argparse.Namespace) -> argparse.ArgumentParser:
    """The parser of the (sub)subcommand that `args`, parsed by `parser`, chose: ``rip-gym rig
    emulate``'s for ``rip-gym rig emulate ...``; `parser` itself if it has no subcommands."""
    while True:
        sub = next((a for a in parser._actions if isinstance(a, argparse._SubParsersAction)), None)
        name = getattr(args, sub.dest, None) if sub is not None else None
        if name not in getattr(sub, "choices", {}):
            return parser
        parser = sub.choices[name]


class HelpFormatter(argparse.HelpFormatter):
    """Help whose one-line paragraphs are wrapped, and those of several lines (lists, examples) kept."""

    def _fill_text(self, text: str, width: int, indent: str) -> str:
        fill = super()._fill_text
        parts = text.split("\n\n")
        return "\n\n".join(textwrap.indent(p, indent) if "\n" in p else fill(p, width, indent) for p in parts)


def add_examples(parser: argparse.ArgumentParser, *examples: str) -> None:
    """End the ``--help`` of `parser` with `examples`, command lines, after the epilog it has."""
    block = "examples:\n" + "\n".join(f"  {line}" for line in examples)
    parser.epilog = f"{parser.epilog}\n\n{block}" if parser.epilog else block
    parser.formatter_class = HelpFormatter


def add_policy(parser: argparse.ArgumentParser, text: str, default: str | None = None) -> None:
    """The policy of a command: its first word (``rip-gym evaluate nmpc``) or ``--policy NAME``.

    [`chosen_policy`][rip_gym.cli.options.chosen_policy] reads it; `default` is the policy when neither is given (None:
    one must be).
    """
    also = f"or --policy POLICY; default {default}" if default else "or --policy POLICY"
    parser.add_argument("policy", nargs="?", metavar="POLICY", help=f"{text} ({also})")
    parser.add_argument("--policy", dest="policy_option", metavar="POLICY", help="the same as POLICY")
    parser.set_defaults(policy_default=default)


def chosen_policy(args: argparse.Namespace) -> str:
    """The policy named as the first word or by ``--policy`` ([`add_policy`][rip_gym.cli.options.add_policy]), or its default.

    Raises
    ------
    ValueError
        If two different policies are named, or none where there is no default.
    """
    given = dict.fromkeys(name for name in (args.policy, args.policy_option) if name is not None)
    if len(given) > 1:
        raise ValueError(f"two policies given, {args.policy!r} and --policy {args.policy_option!r}: give one")
    if not given and args.policy_default is None:
        raise ValueError(f"no policy given; name one (POLICY or --policy POLICY): {policies_help()}")
    return next(iter(given), args.policy_default)


#: What ``--seeds`` takes, for its help.
SEEDS_HELP = "N, seeds --seed to --seed + N - 1; or the seeds themselves, A-B, A,B,... or a mix (0-2,7)"


def seeds(text: str) -> int | list[int]:
    """An argparse type for ``--seeds``: N, a count of seeds from ``--seed`` on (an int), or
    the seeds themselves, ``A-B``, ``A,B,...`` or a mix such as ``0-2,7`` (a list)."""
    if text.strip().isdigit():
        return integer(1)(text)
    try:
        return parse_seeds(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"{err}; or N, a count of seeds from --seed on") from None


def add_seeds(parser: argparse.ArgumentParser, what: str, default: int | None) -> None:
    """``--seeds`` and ``--seed``: the seeds of `what` (episodes, runs); `default` the count
    when ``--seeds`` is not given (None: the command decides). `seed_list` reads them."""
    shown = "" if default is None else f" (default {default})"
    parser.add_argument(
        "--seeds", type=seeds, default=default, metavar="N|A-B|A,B,...",
        help=f"{what}, by their seeds: {SEEDS_HELP}{shown}",
    )  # fmt: skip
    parser.add_argument("--seed", type=integer(0), help="seed of the first of --seeds N (default 0)")


def chosen_seeds(args: argparse.Namespace, default: int, command: str) -> list[int]:
    """The seeds of `add_seeds`'s options (added with no default) or of
    `add_deprecated_episodes`'s ``--episodes N``, the same as ``--seeds N`` with a
    warning of ``rip-gym COMMAND`` (`command`) on stderr; `default` episodes from ``--seed``
    if neither is given.

    Raises
    ------
    ValueError
        If both ``--seeds`` and ``--episodes`` are given.
    """
    if args.episodes is None:
        return seed_list(default if args.seeds is None else args.seeds, args.seed)
    if args.seeds is not None:
        raise ValueError(f"--episodes {args.episodes} and --seeds {args.seeds}: give --seeds alone")
    print(f"rip-gym {command}: warning: --episodes is deprecated: give --seeds {args.episodes}",
          file=sys.stderr)  # fmt: skip
    return seed_list(args.episodes, args.seed)


def add_deprecated_episodes(parser: argparse.ArgumentParser) -> None:
    """``--episodes N``, the old name of ``--seeds N`` (`chosen_seeds` reads it)."""
    parser.add_argument("--episodes", type=integer(1), metavar="N", help="deprecated: --seeds N")


def describe_seeds(chosen: list[int]) -> str:
    """`chosen` seeds as a user gives them: ``0-9``, ``3`` or ``0,5,7``."""
    if len(chosen) > 1 and chosen == list(range(chosen[0], chosen[-1] + 1)):
        return f"{chosen[0]}-{chosen[-1]}"
    return ",".join(map(str, chosen))


def seed_list(given: int | list[int], seed: int | None) -> list[int]:
    """The seeds of ``--seeds`` (`given`, from [`seeds`][rip_gym.cli.options.seeds]) and ``--seed`` (`seed`, None if not given).

    Raises
    ------
    ValueError
        If both name the seeds: ``--seed`` is where a count starts, and a list names its own.
    """
    if isinstance(given, int):
        first = 0 if seed is None else seed
        return list(range(first, first + given))
    if seed is not None:
        raise ValueError(f"--seed {seed} with --seeds naming the seeds: --seed is where --seeds N starts")
    return given


#: What ``--policies`` takes, for its help.
POLICY_SPECS_HELP = (
    "comma-separated policy specs, NAME or NAME:KEY=VALUE[:KEY=VALUE...] with the policy's arguments "
    "as Python literals (nmpc:swing_up.horizon=0.3,lqr), so that variants of one policy stand side by side"
)


def policy_specs(text: str) -> list[str]:
    """An argparse type for ``--policies``: a comma list of policy specs (``nmpc:release=0.5,lqr``),
    each well formed; their names and arguments are checked against the registry later."""
    specs = split_policy_specs(text)
    if not specs:
        raise argparse.ArgumentTypeError(f"no policy names in {text!r}; give A,B,... (see rip-gym evaluate --help)")
    for spec in specs:
        try:
            parse_policy_spec(spec)
        except ValueError as err:
            raise argparse.ArgumentTypeError(str(err)) from None
    return specs


def add_key_values(parser: argparse.ArgumentParser, option: str, text: str) -> None:
    """A repeatable ``option KEY=VALUE`` (parsed later by [`rip_gym.envs.make`][])."""
    parser.add_argument(option, action="append", default=[], metavar="KEY=VALUE", help=text)


def policies_help() -> str:
    """The registered policy names, comma-separated (found without importing any plugin)."""
    return ", ".join(policy_names())


def integer(minimum: int) -> Callable[[str], int]:
    """An argparse type: an integer ≥ `minimum`."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"{value} is below {minimum}; allowed: integers >= {minimum}")
        return value

    parse.__name__ = f"integer >= {minimum}"
    return parse


def real(minimum: float, strict: bool = True) -> Callable[[str], float]:
    """An argparse type: a finite real number > `minimum` (≥ if not `strict`)."""
    bound = f"{'>' if strict else '>='} {minimum:g}"

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        if not math.isfinite(value) or value < minimum or (strict and value == minimum):
            raise argparse.ArgumentTypeError(f"{text} is not allowed; allowed: finite numbers {bound}")
        return value

    parse.__name__ = f"number {bound}"
    return parse


def existing_file(text: str) -> pathlib.Path:
    """An argparse type: a file that exists (not a folder)."""
    path = pathlib.Path(text)
    if not path.exists():
        raise argparse.ArgumentTypeError(f"no such file: {text}")
    if not path.is_file():
        raise argparse.ArgumentTypeError(f"{text} is not a file")
    return path


def _writable_place(path: pathlib.Path, given: str) -> None:
    """Raise ArgumentTypeError (naming `given`, the option's value) unless the folder `path`
    could be made: a folder made in its nearest existing ancestor, and removed at once
    (permissions alone do not tell: root may write anywhere, yet not in ``/proc``)."""
    parent = path
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise argparse.ArgumentTypeError(f"{given}: {parent} is a file, not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise argparse.ArgumentTypeError(f"{given}: no permission to write in {parent}")
    try:
        pathlib.Path(tempfile.mkdtemp(prefix=".rip-gym-", dir=parent)).rmdir()
    except OSError as err:
        raise argparse.ArgumentTypeError(f"{given}: nothing can be made in {parent} ({err.strerror})") from None


def output_folder(text: str) -> pathlib.Path:
    """An argparse type: a folder that exists and is writable, or that could be made."""
    path = pathlib.Path(text)
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f"{text} is a file, not a folder")
    _writable_place(path, text)
    return path


def output_file(text: str) -> pathlib.Path:
    """An argparse type: a file path that can be written (its folder exists or could be made)."""
    path = pathlib.Path(text)
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{text} is a folder, not a file")
    _writable_place(path.parent, text)
    if path.exists() and not os.access(path, os.W_OK):
        raise argparse.ArgumentTypeError(f"{text}: no permission to overwrite it")
    return path


def output_file_ending(suffix: str, why: str) -> Callable[[str], pathlib.Path]:
    """An argparse type: an [`output_file`][rip_gym.cli.options.output_file] whose name ends in `suffix` (`why` says what needs it)."""

    def parse(text: str) -> pathlib.Path:
        if not text.endswith(suffix):
            raise argparse.ArgumentTypeError(f"{text!r} must end in {suffix} ({why})")
        return output_file(text)

    parse.__name__ = f"file ending in {suffix}"
    return parse


def add_batch(parser: argparse.ArgumentParser) -> None:
    """``--batch N|auto``: episodes at once on the native vector env, for a batched policy."""
    count = integer(1)

    def parse(text: str) -> int | None:
        return None if text == "auto" else count(text)

    parser.add_argument(
        "--batch", type=parse, default=None, metavar="N",
        help="episodes run at once on the native vector env, for a policy that takes a batch: "
        "auto (default: all, up to 1000), or N; 1 runs them one at a time (same results but for compute times)",
    )  # fmt: skip


def add_cached_output(parser: argparse.ArgumentParser, default: str) -> None:
    """``--out``, ``--fresh`` and ``--no-progress``: where a run of cached tasks writes (`default`)."""
    parser.add_argument("--out", type=output_folder, default=default, help=f"output folder (default {default})")
    parser.add_argument("--fresh", action="store_true", help="ignore the cached results in OUT/cache")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def add_jobs(parser: argparse.ArgumentParser, what: str) -> None:
    """``--workers``, ``--backend`` and ``--address``: where the `what` run ([`rip_gym.jobs.run_jobs`][])."""
    parser.add_argument(
        "--workers", type=integer(1), default=2,
        help=f"{what} run at once: worker processes, or CPUs of a local Ray instance (default 2)",
    )  # fmt: skip
    parser.add_argument(
        "--backend", choices=BACKENDS, default="local",
        help=f"where the {what} run: local, a pool of worker processes (default); ray, Ray tasks (the ray extra)",
    )  # fmt: skip
    parser.add_argument(
        "--address", metavar="ADDR",
        help="Ray cluster to run on (auto, ray://HOST:10001); default: a local Ray instance of --workers CPUs",
    )  # fmt: skip
