"""Identification through the rig's path: ``rip-gym run excite`` on an emulated rig, then ``rip-gym identify``.

Run: ``python -m experiments.identify_rig [--rigs 3] [--seconds 20] [--tick 0.0002] [--actuator]``. For each hidden rig
(:func:`experiments.identify.hidden_rig`, seeds 0 … N−1), an emulated rig with those
parameters (:func:`rip_gym.rig.emulator.start_emulator`) is excited in real time by the two
commands a user runs, as subprocesses::

    rip-gym run excite --device URL --seconds S --out DIR
    rip-gym identify DIR/run.csv --json DIR/identify.json

and prints the largest relative error of the inertial and gravity base parameters (issue
18's goal: within 3 %), of Fv1 and Fc1, and the fit on the held-out end of the run. What
the rig's path adds to the simulated identification of ``experiments.identify``: the
emulator's ticks (a command takes effect at the tick after it arrives, the counts are those
of the last tick), the host's real-time loop and its misses.

The emulator ticks every ``--tick`` s: 0.2 ms here, where a board's encoder counters and PWM
are read and set when a frame comes. At the emulator's default 1 ms a command takes effect
0.5 ms late on average and the counts are 0.5 ms old, a delay the fit's model does not have:
rigs 0–2 then missed the goal (worst 5.55 %), and met it at 0.2 ms (worst 2.29 %; the
2-core EPYC, load average 0.6, 2026-12-17). The finer tick costs the emulator a third of a
core instead of a tenth. ``--actuator`` identifies the path's delay and lag beside the model
(``rip-gym identify --actuator``), the other way to take the ticks' delay into the fit: with it,
at the 1 ms tick, rigs 0–19 were within 0.82 % (median 0.28 %; quiet host, 2026-12-25).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from collections.abc import Sequence

import numpy as np

from experiments.identify import GOALS, INERTIAL, base_errors, hidden_rig
from experiments.machine import machine_summary
from rip_gym.model.params import PRESETS
from rip_gym.rig.emulator import start_emulator

#: The emulator's tick (s): see above.
TICK = 0.0002


def rip_gym(*args: str) -> str:
    """Run ``rip-gym ARGS``; its stdout, or a RuntimeError with its stderr."""
    done = subprocess.run([sys.executable, "-m", "rip_gym.cli.main", *args], capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"rip-gym {args[0]} failed: {done.stderr.strip()}")
    return done.stdout


def identify_rig(seed: int, seconds: float, folder: str, tick: float, actuator: bool = False) -> dict[str, float]:
    """The relative errors of the base parameters of hidden rig `seed`, the fit (%), and with
    `actuator` the identified delay and lag (s)."""
    truth = hidden_rig(np.random.default_rng(seed))
    with start_emulator(env={"params": truth.as_dict(), "dt": tick}, seed=seed) as rig:
        rip_gym("run", "excite", "--device", rig.url, "--seconds", str(seconds), "--out", folder,
                "--rig-arg", "still_time=0.1")  # fmt: skip
    rip_gym("identify", f"{folder}/run.csv", "--json", f"{folder}/identify.json", *(["--actuator"] if actuator else []))
    found = json.loads(open(f"{folder}/identify.json", encoding="utf-8").read())
    errors = base_errors(found["base"], PRESETS["default"], truth)  # identify's reference: "default"
    fitted = found.get("actuator", {})
    return {**errors, "fit": min(found["fit"]["theta1"], found["fit"]["theta2"]),
            "delay": fitted.get("action_delay"), "lag": fitted.get("torque_lag")}  # fmt: skip


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rigs", type=int, default=3, help="hidden rigs, seeds 0..N-1 (default 3)")
    parser.add_argument("--seconds", type=float, default=20.0, help="excitation per rig (default 20)")
    parser.add_argument("--tick", type=float, default=TICK, help=f"the emulator's tick, s (default {TICK:g})")
    parser.add_argument("--actuator", action="store_true", help="identify the path's delay and lag too")
    args = parser.parse_args(argv)
    print(machine_summary())
    print(f"the emulator's tick: {args.tick * 1e3:g} ms")
    worst = 0.0
    for seed in range(args.rigs):
        with tempfile.TemporaryDirectory() as folder:
            e = identify_rig(seed, args.seconds, folder, args.tick, args.actuator)
        inertial = max(abs(e[n]) for n in INERTIAL)
        worst = max(worst, inertial)
        path = "" if e["delay"] is None else f", delay {e['delay'] * 1e3:.2f} ms, lag {e['lag'] * 1e3:.2f} ms"
        print(f"rig {seed}: inertial and gravity {100 * inertial:.2f} %, Fv1 {100 * e['Fv1']:+.2f} %, "
              f"Fc1 {100 * e['Fc1']:+.2f} %, held-out fit {e['fit']:.1f} %{path}")  # fmt: skip
    goal = GOALS["inertia and gravity"]
    print(f"worst inertial and gravity error {100 * worst:.2f} % (goal {100 * goal:g} %): "
          f"{'met' if worst <= goal else 'not met'}")  # fmt: skip


if __name__ == "__main__":
    main()
