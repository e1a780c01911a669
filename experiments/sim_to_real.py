"""Sim to real: a policy's run on the emulated rig, and the env with the rig's delay given the same torques, and the same policy.

Run: ``python -m experiments.sim_to_real [--seconds 0.3] [--out results/sim_to_real]``.

NMPC + balancer runs on the emulated rig (``RotaryInvertedPendulumRig-v1`` at 5 ms on
:func:`rip_gym.rig.emulator.start_emulator`'s default plant) from hanging at rest, for
``--seconds`` (default 0.3 s: the first swing). Then the simulated env, from the same start
(exactly) and with the emulator's integration (RK4 steps of its 1 ms tick: ``substeps=5``):

- **the rig's torques replayed**: the same actions, step for step, with no ``action_delay``,
  with the delay that the round trip suggests (half the run's median round trip, the
  command's way out, plus one tick: a command takes effect at the tick after it arrives),
  and with the delay fitted to the run (the one of :data:`DELAYS` nearest the rig's θ2). What
  differs is only the path's timing, so this is the test of the delay.
- **the policy in the loop**, with the fitted delay: it sees the simulation's counts, and the
  first count that differs from the rig's changes its next torque, so the two part.

The figure (``sim_to_real.png``) has θ2 of each against time; printed are the RMS differences
of θ2 from the rig's over the run (wrapped: upright a turn over is upright), the step where
the policy's torques in the loop first differ from the rig's, and the deadlines the run missed
(a loaded machine's: each holds a torque longer than the replay's 5 ms, which no delay replays).
"""

from __future__ import annotations

import argparse
import math
import pathlib
from collections.abc import Callable, Sequence

import gymnasium as gym
import numpy as np

import rip_gym
from experiments.machine import machine_summary
from rip_gym.evaluation.compare import new_figure, save_figure
from rip_gym.model.angles import wrap
from rip_gym.policies.base import warm_up
from rip_gym.policies.registry import make_policy
from rip_gym.rig.emulator import PLANT_DEFAULTS, start_emulator

DT = 0.005
HANGING = np.array([0.0, -math.pi / 2, 0.0, 0.0])
#: The delays (s) that :func:`fitted_delay` tries: 0 to 5 of the emulator's ticks, by a tenth.
DELAYS = np.round(np.arange(0, 51) * PLANT_DEFAULTS["dt"] / 10, 6)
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


def on_rig(drive: Drive, steps: int) -> tuple[dict, float]:
    """`drive` on the emulated rig; its steps and the median round trip (s)."""
    with start_emulator() as rig:
        env = gym.make(rip_gym.RIG_ENV_ID, device=rig.url, obs_mode="angles", still_time=0.1)
        act = drive(env)
        try:
            obs, _ = env.reset()
            run = steps_of(env, act, obs, steps)
        finally:
            env.close()
    return run, float(np.median([info["round_trip"] for info in run["infos"]]))


def in_simulation(drive: Drive, steps: int, delay: float) -> dict:
    """`drive` on the simulated env with `delay` s of ``action_delay``."""
    substeps = round(DT / PLANT_DEFAULTS["dt"])
    env = gym.make(rip_gym.ENV_ID, obs_mode="angles", action_delay=delay, substeps=substeps)
    act = drive(env)
    obs, _ = env.reset(options={"state": HANGING})
    run = steps_of(env, act, obs, steps)
    env.close()
    return run


def rms(theta2: np.ndarray, rig: np.ndarray) -> float:
    """RMS difference of `theta2` from `rig`'s, wrapped (rad)."""
    return float(np.sqrt(np.mean(wrap(theta2 - rig) ** 2)))


def fitted_delay(rig: dict, drive: Drive, steps: int) -> float:
    """The ``action_delay`` of :data:`DELAYS` whose simulation of `drive` is nearest `rig`'s θ2 (RMS)."""
    errors = [rms(in_simulation(drive, steps, delay)["theta2"], rig["theta2"]) for delay in DELAYS]
    return float(DELAYS[int(np.argmin(errors))])


def plot(t: np.ndarray, drives: dict[str, dict[str, dict]], path: pathlib.Path) -> pathlib.Path:
    fig, axes = new_figure((11.0, 3.8), 1, len(drives))
    for ax, (title, runs) in zip(axes[0], drives.items()):
        for label, run in runs.items():
            ax.plot(t, np.degrees(run["theta2"]), label=label, lw=2.5 if label == "emulated rig" else 1.2)
        ax.set(xlabel="t (s)", ylabel="θ2 (deg)", title=title)
        ax.legend(fontsize="small")
    return save_figure(fig, path)


def main(argv: Sequence[str] | None = None) -> dict[str, float]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=0.3, help="how long (default 0.3 s: the first swing)")
    parser.add_argument("--out", default="results/sim_to_real", help="folder of sim_to_real.png")
    args = parser.parse_args(argv)
    print(machine_summary())
    steps = math.ceil(args.seconds / DT)
    rig, trip = on_rig(nmpc, steps)
    same = replay(rig["actions"])
    suggested, fitted = trip / 2 + PLANT_DEFAULTS["dt"], fitted_delay(rig, same, steps)
    print(f"median round trip {trip * 1e3:.3f} ms; the delay fitted to the run {fitted * 1e3:.2f} ms; "
          f"deadlines missed {rig['infos'][-1]['missed']}")  # fmt: skip
    drives = {
        "the rig's torques replayed in the env": {
            f"env, action_delay {delay * 1e3:.2f} ms{why}": in_simulation(same, steps, delay)
            for delay, why in ((0.0, ""), (suggested, " (half the round trip + a tick)"), (fitted, " (fitted)"))
        },
        "the policy in the loop": {f"env + NMPC, action_delay {fitted * 1e3:.2f} ms": in_simulation(nmpc, steps, fitted)},
    }
    errors = {}
    for title, runs in drives.items():
        print(title)
        for label, run in runs.items():
            errors[label] = rms(run["theta2"], rig["theta2"])
            print(f"  {label}: RMS difference of θ2 from the rig's over {args.seconds:g} s: "
                  f"{math.degrees(errors[label]):.2f}°")  # fmt: skip
    parted = np.flatnonzero(next(iter(drives["the policy in the loop"].values()))["actions"] != rig["actions"])
    print(f"  its torque first differs from the rig's at step {parted[0] if len(parted) else 'none'} of {steps}")
    figure = plot(np.arange(steps + 1) * DT, {t: {"emulated rig": rig, **r} for t, r in drives.items()},
                  pathlib.Path(args.out) / "sim_to_real.png")  # fmt: skip
    print(f"figure: {figure}")
    return errors


if __name__ == "__main__":
    main()
