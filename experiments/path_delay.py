"""The path's delay: a policy's run on the emulated rig, its path's delay measured, and the env given the rig's torques at the rig's own times, and the same policy.

Run: ``python -m experiments.path_delay [--seconds 0.3] [--out results/path_delay]``.

NMPC + balancer runs on the emulated rig (``RotaryInvertedPendulumRig-v1`` at 5 ms on
:func:`rip_gym.rig.emulator.start_emulator`'s default plant, its log kept) from hanging at
rest, for ``--seconds`` (default 0.3 s: the first swing). Each step's **delay** is measured on
the emulator's log: the ticks from the step's reading (the tick its counts are of) to the first
tick that applies its torque. Then the simulated env, from the same start (exactly), at the
emulator's tick (1 ms, its RK4 step):

- **the rig's torques at the rig's times**: each torque from its reading's tick (the device's
  clock, so a deadline the host missed is held as long as the rig held it) plus a delay,
  until the next's: with no delay, with half the run's median round trip plus one tick (what
  the host alone suggests: the command's way out, and a command takes effect at the tick after
  it arrives), with the median measured delay, and with each step's measured delay. The last
  replays the rig exactly, at any load: the check that the measurement is the path's. A
  single delay does not, where the steps' delays are a mix of whole ticks.
- **the policy in the loop**, on the env as a user makes it (5 ms steps, ``action_delay`` the
  median delay): it sees the simulation's counts, and the first count that differs from the
  rig's changes its next torque, so the two part.

With the period kept, the replay with one delay is the env's 5 ms steps with that
``action_delay``, bit for bit (``tests/test_path_delay.py``). The figure (``path_delay.png``)
has the replays' θ2 less the rig's, and the loop's θ2, against time; printed are the measured
delays, the RMS differences of θ2 from the rig's over the run (wrapped: upright a turn over is
upright), the step where the policy's torques in the loop first differ from the rig's, and the
deadlines the run missed.
"""

from __future__ import annotations

import argparse
import math
import pathlib
import tempfile
from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np

import rip_gym
from experiments.machine import machine_summary
from rip_gym.evaluation.compare import new_figure, save_figure
from rip_gym.model.angles import wrap
from rip_gym.policies.base import warm_up
from rip_gym.policies.registry import make_policy
from rip_gym.rig.emulator import PLANT_DEFAULTS, read_log, start_emulator

DT = 0.005
TICK = PLANT_DEFAULTS["dt"]
HANGING = np.array([0.0, -math.pi / 2, 0.0, 0.0])
#: The most ticks past the next reading that :func:`measured_ticks` looks for a torque.
MOST_TICKS = 5
#: A drive: ``drive(env)`` gives ``action(k, obs)`` for `env`.
Drive = Callable[[gym.Env], Callable[[int, np.ndarray], np.ndarray]]


def nmpc(env: gym.Env) -> Callable[[int, np.ndarray], np.ndarray]:
    """NMPC + balancer made for `env`, its kernels loaded before the clock runs."""
    policy = make_policy("nmpc", env)
    warm_up(policy, "angles")
    return lambda k, obs: policy.predict(obs, episode_start=np.array([k == 0]))[0]


def replay(actions: np.ndarray) -> Drive:
    """The drive that takes `actions`, one a step, whatever it observes."""
    return lambda env: lambda k, obs: np.array([actions[k]], np.float32)


def steps_of(env: gym.Env, act: Callable[[int, np.ndarray], np.ndarray], obs: np.ndarray, steps: int) -> dict:
    """θ2 measured before each step and after the last, the actions, and the info of each step."""
    theta2, actions, infos = [float(obs[1])], [], []
    for k in range(steps):
        action = act(k, obs)
        obs, *_, info = env.step(action)
        theta2.append(float(obs[1]))
        actions.append(float(action[0]))
        infos.append(info)
    return {"theta2": np.unwrap(np.array(theta2)), "actions": np.array(actions, np.float32), "infos": infos}


def on_rig(drive: Drive, steps: int) -> tuple[dict, dict[str, np.ndarray]]:
    """`drive` on the emulated rig: its steps, with ``ticks`` (each reading's tick of the
    device's clock, from the reset's) and ``torque_limit``; and the emulator's log."""
    with tempfile.TemporaryDirectory() as folder:
        log = str(pathlib.Path(folder) / "emulator.csv")
        with start_emulator(log=log) as rig:
            env = gym.make(rip_gym.RIG_ENV_ID, device=rig.url, obs_mode="angles", still_time=0.1)
            act = drive(env)
            try:
                obs, info = env.reset()
                run = steps_of(env, act, obs, steps)
            finally:
                env.close()
        device_us = np.array([info["device_us"]] + [i["device_us"] for i in run["infos"]])
        run["ticks"] = np.round((device_us - device_us[0]) * 1e-6 / TICK).astype(int)
        run["t0"], run["torque_limit"] = device_us[0] * 1e-6, env.unwrapped.torque_limit
        return run, read_log(log)


def measured_ticks(run: dict, log: dict[str, np.ndarray]) -> np.ndarray:
    """Each step's delay on the emulator's `log`: ticks from its reading's to the first that
    applies its torque; -1 for a torque no tick applied (the next command came first). A torque
    equal to the one before is not told apart from it: it keeps the delay before (the same replay)."""
    start = int(np.argmin(np.abs(log["t"] - run["t0"])))  # the reset's reading's tick
    sent = (np.clip(run["actions"], -1.0, 1.0) * run["torque_limit"]).astype(np.float32)  # as the COMMAND carries it
    delays = np.full(len(sent), -1)
    for k, torque in enumerate(sent):
        if k and torque == sent[k - 1]:
            delays[k] = delays[k - 1]
            continue
        tick, end = start + run["ticks"][k], start + run["ticks"][k + 1] + MOST_TICKS + 1
        applied = np.flatnonzero(np.isclose(log["torque"][tick:end], torque, rtol=1e-6, atol=0.0))  # 9 digits of a float32
        delays[k] = applied[0] if len(applied) else -1
    return delays


