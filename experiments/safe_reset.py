"""Safe resets on the emulated rig: how long ``RigEnv.reset`` takes to bring a fall to rest, with the rest law and without, on every reality profile.

Run: ``python -m experiments.safe_reset [--resets 50] [--waits 3] [--out results/safe_reset]``.

On each profile (and the model's own plant), the host pumps the pendulum (full torque in the
direction that raises its energy) until its measured speed passes 10 rad/s, then resets:
``--resets`` times with the rest law (``rest="control"``, the default) and ``--waits`` times
with torque 0 until the swing dies away (``rest="wait"``, what a reset did before). Measured
per reset, on the host's clock, the reset's time (its still windows of 0.3 s included); and from
the emulator's log, the time from the fall's last reading until the true state was at rest
for good (issue 29's |θ̇2| < 0.05 rad/s with |θ1| < 0.2 rad, up to 0.35 s after the reset
returned), and the true state over the 0.25 s after it returned, torque 0 on: the largest
|θ̇2| and |θ1| (from the arm's zero: where the reset before zeroed it, which is where the
rest law brings it back to). Printed: the median, the
99th percentile and the largest of each, per profile and way; written: ``safe_reset.json``
and ``safe_reset.png`` (each reset's time, a box per profile and way).
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import tempfile
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
from tqdm import tqdm

from experiments.machine import machine_summary
from rip_gym.evaluation.compare import new_figure, save_figure
from rip_gym.files import atomic_open
from rip_gym.rig.emulator import read_log, start_emulator
from rip_gym.rig.env import RigEnv
from rip_gym.rig.reality import PROFILES

#: The measured pendulum speed (rad/s) a fall reaches before the reset.
FALL = 10.0
#: What the true state is taken over after a reset returned (s after it, from, to).
AFTER = (0.1, 0.35)
STILL_TIME = 0.3
#: Issue 29's rest: |θ̇2| (rad/s) and |θ1| (rad) below these, within GOAL s (p99).
REST, GOAL = (0.05, 0.2), 3.0


def fall(env: RigEnv) -> tuple[float, float]:
    """Pump the pendulum until its measured speed passes `FALL`; that speed, and the device's
    time (s) of that reading."""
    measured = np.zeros(4)
    for _ in range(2000):
        direction = 1.0 if measured[3] * math.sin(measured[1]) >= 0.0 else -1.0
        info = env.step(np.array([direction]))[-1]
        measured = info["measured"]
        if abs(measured[3]) > FALL:
            return float(abs(measured[3])), info["device_us"] * 1e-6
    raise RuntimeError(f"the pendulum did not reach {FALL} rad/s in 10 s of pumping")


def resets(reality: str | None, rest: str, count: int, still_counts: int, bar: tqdm) -> list[dict[str, float]]:
    """`count` resets from a fall on a fresh emulated rig of `reality`; each one's figures."""
    with tempfile.TemporaryDirectory() as folder:
        rig = start_emulator(reality=reality, log=str(pathlib.Path(folder) / "log.csv"))
        env = RigEnv(rig.url, watchdog=1.0, still_time=STILL_TIME, still_counts=still_counts, still_timeout=60.0,
                     rest=rest)  # fmt: skip
        runs = []
        try:
            zeroed = env.reset()[1]["device_us"] * 1e-6
            for _ in range(count):
                speed, fell = fall(env)
                start = time.perf_counter()
                done = env.reset()[1]["device_us"] * 1e-6
                runs.append({"fall": speed, "seconds": time.perf_counter() - start, "zero": zeroed, "done": done,
                             "fell": fell})  # fmt: skip
                zeroed = done
                time.sleep(AFTER[1])
                bar.update()
        finally:
            env.close()
            rig.stop()
        log = read_log(rig.log)
    for run in runs:
        after = (log["t"] > run["done"] + AFTER[0]) & (log["t"] < run["done"] + AFTER[1])
        speeds = np.diff(log["theta2"][after]) / np.diff(log["t"][after])
        run["pendulum_speed"] = float(np.abs(speeds).max())
        zero = log["theta1"][np.searchsorted(log["t"], run["zero"]) - 1]  # where the reset before zeroed the arm
        run["arm"] = float(np.abs(log["theta1"][after] - zero).max())
        run["at_rest"] = at_rest(log, run["fell"], run["done"] + AFTER[1], zero)
    return runs


