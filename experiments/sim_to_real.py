"""Sim to real: the same policy from the same start on the emulated rig and on the env with the rig's delay.

Run: ``python -m experiments.sim_to_real [--seconds 0.3] [--out results/sim_to_real]``.

1. NMPC + balancer on the emulated rig (``RotaryInvertedPendulumRig-v1`` at 5 ms on
   :func:`rip_gym.rig.emulator.start_emulator`'s default plant) from hanging at rest, for
   ``--seconds``: the measured angles of every step and the round trips.
2. The same policy on the simulated env from the same start (hanging at rest, exactly), with
   the emulator's integration (RK4 steps of its 1 ms tick: ``substeps=5``), without a delay
   and with ``action_delay`` set to the delay of the rig's path: half the
   run's median round trip (the command's way out), plus one tick of the emulator (a
   command takes effect at the tick after it arrives, and the counts are those of the
   tick before: half a tick each on average).
3. The first swing side by side: θ2 of the three against time (``sim_to_real.png``), and
   the RMS difference of each simulation's θ2 from the rig's over the run (wrapped: upright
   a turn over is upright). The default 0.3 s is the first swing: later, the swing-up is
   chaotic, and two runs on the rig itself part (its host's timing differs run to run).
"""

from __future__ import annotations

import argparse
import math
import pathlib
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np

import rip_gym
from experiments.machine import machine_summary
from rip_gym.evaluation.compare import new_figure, save_figure
from rip_gym.model.angles import wrap
from rip_gym.policies.registry import make_policy
from rip_gym.rig.emulator import PLANT_DEFAULTS, start_emulator

DT = 0.005
HANGING = np.array([0.0, -math.pi / 2, 0.0, 0.0])


def on_rig(steps: int) -> tuple[np.ndarray, float]:
    """θ2 measured at each step on the emulated rig, and the median round trip (s)."""
    with start_emulator() as rig:
        env = gym.make(rip_gym.RIG_ENV_ID, device=rig.url, obs_mode="angles", still_time=0.1)
        policy = make_policy("nmpc", env)
        policy.predict(HANGING.astype(np.float32))  # its kernels load before the clock runs
        policy.reset()
        try:
            obs, _ = env.reset()
            theta2, trips = [float(obs[1])], []
            for k in range(steps):
                action, _ = policy.predict(obs, episode_start=np.array([k == 0]))
                obs, *_, info = env.step(action)
                theta2.append(info["measured"][1])
                trips.append(info["round_trip"])
        finally:
            env.close()
    return np.unwrap(np.array(theta2)), float(np.median(trips))


def in_simulation(steps: int, delay: float) -> np.ndarray:
    """θ2 measured at each step of the simulated env with `delay` s of ``action_delay``."""
    substeps = round(DT / PLANT_DEFAULTS["dt"])
    env = gym.make(rip_gym.ENV_ID, obs_mode="angles", action_delay=delay, substeps=substeps)
    policy = make_policy("nmpc", env)
    obs, _ = env.reset(options={"state": HANGING})
    theta2 = [obs[1]]
    for k in range(steps):
        action, _ = policy.predict(obs, episode_start=np.array([k == 0]))
        obs, *_ = env.step(action)
        theta2.append(obs[1])
    env.close()
    return np.unwrap(np.array(theta2, dtype=float))


def plot(t: np.ndarray, runs: dict[str, np.ndarray], path: pathlib.Path) -> pathlib.Path:
    fig, ax = new_figure((8.0, 3.5))
    for label, theta2 in runs.items():
        ax.plot(t, np.degrees(theta2), label=label)
    ax.set(xlabel="t (s)", ylabel="θ2 (deg)", title="the first swing: emulated rig and simulation")
    ax.legend()
    return save_figure(fig, path)


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=0.3, help="how long (default 0.3 s: the first swing)")
    parser.add_argument("--out", default="results/sim_to_real", help="folder of sim_to_real.png")
    args = parser.parse_args(argv)
    print(machine_summary())
    steps = math.ceil(args.seconds / DT)
    rig, trip = on_rig(steps)
    delay = trip / 2 + PLANT_DEFAULTS["dt"]
    runs = {"emulated rig": rig, "env, no delay": in_simulation(steps, 0.0),
            f"env, action_delay {delay * 1e3:.2f} ms": in_simulation(steps, delay)}  # fmt: skip
    errors = {label: float(np.sqrt(np.mean(wrap(theta2 - rig) ** 2))) for label, theta2 in list(runs.items())[1:]}
    print(f"median round trip on the rig {trip * 1e3:.3f} ms: action_delay {delay * 1e3:.3f} ms")
    for label, error in errors.items():
        print(f"  {label}: RMS difference of θ2 from the rig's over {args.seconds:g} s: {math.degrees(error):.2f}°")
    print(f"figure: {plot(np.arange(steps + 1) * DT, runs, pathlib.Path(args.out) / 'sim_to_real.png')}")
    return errors


if __name__ == "__main__":
    main()
