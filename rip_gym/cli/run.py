"""Layer 7: ``rip-gym run``, a registered policy in real time on a rig, logged as ``identify`` reads it."""

from __future__ import annotations

import argparse
import dataclasses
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
from rip_gym.identification.runs import Episode, Run, check_minari, write_csv, write_minari
from rip_gym.policies.registry import make_policy
from rip_gym.policies.base import warm_up

__all__ = ["configure", "run_on_rig"]

#: Status lines a second.
STATUS_RATE = 4
#: The keywords that the rig's env and the simulated env share, with the same meaning.
SENSING = ("dt", "torque_limit", "encoder_counts", "velocity_estimator", "washout_cutoff", "obs_mode", "reward_weights")


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the options of ``rip-gym run`` to `parser` and set [`run_on_rig`][rip_gym.cli.run.run_on_rig] as its ``run``."""
    parser.description = (
        "Run a registered policy in real time on a rig (RotaryInvertedPendulumRig-v1) with a live status "
        "line; write the run as the CSV that rip-gym identify reads (t,u,theta1,theta2,device_us,flags), "
        "a plot and, with --minari, a Minari dataset, and print the loop's timing. Ctrl-C sends torque 0 and keeps the log up to the last sample."
    )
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
    """Run the policy of `args` on its rig; returns the exit code (130 after Ctrl-C)."""
    from rip_gym.plotting import plot_trajectory

    name = chosen_policy(args)
    if args.minari:
        check_minari(args.minari)  # before the rig moves: a taken name or a missing extra loses no run
    rig_kwargs = parse_overrides(args.rig_arg, "--rig-arg", "arm_limit=3.0")
    dt = rig_kwargs.get("dt", 0.005)
    steps = max(1, math.ceil(args.seconds / dt))
    env = gym.make(rip_gym.RIG_ENV_ID, device=args.device, max_episode_steps=steps, **rig_kwargs)
    policy = make_policy(name, env, **parse_overrides(args.policy_arg, "--policy-arg", "params='rig.json'"))
    log, code = _Log(env.unwrapped.dt), 0
    try:
        _loop(env, policy, steps, log)
    except KeyboardInterrupt:  # torque 0 was sent by the device's handler; what was run is kept
        print("\ninterrupted: torque 0 sent", file=sys.stderr)
        code = 130
        if log.episode.truncations:  # the episode ends at its last sample, cut short
            log.episode.truncations[-1] = True
    finally:
        env.close()
    out = pathlib.Path(args.out)
    if log.rows:
        run = log.run(name)
        print(f"\nlog: {write_csv(run, out / 'run.csv', log.device_columns())}")
        plot = plot_trajectory(run.t, log.states(), run.u, out / "run.png", title=f"rip-gym run: {name}")
        print(f"plot: {plot}")
        print(log.report())
        if args.minari:
            dataset = write_minari(args.minari, [log.episode], env, _simulated(env), algorithm_name=name)
            print(f"Minari dataset {dataset.id}: {dataset.total_steps} steps")
    return code


def _simulated(env: gym.Env) -> gym.envs.registration.EnvSpec:
    """The simulated env with `env`'s sensing, period, reward and time limit: a rig's run's eval env."""
    sensing = {key: value for key, value in env.spec.kwargs.items() if key in SENSING}
    return dataclasses.replace(gym.spec(rip_gym.ENV_ID), kwargs=sensing, max_episode_steps=env.spec.max_episode_steps)


def _loop(env: gym.Env, policy: Any, steps: int, log: _Log) -> None:
    warm_up(policy, env.unwrapped.obs_mode)
    obs, _ = env.reset()
    log.episode = Episode(None, [obs])
    shown = time.perf_counter()
    for k in range(steps):
        start = time.perf_counter()
        action, _ = policy.predict(obs, episode_start=np.array([k == 0]))
        log.compute.append(time.perf_counter() - start)
        obs, reward, terminated, truncated, info = env.step(action)
        log.add(float(np.clip(action[0], -1, 1)) * env.unwrapped.torque_limit, info)
        log.episode.add(obs, action, reward, terminated, truncated, info["torque"])
        if time.perf_counter() - shown > 1.0 / STATUS_RATE:
            shown = time.perf_counter()
            print(f"\r{log.status()}", end="", file=sys.stderr, flush=True)
        if terminated or truncated:
            print(f"\nstopped: {info.get('stop', 'the episode ended')}", file=sys.stderr)
            return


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

    def add(self, torque: float, info: dict) -> None:
        self.rows.append((torque, *info["measured"], info["device_us"], int(info["flags"])))
        self.periods.append(info["period"])
        self.round_trips.append(info["round_trip"])
        self.missed = info["missed"]

    def status(self) -> str:
        u, th1, th2 = self.rows[-1][:3]
        p99 = np.percentile(self.periods, 99) * 1e3
        angles = f"θ1 {math.degrees(th1):7.1f}°  θ2 {math.degrees(th2):7.1f}°"
        loop = f"period p99 {p99:.2f} ms  missed {self.missed}"
        return f"t {len(self.rows) * self.dt:6.2f} s  {angles}  u {u:+.3f} N·m  {loop}"

    def run(self, name: str) -> Run:
        """The log as a run: the torque commanded at each sample (held to the next), the angles then."""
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

        return "\n".join([
            f"period (ms): {ms(self.periods[1:] or [0.0], 50, 99)}, max {max(self.periods) * 1e3:.3f}",
            f"round trip (ms): {ms(self.round_trips, 50, 99)}",
            f"deadline misses: {self.missed} of {len(self.rows)} steps",
            f"policy compute (ms): {ms(self.compute, 50, 99)}",
        ])  # fmt: skip
