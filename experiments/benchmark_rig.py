"""Real time on the emulated rig: rip-gym's loop against the peers', the round trip, Ctrl-C, SIGKILL.

Run: ``python -m experiments.benchmark_rig [--seconds 60] [--seeds 10]``. Every part drives
an emulated rig (:func:`rip_gym.rig.emulator.start_emulator`, the default plant, a link
latency of U(0, 0.1 ms) seeded by the rig's seed) over a local socket, and prints, in one
run on this machine (issue 18's goals in brackets):

* NMPC + balancer on ``RotaryInvertedPendulumRig-v1`` at 5 ms for ``--seconds`` s, one run
  per emulator seed: swung up and held to the end, judged on the emulator's log of the true
  angles (rip-gym's rule: within 0.2 rad of upright from some time on) [10 of 10, as in
  simulation, which the same script runs beside it]; the period's p50, p99 and max and its
  p99 distance from 5 ms [≤ 0.5 ms]; deadline misses [≤ 0.1 %]; the round trip; and the
  emulator's own loop, how late its ticks ran (p99, max);
* the peers' loop on the first seed: the same policy and env with ``hold="none"`` behind
  :class:`SleepToPeriod`, the ``time.sleep(dt - elapsed)`` before each step of
  Armandpl/furuta's ``ControlFrequency`` wrapper; its period figures next to ours (a miss:
  a period more than 1.5 dt);
* the round trip of a bare reading (request sent to STATE received), 2 000 times
  [p50 ≤ 200 µs];
* Ctrl-C: SIGINT to ``rip-gym run nmpc`` once it runs; the time from the signal to the
  first tick at which the emulator applies the host's torque 0 [within one period];
* SIGKILL of the same command: the time to the watchdog's torque 0 [≤ 50 ms + a period].
"""

from __future__ import annotations

import argparse
import math
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np

import rip_gym
from experiments.machine import machine_summary
from rip_gym.evaluation.evaluate import evaluate, swing_up_time
from rip_gym.policies.registry import make_policy
from rip_gym.policies.base import warm_up
from rip_gym.rig.device import make_device
from rip_gym.rig.emulator import read_log, start_emulator
from rip_gym.rig.protocol import Flag

DT = 0.005
JITTER = 1e-4
#: RigEnv's keywords for every run here: a short wait for stillness, the arm free to turn.
RIG = {"still_time": 0.1}


class SleepToPeriod(gym.Wrapper):
    """The peers' loop: before each step, sleep what is left of dt since the last step returned."""

    def __init__(self, env: gym.Env, dt: float) -> None:
        super().__init__(env)
        self.dt, self.last = dt, None

    def step(self, action: Any) -> Any:
        if self.last is not None and (left := self.dt - (time.perf_counter() - self.last)) > 0:
            time.sleep(left)
        result = self.env.step(action)
        self.last = time.perf_counter()
        return result

    def reset(self, **kwargs: Any) -> Any:
        self.last = None
        return self.env.reset(**kwargs)


def drive(url: str, seconds: float, peers: bool) -> dict[str, Any]:
    """NMPC + balancer on the rig at `url` for `seconds`; the loop's figures (s)."""
    steps = math.ceil(seconds / DT)
    env = gym.make(rip_gym.RIG_ENV_ID, device=url, hold="none" if peers else "spin", **RIG)
    env = SleepToPeriod(env, DT) if peers else env
    policy = make_policy("nmpc", env)
    warm_up(policy, "trig")
    periods, trips = [], []
    try:
        obs, _ = env.reset()
        for k in range(steps):
            action, _ = policy.predict(obs, episode_start=np.array([k == 0]))
            obs, _, terminated, _, info = env.step(action)
            periods.append(info["period"])
            trips.append(info["round_trip"])
            if terminated:
                break
    finally:
        env.close()
    periods = np.array(periods[1:])
    missed = info["missed"] if not peers else int(np.sum(periods > 1.5 * DT))
    return {"periods": periods, "trips": np.array(trips), "missed": missed, "steps": len(trips)}


def held(log: dict[str, np.ndarray]) -> float | None:
    """When the true pendulum came up to stay, over the ticks the host commanded (None: it did not)."""
    commanded = np.flatnonzero(log["command"] != 0.0)
    end = commanded[-1] + 1 if len(commanded) else 0
    states = np.zeros((end, 4))
    states[:, 0], states[:, 1] = log["theta1"][:end], log["theta2"][:end]
    return swing_up_time(log["t"][:end], states) if end else None


