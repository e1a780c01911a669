"""Layer 7: ``rip-gym run``, a registered policy in real time on a rig, logged as ``identify`` reads it."""

from __future__ import annotations

import argparse
import dataclasses
import inspect
import math
import pathlib
import sys
import time
from typing import Any

import gymnasium as gym
import numpy as np

import rip_gym
from rip_gym.cli.options import (
    add_examples,
    add_key_values,
    add_policy,
    chosen_policy,
    output_folder,
    policies_help,
    real,
)
from rip_gym.envs.make import parse_overrides
from rip_gym.evaluation.evaluate import MIN_HOLD, TOLERANCE, swing_up_time
from rip_gym.identification.runs import Episode, Run, check_minari, write_csv, write_minari
from rip_gym.policies.registry import make_policy
from rip_gym.policies.base import warm_up
from rip_gym.rig.env import RigEnv
from rip_gym.rig.protocol import RigError

__all__ = ["EXIT_STATUSES", "SAFETY_STOP", "configure", "rig_arguments", "run_on_rig", "steps_of"]

#: Status lines a second.
STATUS_RATE = 4
#: The exit status of a run that a safety stop ended (RigEnv's ``info["stop"]``).
SAFETY_STOP = 3
EXIT_STATUSES = (
    "exit status: 0 the run lasted its --seconds; 2 a usage error, or a rig that cannot be opened, "
    f"refuses or dies (one line, the device's words); {SAFETY_STOP} a safety stop (the arm limit, a speed "
    "limit, the device's own limit or watchdog: torque 0, the reason printed, the log kept); 130 Ctrl-C "
    "(torque 0, the log kept); 1 a crash"
)


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the options of ``rip-gym run`` to `parser` and set [`run_on_rig`][rip_gym.cli.run.run_on_rig] as its ``run``."""
    parser.description = (
        "Run a registered policy in real time on a rig (RotaryInvertedPendulumRig-v1) with a live status "
        "line; write the run as the CSV that rip-gym identify reads (t,u,theta1,theta2,device_us,flags), "
        "a plot and, with --minari, a Minari dataset, and print the loop's timing. Ctrl-C sends torque 0 and keeps the log up to the last sample."
    )
    parser.epilog = EXIT_STATUSES
    add_policy(parser, f"registered policy: {policies_help()}")
    parser.add_argument("--device", required=True, metavar="URL",
                        help="socket://HOST:PORT, serial:///dev/ttyACM0?baud=921600 or a plugin's NAME://...")
    parser.add_argument("--seconds", type=real(0.0), default=10.0, help="how long (default 10)")
    parser.add_argument("--out", type=output_folder, default="results/run",
                        help="folder of run.csv and run.png (default results/run)")
    parser.add_argument(
        "--minari", metavar="DATASET_ID",
        help="also save the run as a Minari dataset (the minari extra), e.g. rip-gym/rig-nmpc-v0; its "
        "eval env is the simulated env with the rig's sensing",
    )  # fmt: skip
    add_key_values(parser, "--policy-arg", "policy keyword, repeatable (params='rig.json', ...)")
    add_key_values(parser, "--rig-arg", "RigEnv keyword, repeatable (arm_limit=3.0, obs_mode='angles', ...)")
    add_examples(
        parser,
        "rip-gym run nmpc --device socket://127.0.0.1:5555 --seconds 5",
        "rip-gym run excite --device serial:///dev/ttyACM0?baud=921600 --seconds 20 --out runs/",
    )
    parser.set_defaults(run=run_on_rig)


def run_on_rig(args: argparse.Namespace) -> int:
    """Run the policy of `args` on its rig; returns the exit code (`EXIT_STATUSES`).

    Raises
    ------
    RigError
        If the rig cannot be opened, refuses, or dies (after what was logged is written).
    """
    name = chosen_policy(args)
    if args.minari:
        check_minari(args.minari)  # before the rig moves: a taken name or a missing extra loses no run
    rig_kwargs = rig_arguments(args.rig_arg)
    steps = steps_of(args.seconds, rig_kwargs.get("dt", 0.005))
    env = gym.make(rip_gym.RIG_ENV_ID, device=args.device, max_episode_steps=steps, **rig_kwargs)
    policy = make_policy(name, env, **parse_overrides(args.policy_arg, "--policy-arg", "params='rig.json'"))
    log, code, failure = _Log(env.unwrapped.dt), 0, None
    try:
        stop = _loop(env, policy, steps, log)
        code = 0 if stop is None else SAFETY_STOP
    except KeyboardInterrupt:  # torque 0 was sent by the device's handler; what was run is kept
        log.end_status()
        print("interrupted: torque 0 sent", file=sys.stderr)
        code = 130
        if log.episode.truncations:  # the episode ends at its last sample, cut short
            log.episode.truncations[-1] = True
    except RigError as err:  # the device died or refused: what was run is kept, then the error
        log.end_status()
        failure = err
    finally:
        env.close()
    _save(log, name, args, env)
    if failure is not None:
        raise failure
    return code


def _save(log: _Log, name: str, args: argparse.Namespace, env: gym.Env) -> None:
    """Write what was logged (a run is 2 samples at least), its plot, its timing and its dataset."""
    from rip_gym.plotting import plot_trajectory

    if len(log.rows) == 1:
        print("\nlog: none (a run is 2 samples at least; it stopped at its first)")
    if len(log.rows) < 2:
        return
    out = pathlib.Path(args.out)
    run = log.run(name)
    print(f"\nlog: {write_csv(run, out / 'run.csv', log.device_columns())}")
    plot = plot_trajectory(run.t, log.states(), run.u, out / "run.png", title=f"rip-gym run: {name}")
    print(f"plot: {plot}")
    print(log.report())
    if args.minari:
        dataset = write_minari(args.minari, [log.episode], env, _simulated(env), algorithm_name=name)
        print(f"Minari dataset {dataset.id}: {dataset.total_steps} steps")


def steps_of(seconds: float, dt: float) -> int:
    """The periods of `dt` that cover `seconds` (at least one): a whole multiple of `dt`, up
    to the rounding of the decimals both were given in, is that many, not one more."""
    periods = seconds / dt
    whole = round(periods)
    return max(1, whole if math.isclose(periods, whole, rel_tol=1e-9) else math.ceil(periods))


def rig_arguments(items: list[str]) -> dict[str, Any]:
    """RigEnv's keywords of ``--rig-arg`` items, or a ValueError naming those allowed."""
    kwargs = parse_overrides(items, "--rig-arg", "arm_limit=3.0")
    allowed = [k for k in inspect.signature(RigEnv).parameters if k not in ("device", "max_episode_steps")]
    unknown = [k for k in kwargs if k not in allowed]
    if unknown:
        raise ValueError(f"unknown --rig-arg {unknown[0]!r}; allowed: {', '.join(allowed)}")
    return kwargs


