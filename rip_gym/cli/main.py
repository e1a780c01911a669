"""Layer 7: the ``rip-gym`` entry point: rip-gym's own subcommands and those of installed plugins.

A subcommand is a function ``configure(parser)`` that adds its options to an
``argparse`` parser, sets its ``description`` and ``parser.set_defaults(run=fn)``, where
``fn(args) -> int`` is the exit code. rip-gym's own are listed in `COMMANDS`;
a plugin declares its own in its package metadata, as ``ilc`` declares ``learn``:

    [project.entry-points."rip_gym.commands"]
    learn = "ilc.cli:configure_parser"

Only the chosen subcommand is imported and configured, so ``rip-gym --help`` (and any
subcommand but a plugin's own) imports no plugin: a plugin command's help there is the
first line of its module's docstring, read from the source (after the ``Plugin NAME,
layer N:`` it starts with). ``--import MODULE`` (repeatable) and
``$RIP_GYM_PLUGINS`` import modules first, for the policies they register; they are
found in the current folder too, as ``python -c 'import MODULE'`` finds them (after the
installed packages, which a file of the folder does not shadow).
"""

from __future__ import annotations

import argparse
import ast
import importlib.machinery
import importlib.metadata
import os
import re
import sys
from collections.abc import Sequence

import rip_gym
from rip_gym.cli.options import OneLineParser, chosen_parser
from rip_gym.policies.registry import PLUGINS_VARIABLE, import_plugins, load_entry_point

__all__ = ["COMMANDS", "COMMAND_GROUP", "commands", "main", "parser_of", "plugin_help"]

#: The entry-point group in which installed packages declare subcommands.
COMMAND_GROUP = "rip_gym.commands"
#: rip-gym's own subcommands: name → (one-line help, ``"module:configure"``).
COMMANDS: dict[str, tuple[str, str]] = {
    "simulate": ("run one episode of a policy; save a plot and a GIF", "rip_gym.cli.simulate:configure"),
    "evaluate": ("run seeded episodes of a policy; print and save metrics", "rip_gym.cli.evaluate:configure"),
    "compare": ("run policies × scenarios × seeds; table, CSV, JSON, plots", "rip_gym.cli.compare:configure"),
    "robustness": (
        "score policies on sweeps of model, noise, delay, lag, pushes, sensing, dt and compute; a leaderboard",
        "rip_gym.cli.robustness:configure",
    ),
    "train": (
        "train a stable-baselines3 baseline (sac, ppo, td3) on the native vector env",
        "rip_gym.cli.train:configure",
    ),
    "record": ("record episodes of a policy as CSV runs (or a Minari dataset)", "rip_gym.cli.identify:configure_record"),
    "identify": ("fit the model's parameters to recorded runs", "rip_gym.cli.identify:configure_identify"),
    "rig": ("real rigs: rig emulate serves an emulated rig", "rip_gym.cli.rig:configure"),
    "run": ("run a policy in real time on a rig; log, plot, timing", "rip_gym.cli.run:configure"),
}


def commands() -> dict[str, tuple[str, str]]:
    """Every subcommand, rip-gym's own and the plugins': name → (help, ``"module:attr"``).

    A plugin's help is its module's own words (`plugin_help`) and where it comes
    from: its entry point is not imported here.
    """
    found = dict(COMMANDS)
    for ep in importlib.metadata.entry_points(group=COMMAND_GROUP):
        if ep.name not in found:  # rip-gym's own names stay what they are
            plugin = ep.value.partition(":")[0].partition(".")[0]
            found[ep.name] = (f"{plugin_help(ep.value)} (plugin {plugin})", ep.value)
    return found


#: What a plugin module's docstring starts with before its words (tests/test_layers.py's rule).
_LAYER_PREFIX = re.compile(r"^(?:Plugin \w+, layer|Layer) \d+:\s*")