def at_rig_times(run: dict, delays: int | np.ndarray) -> dict:
    """The env at the tick given `run`'s torques at its readings' ticks plus `delays` (ticks:
    one for all, or one a step, -1 for a torque never applied), each until the next's."""
    ticks = run["ticks"]
    torque = np.zeros(ticks[-1], np.float32)
    for k, delay in enumerate(np.broadcast_to(delays, ticks[:-1].shape)):
        if delay >= 0:
            torque[min(ticks[k] + delay, ticks[-1]):] = run["actions"][k]
    simulated = in_simulation(replay(torque), ticks[-1], 0.0, TICK)
    return {**simulated, "theta2": simulated["theta2"][ticks]}


def in_simulation(drive: Drive, steps: int, delay: float, dt: float = DT) -> dict:
    """`drive` on the simulated env at `dt` with `delay` s of ``action_delay``, in the emulator's ticks."""
    substeps = round(dt / TICK)
    env = gym.make(rip_gym.ENV_ID, obs_mode="angles", dt=dt, action_delay=delay, substeps=substeps)
    act = drive(env)
    obs, _ = env.reset(options={"state": HANGING})
    run = steps_of(env, act, obs, steps)
    env.close()
    return run


def rms(theta2: np.ndarray, rig: np.ndarray) -> float:
    """RMS difference of `theta2` from `rig`'s, wrapped (rad)."""
    return float(np.sqrt(np.mean(wrap(theta2 - rig) ** 2)))


def plot(drives: dict[str, dict[str, dict]], rig: dict, path: pathlib.Path) -> pathlib.Path:
    """θ2 against the rig's clock: the replays' difference from the rig's (first panel), then the loop's θ2."""
    t = rig["ticks"] * TICK
    fig, axes = new_figure((11.0, 3.8), 1, len(drives))
    for j, (ax, (title, runs)) in enumerate(zip(axes[0], drives.items())):
        base = rig["theta2"] if j == 0 else 0.0
        ax.plot(t, np.degrees(wrap(rig["theta2"] - base)), label="emulated rig", lw=3.0)
        for (label, run), style in zip(runs.items(), ("-", "--", ":", "-.")):  # a line on another still shows
            ax.plot(t, np.degrees(wrap(run["theta2"] - base)), style, label=label, lw=1.5)
        ax.set(xlabel="t (s)", ylabel="θ2 − the rig's θ2 (deg)" if j == 0 else "θ2 (deg)", title=title)
        ax.legend(fontsize="small")
    return save_figure(fig, path)


def report(rig: dict, delays: np.ndarray, steps: int) -> tuple[dict[str, dict[str, dict]], int]:
    """The replays and the policy in the loop, by panel and label, and the median delay (ticks); the delays printed."""
    trip = float(np.median([info["round_trip"] for info in rig["infos"]]))
    found = delays[delays >= 0]
    suggested, median = round((trip / 2 + TICK) / TICK), int(np.median(found))
    print(f"median round trip {trip * 1e3:.3f} ms; each step's delay on the emulator's log: "
          f"{', '.join(f'{n} ticks {np.sum(found == n)}×' for n in np.unique(found))}"
          f"{f', never applied {np.sum(delays < 0)}×' if np.any(delays < 0) else ''}; "
          f"deadlines missed {rig['infos'][-1]['missed']}")  # fmt: skip
    return {
        "the rig's torques at the rig's times, in the env": {
            **{f"env, delay {n * TICK * 1e3:.0f} ms{why}": at_rig_times(rig, n)
               for n, why in ((0, ""), (suggested, " (half the round trip + a tick)"), (median, " (the median measured)"))},
            "env, each step's measured delay": at_rig_times(rig, delays),
        },  # fmt: skip
        "the policy in the loop": {
            f"env + NMPC, action_delay {median * TICK * 1e3:.0f} ms": in_simulation(nmpc, steps, median * TICK)
        },
    }, median


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """The run; returns ``errors`` (rad, by label), ``delays`` (each step's measured ticks) and their ``median``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=0.3, help="how long (default 0.3 s: the first swing)")
    parser.add_argument("--out", default="results/path_delay", help="folder of path_delay.png")
    args = parser.parse_args(argv)
    print(machine_summary())
    steps = math.ceil(args.seconds / DT)
    rig, log = on_rig(nmpc, steps)
    delays = measured_ticks(rig, log)
    drives, median = report(rig, delays, steps)
    errors = {}
    for title, runs in drives.items():
        print(title)
        for label, run in runs.items():
            errors[label] = rms(run["theta2"], rig["theta2"])
            print(f"  {label}: RMS difference of θ2 from the rig's over {args.seconds:g} s: "
                  f"{math.degrees(errors[label]):.2f}°")  # fmt: skip
    parted = np.flatnonzero(next(iter(drives["the policy in the loop"].values()))["actions"] != rig["actions"])
    print(f"  its torque first differs from the rig's at step {parted[0] if len(parted) else 'none'} of {steps}")
    figure = plot(drives, rig, pathlib.Path(args.out) / "path_delay.png")
    print(f"figure: {figure}")
    return {"errors": errors, "delays": delays, "median": median}


if __name__ == "__main__":
    main()