def _simulated(env: gym.Env) -> gym.envs.registration.EnvSpec:
    """The simulated env of `env`'s model, with its sensing, period, reward and time limit: a rig's run's eval env."""
    kwargs = env.unwrapped.simulated_kwargs()
    return dataclasses.replace(gym.spec(rip_gym.ENV_ID), kwargs=kwargs, max_episode_steps=env.spec.max_episode_steps)


def _loop(env: gym.Env, policy: Any, steps: int, log: _Log) -> str | None:
    """Run the episode; the reason of its safety stop, or None."""
    warm_up(policy, env.unwrapped.obs_mode)
    obs, info = env.reset()
    log.episode = Episode(None, [obs])
    shown = time.perf_counter()
    for k in range(steps):
        start = time.perf_counter()
        action, _ = policy.predict(obs, episode_start=np.array([k == 0]))
        log.compute.append(time.perf_counter() - start)
        sample = info  # the reading the command is taken on: a row is a sample and the torque from it
        obs, reward, terminated, truncated, info = env.step(action)
        log.add(float(np.clip(action[0], -1, 1)) * env.unwrapped.torque_limit, sample, info)
        log.episode.add(obs, action, reward, terminated, truncated, info["torque"])
        if time.perf_counter() - shown > 1.0 / STATUS_RATE:
            shown = time.perf_counter()
            log.show_status()
        if terminated or truncated:
            log.end_status()
            stop = info.get("stop")
            print(f"stopped: {stop or 'the episode ended'}", file=sys.stderr)
            return stop
    return None


class _Log:
    """What the run measured, a row a step, and its figures."""

    def __init__(self, dt: float) -> None:
        self.dt = dt
        self.rows: list[tuple[float, ...]] = []
        self.periods: list[float] = []
        self.round_trips: list[float] = []
        self.compute: list[float] = []
        self.missed = 0
        self.episode = Episode(None, [])
        self.status_shown = False

    def add(self, torque: float, sample: dict, after: dict) -> None:
        """A row: the `torque` commanded on the reading `sample` (its info), applied until the
        next; the step's timing from its info `after`."""
        self.rows.append((torque, *sample["measured"], sample["device_us"], int(sample["flags"])))
        self.periods.append(after["period"])
        self.round_trips.append(after["round_trip"])
        self.missed = after["missed"]

    def show_status(self) -> None:
        print(f"\r{self.status()}", end="", file=sys.stderr, flush=True)
        self.status_shown = True

    def end_status(self) -> None:
        """End the status line, so that what follows is a line of its own."""
        if self.status_shown:
            print(file=sys.stderr)
            self.status_shown = False

    def status(self) -> str:
        u, th1, th2 = self.rows[-1][:3]
        p99 = np.percentile(self.periods, 99) * 1e3
        angles = f"θ1 {math.degrees(th1):7.1f}°  θ2 {math.degrees(th2):7.1f}°"
        loop = f"period p99 {p99:.2f} ms  missed {self.missed}"
        return f"t {len(self.rows) * self.dt:6.2f} s  {angles}  u {u:+.3f} N·m  {loop}"

    def run(self, name: str) -> Run:
        """The log as a run: the angles of each sample and the torque commanded on it (held to the next)."""
        data = np.array(self.rows)
        t = np.arange(len(data)) * self.dt  # the periods' grid; device_us has the device's own clock
        return Run(t, data[:, 0], data[:, 1], data[:, 2], settings={"policy": name, "dt": f"{self.dt:g}"})

    def device_columns(self) -> dict[str, np.ndarray]:
        """The device's clock (µs) and flags of each sample."""
        data = np.array(self.rows)
        return {"device_us": data[:, 5], "flags": data[:, 6]}

    def states(self) -> np.ndarray:
        return np.array(self.rows)[:, 1:5]

    def report(self) -> str:
        def ms(values: list[float], *qs: int) -> str:
            return ", ".join(f"p{q} {np.percentile(values, q) * 1e3:.3f}" for q in qs)

        held = swing_up_time(np.arange(len(self.rows)) * self.dt, self.states())
        return "\n".join([
            "swung up and held: " + ("no" if held is None else f"from {held:.2f} s to the end")
            + f" (within {TOLERANCE:g} rad of upright, {MIN_HOLD:g} s at least)",
            f"period (ms): {ms(self.periods[1:] or [0.0], 50, 99)}, max {max(self.periods) * 1e3:.3f}",
            f"round trip (ms): {ms(self.round_trips, 50, 99)}",
            f"deadline misses: {self.missed} of {len(self.rows)} steps",
            f"policy compute (ms): {ms(self.compute, 50, 99)}",
        ])  # fmt: skip