def plugin_help(entry_point: str) -> str:
    """The first line of the docstring of `entry_point`'s module, without its layer, read from
    the source without importing it; ``"a plugin command"`` if there is no source or docstring."""
    try:
        with open(_source(entry_point.partition(":")[0]), encoding="utf-8") as source:
            doc = ast.get_docstring(ast.parse(source.read()))
    except (ImportError, AttributeError, TypeError, ValueError, OSError, SyntaxError):
        doc = None  # a missing package, a module without a file
    first = doc.strip().splitlines()[0] if doc and doc.strip() else ""
    return _LAYER_PREFIX.sub("", first).rstrip(".") or "a plugin command"


def _chosen(argv: Sequence[str], names: Sequence[str]) -> str | None:
    """The subcommand named in `argv`: its first word that is not an option or ``--import``'s value."""
    skip = False
    for word in argv:
        if skip:
            skip = False
        elif word == "--import":
            skip = True
        elif not word.startswith("-"):
            return word if word in names else None
    return None


def _source(module: str) -> str:
    """The file of `module`, found as the import system would find it, importing nothing: not
    ``importlib.util.find_spec``, which imports a dotted name's parent packages."""
    top, *parts = module.split(".")
    spec = importlib.machinery.PathFinder.find_spec(top)
    for k in range(len(parts)):
        spec = importlib.machinery.PathFinder.find_spec(".".join([top, *parts[: k + 1]]),
                                                        spec.submodule_search_locations)  # fmt: skip
    return spec.origin


def parser_of(found: dict[str, tuple[str, str]], chosen: str | None) -> argparse.ArgumentParser:
    """The parser of ``rip-gym``, with the subcommands of `found` (`commands`) and the
    options of the `chosen` one (None: none configured)."""
    parser = OneLineParser(prog="rip-gym", description=importlib.metadata.metadata("rip-gym")["Summary"])
    parser.add_argument("-V", "--version", action="version", version=f"rip-gym {rip_gym.__version__}")
    parser.add_argument(
        "--import", dest="imports", action="append", default=[], metavar="MODULE",
        help=f"import MODULE first, for the policies it registers (repeatable; also ${PLUGINS_VARIABLE})",
    )  # fmt: skip
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (text, entry_point) in found.items():
        own = name in COMMANDS  # a plugin's configure sets its own description
        command = sub.add_parser(name, help=text, description=text if own else None)
        if name == chosen:
            load_entry_point(entry_point)(command)
    return parser


def _parse(parser: argparse.ArgumentParser, argv: Sequence[str]) -> argparse.Namespace:
    """`argv` parsed; what no parser knows is refused by the chosen subcommand's parser,
    whose ``--help`` lists what it takes (``rip-gym`` alone lists the subcommands)."""
    args, unknown = parser.parse_known_args(argv)
    if unknown:
        chosen_parser(parser, args).error(f"unrecognized arguments: {' '.join(unknown)}")
    return args


def _import_plugins(modules: Sequence[str]) -> None:
    """[`import_plugins`][rip_gym.policies.registry.import_plugins], with the current folder searched last: the ``rip-gym``
    script, unlike ``python -c``, does not search it (compare's workers get the path too)."""
    if (modules or os.environ.get(PLUGINS_VARIABLE)) and os.getcwd() not in sys.path:
        sys.path.append(os.getcwd())
    import_plugins(modules)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``rip-gym``; returns the exit code (2 for bad arguments, 1 for a
    policy or command whose package is not installed)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    prog = "rip-gym"
    try:
        early = argparse.ArgumentParser(add_help=False, allow_abbrev=False)
        early.add_argument("--import", dest="imports", action="append", default=[])
        _import_plugins(early.parse_known_args(argv)[0].imports)
        found = commands()
        chosen = _chosen(argv, list(found))
        prog = f"rip-gym {chosen}" if chosen else prog
        parser = parser_of(found, chosen)
        try:
            args = _parse(parser, argv)
        except SystemExit as done:  # --help, --version, or a bad argument (already reported)
            return int(done.code or 0)
        prog = chosen_parser(parser, args).prog  # rip-gym rig emulate, not rip-gym rig
        return args.run(args)
    except (ValueError, OSError) as err:  # bad input, or a file that cannot be read or written
        print(f"{prog}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # what was finished is saved by the command's own handler
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130
    except ImportError as err:  # e.g. the rl extra not installed: not a usage error
        print(f"{prog}: cannot import what it needs: {err}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
