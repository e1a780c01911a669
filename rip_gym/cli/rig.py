"""Layer 7: ``rip-gym rig``, real rigs from the command line: ``rig emulate`` serves an emulated rig."""

from __future__ import annotations

import argparse

from rip_gym.cli.options import OneLineParser, add_examples, add_key_values, integer, output_file, real
from rip_gym.envs.make import parse_env_overrides
from rip_gym.rig.emulator import EmulatorSettings, listen_address, serve
from rip_gym.rig.reality import PROFILES

__all__ = ["configure"]

EXAMPLES = (
    "rip-gym rig emulate --listen socket://127.0.0.1:5555 --log emulator.csv",
    "rip-gym rig emulate --env params.m2=0.052 --env arm_limit=3.0 --latency-ms 0.5 --jitter-ms 0.2",
)


def _listen(text: str) -> str:
    try:
        listen_address(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None
    return text


def _rate(text: str) -> float:
    value = real(0.0, strict=False)(text)
    if value >= 1.0:
        raise argparse.ArgumentTypeError(f"{text} is not allowed; allowed: a rate in [0, 1)")
    return value


def configure(parser: argparse.ArgumentParser) -> None:
    """Add ``rip-gym rig``'s subcommands to `parser`."""
    add_examples(parser, *EXAMPLES)
    sub = parser.add_subparsers(
        dest="rig_command", required=True, metavar="RIG_COMMAND", parser_class=OneLineParser
    )
    emulate = sub.add_parser(
        "emulate", help="serve an emulated rig over the rig protocol until Ctrl-C or SIGTERM",
        description="Serve an emulated rig: the simulated plant in wall-clock time behind the rig protocol, "
        "with the watchdog, the torque and arm limits, and optional latency, losses and corruption; one "
        "host at a time. It prints the address it listens on, and writes --log when it stops.",
    )  # fmt: skip
    emulate.add_argument("--listen", type=_listen, default="socket://127.0.0.1:0",
                         help="where to listen (default socket://127.0.0.1:0: loopback, a free port)")
    add_key_values(emulate, "--env", "the plant's keyword, repeatable, as simulate's (dt: the tick, 0.001)")
    emulate.add_argument("--seed", type=integer(0), default=0, help="seed of the plant's and the link's")
    emulate.add_argument("--latency-ms", type=real(0.0, strict=False), default=0.0,
                         help="fixed delay of every frame received before it takes effect")
    emulate.add_argument("--jitter-ms", type=real(0.0, strict=False), default=0.0,
                         help="plus a uniform delay up to this")
    emulate.add_argument("--drop", type=_rate, default=0.0, help="rate of frames lost")
    emulate.add_argument("--corrupt", type=_rate, default=0.0, help="rate of STATEs sent with a bit flipped")
    emulate.add_argument("--watchdog-ms", type=real(0.0), default=50.0,
                         help="torque 0 after this long without a COMMAND; a CONFIG sets another")
    emulate.add_argument("--reality", choices=list(PROFILES), metavar="NAME",
                         help="a reality profile, hidden from the host: what the plant has that the env's model "
                         f"lacks ({', '.join(PROFILES)}; see rip_gym.rig.reality)")
    emulate.add_argument("--log", metavar="CSV", type=output_file,
                         help="log of every tick, written when it stops (a place it cannot write is refused at the start)")
    add_examples(emulate, *EXAMPLES)
    emulate.set_defaults(run=emulate_rig)


def emulate_rig(args: argparse.Namespace) -> int:
    """Serve the emulated rig of `args` until it is stopped; returns the exit code."""
    settings = EmulatorSettings(
        listen=args.listen, env=parse_env_overrides(args.env), seed=args.seed, latency=args.latency_ms * 1e-3,
        jitter=args.jitter_ms * 1e-3, drop=args.drop, corrupt=args.corrupt, watchdog_ms=args.watchdog_ms,
        log=None if args.log is None else str(args.log), reality=args.reality,
    )  # fmt: skip
    return serve(settings)
