"""Sim to real on every reality profile: from an emulated rig's recording to NMPC + balancer and SAC that hold it, and SAC fine-tuned on the rig where it does not.

Run: ``python -m experiments.sim_to_real [--profiles usb-serial,cable,dc-motor] [--runs 20]
[--seconds 10] [--excite 20] [--train-steps 200000] [--fine-tune-minutes 10] [--out results/sim_to_real]``.

Per profile, an emulated rig of it (``rip-gym rig emulate --reality NAME``; the host is told
nothing of it), and in ``OUT/PROFILE`` the commands a user runs:

1. ``rip-gym run excite --device URL --seconds 20`` and ``rip-gym identify excite/run.csv
   --actuator --params-out rig.json``: the model and the actuator of the recording;
2. ``rip-gym train sac --randomize-from rig.json --steps N --env ... --out sac``, in
   simulation: SAC on the identified model, each parameter, the delay and the lag drawn per
   episode within 3 standard errors, with sac-robust's history, pushes and noise (`robust_env`);
   its ``best_model.zip`` is the one the rig sees;
3. on the rig, ``--runs`` episodes of ``--seconds`` from the rest that ``RigEnv.reset``'s
   rest law brings it to: NMPC + balancer **nominal** (the default model, as shipped), told the
   **identified** model, told the **identified model + actuator**, and **SAC zero-shot**;
4. where SAC zero-shot held fewer than 18 of 20 (90 %): ``rip-gym train sac --device URL
   --init sac/best_model.zip --minutes M --episode-seconds S --out sac-rig``, and its
   episodes: **SAC fine-tuned**.

An episode counts when it swung up and held to the end (rip-gym's success: within 0.2 rad of
upright from some time on, for at least 0.5 s). A stage whose output is in ``OUT/PROFILE``
is kept (``held.json`` keeps each finished cell with its runs and seconds), so a run stopped
goes on where it was. Printed: the table and the machine; written: ``sim_to_real.json`` and
the figure ``sim_to_real.png`` (the held share of each cell).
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
from rip_gym.evaluation.compare import new_figure, save_figure
from rip_gym.evaluation.evaluate import swing_up_time
from rip_gym.files import atomic_open
from rip_gym.model.actuator import get_actuator
from rip_gym.policies.base import warm_up
from rip_gym.policies.registry import make_policy
from rip_gym.policies.trained import MODELS_DIR
from rip_gym.rig.emulator import start_emulator
from rip_gym.rig.env import RigEnv
from rip_gym.rig.reality import PROFILES

DT = 0.005
#: NMPC + balancer's columns: what it is told, from the profile's rig.json.
TOLD = {"nominal": (), "identified": ("params",), "identified + actuator": ("params", "actuator")}
COLUMNS = (*TOLD, "SAC zero-shot", "SAC fine-tuned")
#: The held share below which SAC is fine-tuned on the rig (the goal's 18 of 20).
FINE_TUNE_BELOW = 0.9


def identify(url: str, folder: pathlib.Path, seconds: float) -> pathlib.Path:
    """Excite the rig at `url` for `seconds` and identify it, unless done; the params file."""
    params = folder / "rig.json"
    if not params.exists():
        rip_gym("run", "excite", "--device", url, "--seconds", str(seconds), "--out", str(folder / "excite"))
        rip_gym("identify", str(folder / "excite" / "run.csv"), "--actuator", "--params-out", str(params),
                "--json", str(folder / "identify.json"))  # fmt: skip
    return params


def robust_env() -> list[str]:
    """SAC's training env beside the identification's ranges, as ``--env`` items: the shipped
    ``sac-robust``'s (its ``config.json``, ``rip_gym/policies/models/sac-robust.json``) less its
    ``randomize``, whose place the identification's ranges take. An observation history of the
    last commands and observations, pushes on the arm, velocity and torque noise, so that what
    the identification could not see (a spring, a jitter) is a disturbance it has met."""
    env = json.loads((MODELS_DIR / "sac-robust.json").read_text())["env"]
    items = []
    for key, value in env.items():
        if key != "randomize":
            items += [f"{key}.{k}={json.dumps(v)}" for k, v in value.items()] if isinstance(value, dict) else [
                f"{key}={json.dumps(value)}"]  # fmt: skip
    return items


def train_sac(folder: pathlib.Path, params: pathlib.Path, steps: int) -> pathlib.Path:
    """SAC trained in simulation around the identification, unless done; its best evaluation's
    model (SAC's success comes and goes as it learns)."""
    run = folder / "sac"
    if not (run / "model.zip").exists():
        resume = ["--resume"] if (run / "checkpoint").exists() else []
        rip_gym("train", "sac", "--randomize-from", str(params), "--steps", str(steps), "--out", str(run),
                *(a for item in robust_env() for a in ("--env", item)), "--no-progress", *resume)  # fmt: skip
    return run / "best_model.zip"


def fine_tune(url: str, folder: pathlib.Path, init: pathlib.Path, minutes: float, seconds: float) -> pathlib.Path:
    """SAC fine-tuned on the rig from `init` for `minutes` of rig time in episodes of `seconds`,
    the scored length, unless done; its model."""
    model = folder / "sac-rig" / "model.zip"
    if not model.exists():
        resume = ["--resume"] if (folder / "sac-rig" / "checkpoint").exists() else ["--init", str(init)]
        rip_gym("train", "sac", "--device", url, "--minutes", str(minutes), "--episode-seconds", str(seconds),
                "--out", str(folder / "sac-rig"), "--no-progress", *resume)  # fmt: skip
    return model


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


class Cells:
    """The finished cells of a profile (``held.json``): a cell is kept for the runs and seconds it had."""

    def __init__(self, folder: pathlib.Path, args: argparse.Namespace) -> None:
        self.path, self.key = folder / "held.json", {"runs": args.runs, "seconds": args.seconds}
        saved = json.loads(self.path.read_text()) if self.path.exists() else {}
        self.held = saved.get("held", {}) if {k: saved.get(k) for k in self.key} == self.key else {}

    def run(self, column: str, url: str, policy_of: Any, args: argparse.Namespace, bar: tqdm) -> int:
        """The held count of `column`, measured unless kept: `policy_of(env)` is its policy."""
        if column not in self.held:
            env = RigEnv(url, still_time=0.3, still_timeout=60.0)
            try:
                policy = policy_of(env)
                warm_up(policy, env.obs_mode)
                self.held[column] = 0
                for _ in range(args.runs):
                    self.held[column] += held(env, policy, round(args.seconds / DT))
                    bar.update()
            finally:
                env.close()
            with atomic_open(self.path) as fh:
                fh.write(json.dumps({**self.key, "held": self.held}, indent=1).encode())
        else:
            bar.update(args.runs)
        return self.held[column]


def profile_rows(reality: str, args: argparse.Namespace, bar: tqdm) -> dict[str, Any]:
    """Every stage on one profile: its identified actuator and each column's held count (None: not run)."""
    folder = args.out / reality
    folder.mkdir(parents=True, exist_ok=True)
    cells = Cells(folder, args)
    with start_emulator(reality=reality, seed=0) as rig:
        params = identify(rig.url, folder, args.excite)
        sac = train_sac(folder, params, args.train_steps)
        for name, told in TOLD.items():
            cells.run(name, rig.url, lambda env, told=told: make_policy("nmpc", env, **{k: str(params) for k in told}),
                      args, bar)  # fmt: skip
        zero_shot = cells.run("SAC zero-shot", rig.url, lambda env: make_policy("sac", env, path=str(sac)), args, bar)
        tuned = None
        if zero_shot < FINE_TUNE_BELOW * args.runs:
            model = fine_tune(rig.url, folder, sac, args.fine_tune_minutes, args.seconds)
            tuned = cells.run("SAC fine-tuned", rig.url, lambda env: make_policy("sac", env, path=str(model)), args,
                              bar)  # fmt: skip
        else:
            bar.update(args.runs)
    state = folder / "sac-rig" / "checkpoint" / "state.json"
    rig_time = json.loads(state.read_text())["rig_time_s"] if tuned is not None else None
    return {"actuator": get_actuator(params), "held": {**cells.held, "SAC fine-tuned": tuned},
            "fine_tune_rig_s": rig_time}  # fmt: skip


def plot(results: dict[str, Any], runs: int, path: pathlib.Path) -> pathlib.Path:
    """The held share of each profile's cells, grouped by profile."""
    fig, ax = new_figure((12.8, 4.8))
    width = 0.8 / len(COLUMNS)
    for j, column in enumerate(COLUMNS):
        shares = [np.nan if r["held"][column] is None else r["held"][column] / runs for r in results.values()]
        at = np.arange(len(results)) + (j - (len(COLUMNS) - 1) / 2) * width
        ax.bar(at, shares, width, label=column)
        for x, r in zip(at, results.values()):  # the count on each bar: a cell of 0 has no bar to see
            count = r["held"][column]
            ax.text(x, 0.02 if count is None else count / runs + 0.01, "not needed" if count is None else f"{count}",
                    rotation=90 if count is None else 0, ha="center", va="bottom", fontsize="small", color="0.3")  # fmt: skip
    ax.axhline(0.95, color="0.3", linestyle=":", linewidth=1.0, label="19 of 20")
    ax.set_xticks(np.arange(len(results)), list(results))
    ax.set(ylabel=f"held to the end (share of {runs} episodes; the count on each bar)", ylim=(0.0, 1.1),
           title="Sim to real: NMPC + balancer and SAC on emulated rigs that hide what the model lacks")  # fmt: skip
    ax.legend(fontsize="small", loc="upper left", bbox_to_anchor=(1.0, 1.0))
    return save_figure(fig, path)


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """Run the experiment; returns its results (the JSON's content)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--profiles", default=",".join(PROFILES), help="reality profiles")
    parser.add_argument("--runs", type=int, default=20, help="episodes per cell")
    parser.add_argument("--seconds", type=float, default=10.0, help="each episode's length")
    parser.add_argument("--excite", type=float, default=20.0, help="seconds of excitation")
    parser.add_argument("--train-steps", type=int, default=200_000, help="SAC's steps in simulation")
    parser.add_argument("--fine-tune-minutes", type=float, default=10.0, help="rig time of a fine-tune")
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("results/sim_to_real"))
    args = parser.parse_args(argv)
    profiles = args.profiles.split(",")
    unknown = [p for p in profiles if p not in PROFILES]
    if unknown:
        parser.error(f"unknown profiles {unknown}; allowed: {', '.join(PROFILES)}")
    results = {}
    with tqdm(total=len(profiles) * len(COLUMNS) * args.runs, desc="episodes") as bar:
        for reality in profiles:
            results[reality] = profile_rows(reality, args, bar)
    print(machine_summary())
    print(f"{args.runs} episodes of {args.seconds:g} s a cell, after {args.excite:g} s of excitation; SAC "
          f"trained {args.train_steps} steps; fine-tuned for {args.fine_tune_minutes:g} min of rig time where its "
          f"zero-shot held below {FINE_TUNE_BELOW:.0%}")  # fmt: skip
    print("| profile | identified delay (ms) | lag (ms) | " + " | ".join(COLUMNS) + " |")
    print("|---|---:|---:|" + "---:|" * len(COLUMNS))
    for reality, r in results.items():
        a = r["actuator"]
        cells = " | ".join("not needed" if r["held"][n] is None else f"{r['held'][n]}/{args.runs}" for n in COLUMNS)
        print(f"| {reality} | {a['action_delay'] * 1e3:.2f} | {a['torque_lag'] * 1e3:.2f} | {cells} |")
    out = {"machine": machine_summary(), **{k: v for k, v in vars(args).items() if k not in ("out", "profiles")},
           "results": results}  # fmt: skip
    with atomic_open(args.out / "sim_to_real.json") as fh:
        fh.write(json.dumps(out, indent=1).encode())
    print(f"figure: {plot(results, args.runs, args.out / 'sim_to_real.png')}")
    return out


if __name__ == "__main__":
    main()
