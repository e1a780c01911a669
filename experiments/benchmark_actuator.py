"""What the latency, lag and push keywords cost a step, and what the env cost before them, in one run.

Run: ``python -m experiments.benchmark_actuator [--baseline REV] [--rounds N]``. Prints the
µs of one ``step`` through ``gym.make`` (median of 20 000) and the env-steps per second of
the native vector env of 1024 rigs, with every new keyword off and with each on
(``action_delay``, ``sensor_delay``, ``torque_lag``, ``pushes``, all four), and the same two
figures on the code of `REV` (default ``220fa20``, the commit before the keywords), checked
out into a temporary worktree. Each figure is measured in a fresh interpreter, the settings
taking turns round after round, and the best of the rounds is shown: the machine's other
jobs only ever slow a run down, so the best run is the one they disturbed least.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import subprocess
import sys
import tempfile

from experiments.machine import machine_summary

PUSHES = {"rate": 1.0, "peak": [0.005, 0.02], "width": [0.01, 0.03]}
SETTINGS = {
    "off": {},
    "action_delay=7 ms": {"action_delay": 0.007},
    "sensor_delay=10 ms": {"sensor_delay": 0.01},
    "torque_lag=10 ms": {"torque_lag": 0.01},
    "pushes": {"pushes": PUSHES},
    "all four": {"action_delay": 0.007, "sensor_delay": 0.01, "torque_lag": 0.01, "pushes": PUSHES},
}
# Measures the rip_gym importable from the working folder with the env keywords of argv[1].
PROBE = (
    "import json, sys, gymnasium as gym, numpy as np, rip_gym;"
    "from experiments.benchmark_env import step_median_us, vector_steps_per_s;"
    "kw = json.loads(sys.argv[1]);"
    "print(json.dumps([step_median_us(gym.make(rip_gym.ENV_ID, **kw), np.array([0.3], dtype=np.float32)),"
    " vector_steps_per_s(gym.make_vec(rip_gym.ENV_ID, num_envs=1024, **kw),"
    " np.full((1024, 1), 0.3, dtype=np.float32))]))"
)


def measure(folder: pathlib.Path, kwargs: dict) -> tuple[float, float]:
    """(µs of a single env's step, env-steps/s of 1024 rigs) of the code in `folder` with `kwargs`."""
    env = {**os.environ, "PYTHONPATH": str(folder), "NUMBA_CACHE_DIR": str(folder / ".numba-benchmark")}
    out = subprocess.run(
        [sys.executable, "-c", PROBE, json.dumps(kwargs)], cwd=folder, env=env, capture_output=True, text=True,
        check=True,
    )  # fmt: skip
    single, vector = json.loads(out.stdout.strip().splitlines()[-1])
    return single, vector


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", default="220fa20", help="the commit measured as before (default 220fa20)")
    parser.add_argument("--rounds", type=int, default=5, help="runs of each setting (default 5)")
    args = parser.parse_args()
    print(machine_summary())
    root = pathlib.Path(__file__).resolve().parents[1]
    with tempfile.TemporaryDirectory() as tmp:
        folder = pathlib.Path(tmp) / "baseline"
        subprocess.run(["git", "-C", str(root), "worktree", "add", "--detach", str(folder), args.baseline],
                       check=True, capture_output=True)  # fmt: skip
        try:
            runs = {f"before ({args.baseline})": (folder, {}), **{n: (root, kw) for n, kw in SETTINGS.items()}}
            for where, kwargs in runs.values():  # compile into each cache first
                measure(where, kwargs)
            results: dict[str, list[tuple[float, float]]] = {name: [] for name in runs}
            for _ in range(args.rounds):
                for name, (where, kwargs) in runs.items():
                    results[name].append(measure(where, kwargs))
        finally:
            subprocess.run(["git", "-C", str(root), "worktree", "remove", "--force", str(folder)], check=True)
    print(f"\nbest of {args.rounds} runs each | one step, µs | 1024 rigs, M env-steps/s")
    print("|---|---:|---:|")
    for name, values in results.items():
        print(f"| {name} | {min(v[0] for v in values):.2f} | {max(v[1] for v in values) / 1e6:.2f} |")


if __name__ == "__main__":
    main()