def run_seed(seed: int, seconds: float, peers: bool, folder: str) -> dict[str, Any]:
    """One emulator of `seed`, driven by our loop or the peers'; the figures and the emulator's."""
    with start_emulator(seed=seed, jitter=JITTER, log=f"{folder}/emulator{seed}{'p' * peers}.csv") as rig:
        figures = drive(rig.url, seconds, peers)
    log = read_log(rig.log)
    return {**figures, "up": held(log), "lateness": log["lateness"]}


def ms(values: np.ndarray, *qs: float) -> str:
    return " ".join(f"p{q:g} {np.percentile(values, q) * 1e3:.3f}" for q in qs)


def loop_line(label: str, r: dict[str, Any]) -> str:
    off = np.percentile(np.abs(r["periods"] - DT), 99) * 1e3
    up = "not held" if r["up"] is None else f"held from {r['up']:.2f} s"
    return (
        f"  {label}: {up}; period ms {ms(r['periods'], 50, 99)} max {r['periods'].max() * 1e3:.3f}, "
        f"p99 |period - 5 ms| {off:.3f} ms; missed {r['missed']} of {r['steps']} "
        f"({100 * r['missed'] / r['steps']:.2f} %); round trip ms {ms(r['trips'], 50, 99)}; "
        f"emulator ticks late ms {ms(r['lateness'], 99)} max {r['lateness'].max() * 1e3:.3f}"
    )


def bare_round_trip(count: int = 2000) -> np.ndarray:
    """Seconds from a request sent to its STATE received, `count` readings in a row."""
    with start_emulator() as rig, make_device(rig.url) as device:
        device.read()
        return np.array([device.read().round_trip for _ in range(count)])


def _default_sigint() -> None:
    # A background job (`cmd &`) starts with SIGINT ignored, and a child inherits that.
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def stop_by(sig: int, folder: str) -> float:
    """Seconds from `sig` sent to ``rip-gym run nmpc`` to the first tick that applied torque 0."""
    with start_emulator(log=f"{folder}/emulator-{sig}.csv") as rig:
        argv = [sys.executable, "-m", "rip_gym.cli.main", "run", "nmpc", "--device", rig.url, "--seconds", "30",
                "--out", f"{folder}/run-{sig}", "--rig-arg", "still_time=0.1"]  # fmt: skip
        host = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                                preexec_fn=_default_sigint)
        try:
            while "t " not in host.stderr.read(8):  # its first status line: it runs
                pass
            time.sleep(1.0)
            host.send_signal(sig)
            sent = time.perf_counter() - rig.origin
            host.wait(30)
            time.sleep(0.2)  # the rig runs on past the watchdog's time before it stops
        finally:
            host.kill()
            host.wait()
    log = read_log(rig.log)
    after = np.flatnonzero((log["t"] > sent) & (log["torque"] == 0.0))
    if not len(after):
        raise RuntimeError(f"the rig's torque never went to 0 after signal {sig}")
    first = int(after[0])
    if sig == signal.SIGKILL:
        assert int(log["flags"][first]) & Flag.WATCHDOG, "torque 0 not from the watchdog"
    return float(log["t"][first] - sent)


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0, help="each run's length (default 60)")
    parser.add_argument("--seeds", type=int, default=10, help="emulator seeds 0..N-1 (default 10)")
    args = parser.parse_args(argv)
    print(machine_summary())
    sim = evaluate("nmpc", episodes=args.seeds, progress=False)
    print(f"simulation (the default env, 5 s): swung up and held {sim['aggregate']['swung_up']} of {args.seeds}")
    with tempfile.TemporaryDirectory() as folder:
        print(f"NMPC + balancer on the emulated rig, {args.seconds:g} s at 5 ms, rip-gym's loop (hold='spin'):")
        ours = [run_seed(seed, args.seconds, False, folder) for seed in range(args.seeds)]
        for seed, r in enumerate(ours):
            print(loop_line(f"seed {seed}", r))
        print(f"  held in {sum(r['up'] is not None for r in ours)} of {args.seeds}")
        print("the peers' loop (time.sleep(dt - elapsed) before each step, hold='none'), seed 0:")
        print(loop_line("seed 0", run_seed(0, args.seconds, True, folder)))
        trips = bare_round_trip()
        print(f"bare round trip, 2000 readings: p50 {np.median(trips) * 1e6:.0f} µs, "
              f"p99 {np.percentile(trips, 99) * 1e6:.0f} µs")  # fmt: skip
        print(f"Ctrl-C of rip-gym run: torque 0 applied {stop_by(signal.SIGINT, folder) * 1e3:.1f} ms after the "
              f"signal (one period: {DT * 1e3:g} ms)")  # fmt: skip
        print(f"SIGKILL of rip-gym run: the watchdog's torque 0 {stop_by(signal.SIGKILL, folder) * 1e3:.1f} ms "
              "after the signal (watchdog 50 ms)")  # fmt: skip


if __name__ == "__main__":
    main()
