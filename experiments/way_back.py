"""The way back from an emulated rig that hides what the model lacks to NMPC + balancer that holds it, on every reality profile.

Run: ``python -m experiments.way_back [--profiles usb-serial,cable,dc-motor] [--runs 20]
[--seconds 10] [--excite 20] [--out results/way_back]``.

Per profile, an emulated rig of it (``rip-gym rig emulate --reality NAME``; the host is told
nothing of it) and the commands of the rigs page's walk-through, as a user runs them::

    rip-gym run excite --device URL --seconds 20 --out OUT/PROFILE/excite
    rip-gym identify OUT/PROFILE/excite/run.csv --actuator --params-out OUT/PROFILE/rig.json

then NMPC + balancer on the same rig, ``--runs`` episodes of ``--seconds`` each, reset between
them by ``RigEnv.reset``'s rest law: **nominal** (the default model, as shipped),
**identified** (``params=rig.json``) and **identified + actuator** (``params=rig.json``,
``actuator=rig.json``: the fitted delay and lag too). An episode counts when it swung up and
held to the end (rip-gym's success: within 0.2 rad of upright from some time on, for at least
0.5 s). Printed: the identified actuator, the held count per profile and controller, and the
machine; written: ``way_back.json`` and each profile's ``rig.json``.
"""

from __future__ import annotations

import argparse
import json
import pathlib
from collections.abc import Sequence
from typing import Any

import numpy as np
from tqdm import tqdm

from experiments.identify_rig import rip_gym
from experiments.machine import machine_summary
from rip_gym.evaluation.evaluate import swing_up_time
from rip_gym.files import atomic_open
from rip_gym.model.actuator import get_actuator
from rip_gym.policies.base import warm_up
from rip_gym.policies.registry import make_policy
from rip_gym.rig.emulator import start_emulator
from rip_gym.rig.env import RigEnv
from rip_gym.rig.reality import PROFILES

DT = 0.005
#: What each controller is told, by its row's name.
TOLD = {"nominal": (), "identified": ("params",), "identified + actuator": ("params", "actuator")}


def identify(url: str, folder: pathlib.Path, seconds: float) -> pathlib.Path:
    """Excite the rig at `url` for `seconds` and identify it; the params file written."""
    rip_gym("run", "excite", "--device", url, "--seconds", str(seconds), "--out", str(folder / "excite"))
    params = folder / "rig.json"
    rip_gym("identify", str(folder / "excite" / "run.csv"), "--actuator", "--params-out", str(params),
            "--json", str(folder / "identify.json"))  # fmt: skip
    return params


def held(env: RigEnv, policy: Any, steps: int) -> bool:
    """One episode of `policy` on the rig: whether it swung up and held to the end."""
    obs, _ = env.reset()
    angles = []
    for k in range(steps):
        action, _ = policy.predict(obs, episode_start=np.array([k == 0]))
        obs, _, terminated, _, info = env.step(action)
        angles.append(info["measured"][:2])
        if terminated:
            return False
    states = np.column_stack([np.array(angles), np.zeros((steps, 2))])
    return swing_up_time(DT * np.arange(1, steps + 1), states) is not None


def profile_rows(reality: str, args: argparse.Namespace, bar: tqdm) -> dict[str, Any]:
    """The way back on one profile: its identified actuator and each controller's held count."""
    folder = args.out / reality
    folder.mkdir(parents=True, exist_ok=True)
    with start_emulator(reality=reality, seed=0) as rig:
        params = identify(rig.url, folder, args.excite)
        env = RigEnv(rig.url, still_time=0.3, still_timeout=60.0)
        try:
            rows = {}
            for name, told in TOLD.items():
                policy = make_policy("nmpc", env, **{key: str(params) for key in told})
                warm_up(policy, env.obs_mode)
                rows[name] = 0
                for _ in range(args.runs):
                    rows[name] += held(env, policy, round(args.seconds / DT))
                    bar.update()
        finally:
            env.close()
    return {"actuator": get_actuator(params), "held": rows}


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """Run the experiment; returns its results (the JSON's content)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--profiles", default=",".join(PROFILES), help="reality profiles")
    parser.add_argument("--runs", type=int, default=20, help="episodes per controller and profile")
    parser.add_argument("--seconds", type=float, default=10.0, help="each episode's length")
    parser.add_argument("--excite", type=float, default=20.0, help="seconds of excitation")
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("results/way_back"))
    args = parser.parse_args(argv)
    profiles = args.profiles.split(",")
    unknown = [p for p in profiles if p not in PROFILES]
    if unknown:
        parser.error(f"unknown profiles {unknown}; allowed: {', '.join(PROFILES)}")
    results = {}
    with tqdm(total=len(profiles) * len(TOLD) * args.runs, desc="episodes") as bar:
        for reality in profiles:
            results[reality] = profile_rows(reality, args, bar)
    print(machine_summary())
    print(f"NMPC + balancer, {args.runs} episodes of {args.seconds:g} s a cell, after {args.excite:g} s of excitation")
    print("| profile | identified delay (ms) | lag (ms) | " + " | ".join(TOLD) + " |")
    print("|---|---:|---:|" + "---:|" * len(TOLD))
    for reality, r in results.items():
        a = r["actuator"]
        cells = " | ".join(f"{r['held'][n]}/{args.runs}" for n in TOLD)
        print(f"| {reality} | {a['action_delay'] * 1e3:.2f} | {a['torque_lag'] * 1e3:.2f} | {cells} |")
    out = {"machine": machine_summary(), "runs": args.runs, "seconds": args.seconds, "excite": args.excite,
           "results": results}  # fmt: skip
    with atomic_open(args.out / "way_back.json") as fh:
        fh.write(json.dumps(out, indent=1).encode())
    return out


if __name__ == "__main__":
    main()