def at_rest(log: dict[str, np.ndarray], fell: float, until: float, zero: float) -> float:
    """Seconds from `fell` (device time) until the true state was at rest for good up to `until`:
    issue 29's |θ̇2| < 0.05 rad/s with the arm within 0.2 rad of `zero`."""
    span = (log["t"] >= fell) & (log["t"] <= until)
    t, theta1, theta2 = log["t"][span], log["theta1"][span], log["theta2"][span]
    rest = (np.abs(np.diff(theta2) / np.diff(t)) < REST[0]) & (np.abs(theta1[1:] - zero) < REST[1])
    moving = np.flatnonzero(~rest)
    return float(t[moving[-1] + 1] - fell) if moving.size else 0.0


def summary(runs: list[dict[str, float]]) -> dict[str, list[float]]:
    """Median, 99th percentile and largest of each figure."""
    keys = ("seconds", "at_rest", "pendulum_speed", "arm")
    return {k: [float(np.median(v)), float(np.percentile(v, 99)), float(np.max(v))]
            for k in keys if (v := [r[k] for r in runs])}  # fmt: skip


def plot(results: dict[str, dict[str, list[dict[str, float]]]], path: pathlib.Path) -> pathlib.Path:
    fig, axes = new_figure((12.8, 5.6), columns=2)
    axes = axes[0]
    axes[1].sharey(axes[0])
    labels = [f"{profile}\n{rest}" for profile, ways in results.items() for rest in ways]
    for ax, key, title in zip(axes, ("seconds", "at_rest"), ("the reset's time (its still windows included)",
                                                             "the true state at rest for good after")):  # fmt: skip
        ax.boxplot([[r[key] for r in runs] for ways in results.values() for runs in ways.values()], tick_labels=labels)
        ax.set_yscale("log")
        ax.axhline(GOAL, color="0.3", linestyle=":", linewidth=1.0, label=f"issue 29's goal, {GOAL:g} s")
        ax.set_title(title)
        ax.tick_params(axis="x", labelsize=8)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("s from the fall's last step")
    axes[0].legend(fontsize="small", loc="upper left")
    fig.suptitle(f"RigEnv.reset from a fall at {FALL:g} rad/s on the emulated rig: the rest law and torque 0")
    return save_figure(fig, path)


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """Run the experiment; returns its results (the JSON's content)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--resets", type=int, default=50, help="resets with the rest law per profile")
    parser.add_argument("--waits", type=int, default=3, help="resets with torque 0 per profile")
    parser.add_argument("--profiles", default="model," + ",".join(PROFILES), help="model and reality profiles")
    parser.add_argument("--still-counts", type=int, default=1, help="RigEnv's still_counts")
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("results/safe_reset"))
    args = parser.parse_args(argv)
    profiles = args.profiles.split(",")
    unknown = [p for p in profiles if p != "model" and p not in PROFILES]
    if unknown:
        parser.error(f"unknown profiles {unknown}; allowed: model, {', '.join(PROFILES)}")
    args.out.mkdir(parents=True, exist_ok=True)
    results: dict[str, dict[str, list[dict[str, float]]]] = {}
    with tqdm(total=len(profiles) * (args.resets + args.waits), desc="resets") as bar:
        for profile in profiles:
            reality = None if profile == "model" else profile
            results[profile] = {way: resets(reality, way, n, args.still_counts, bar)
                                for way, n in (("control", args.resets), ("wait", args.waits)) if n}  # fmt: skip
    print(machine_summary())
    print("| profile | rest | resets | reset's time (s): median, p99, largest | at rest after (s) "
          "| |θ̇2| after (rad/s) | |θ1| after (rad) |")  # fmt: skip
    print("|---|---|---:|---|---|---|---|")
    for profile, ways in results.items():
        for rest, runs in ways.items():
            s = summary(runs)
            cells = [", ".join(f"{v:.2f}" for v in s[k]) for k in ("seconds", "at_rest", "pendulum_speed", "arm")]
            print(f"| {profile} | {rest} | {len(runs)} | " + " | ".join(cells) + " |")
    out = {"machine": machine_summary(), "fall": FALL, "still_time": STILL_TIME, "still_counts": args.still_counts,
           "results": results}  # fmt: skip
    with atomic_open(args.out / "safe_reset.json") as fh:
        fh.write(json.dumps(out, indent=1).encode())
    print(f"wrote {plot(results, args.out / 'safe_reset.png')}")
    return out


if __name__ == "__main__":
    main()
