"""Layer 7: what every subcommand shares: checked option types, one-line errors, the policy list.

Every bad value is refused while the arguments are parsed, before any work starts or any
file is written: one line on stderr naming the option, what was given and what is
allowed, and exit status 2.
"""

from __future__ import annotations

import argparse
import math
import os
import pathlib
import sys
from collections.abc import Callable
from typing import NoReturn

from rip_gym.jobs import BACKENDS
from rip_gym.policies.registry import policy_names

__all__ = [
    "OneLineParser",
    "add_batch",
    "add_jobs",
    "add_key_values",
    "existing_file",
    "integer",
    "output_folder",
    "output_file",
    "policies_help",
    "real",
]


class OneLineParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line (no usage block), exit status 2."""

    def error(self, message: str) -> NoReturn:
        print(f"{self.prog}: error: {message} (see {self.prog} --help)", file=sys.stderr)
        sys.exit(2)


def add_key_values(parser: argparse.ArgumentParser, option: str, text: str) -> None:
    """A repeatable ``option KEY=VALUE`` (parsed later by :mod:`rip_gym.envs.make`)."""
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


def _writable_place(path: pathlib.Path) -> None:
    """Raise ArgumentTypeError unless `path` could be made: its nearest existing ancestor
    is a writable folder (nothing is created here)."""
    parent = path
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise argparse.ArgumentTypeError(f"{path}: {parent} is a file, not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise argparse.ArgumentTypeError(f"{path}: no permission to write in {parent}")


def output_folder(text: str) -> pathlib.Path:
    """An argparse type: a folder that exists and is writable, or that could be made."""
    path = pathlib.Path(text)
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f"{text} is a file, not a folder")
    _writable_place(path)
    return path


def output_file(text: str) -> pathlib.Path:
    """An argparse type: a file path that can be written (its folder exists or could be made)."""
    path = pathlib.Path(text)
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{text} is a folder, not a file")
    _writable_place(path.parent)
    if path.exists() and not os.access(path, os.W_OK):
        raise argparse.ArgumentTypeError(f"{text}: no permission to overwrite it")
    return path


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


def add_jobs(parser: argparse.ArgumentParser, what: str) -> None:
    """``--workers``, ``--backend`` and ``--address``: where the `what` run (:func:`rip_gym.jobs.run_jobs`)."""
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
