"""The arm's travel: how far each controller takes the arm, on the simulated env with the rig's settings and on the emulated rig.

Run: ``python -m experiments.arm_travel [--backends sim,rig] [--seeds 20] [--duration 5]
[--policies excite,nmpc,...] [--out results/arm_travel]``. A policy is a spec
(``energy:arm_travel=1.5``, :func:`rip_gym.policies.registry.parse_policy_spec`).

Each run starts hanging at rest, as ``RotaryInvertedPendulumRig-v1`` starts after its
reset, and runs the policy for ``--duration`` s at 5 ms with the arm free (no
``arm_limit``), recording |θ1|:

- **sim**: the simulated env with the rig's settings (``RigEnv``'s defaults: 5 ms, 1024
  counts, washout velocities, the trig observation) and the emulator's integration (RK4
  over its 1 ms tick: ``substeps=5``); seed s draws the path's delay, ``action_delay`` ~
  U(1, 2) ms: a command takes effect at the first or second tick after it is sent (the
  rigs page's "Why the delay is not the round trip").
- **rig**: the emulated rig (:func:`rip_gym.rig.emulator.start_emulator`, seed s, a link
  jitter of U(0, 0.1 ms)) in wall-clock time; θ1 is the encoders' (``info["measured"]``).

Every run is cached in ``OUT/runs/`` (resumable; delete the folder after changing a
controller); ``arm_travel.csv`` has, per policy and backend, the median and the largest
of the runs' max |θ1| and the swing-ups; ``arm_travel.png`` θ1 (degrees) against time.
"""

from __future__ import annotations

import math
import pathlib
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np

import rip_gym
from experiments.common import Job, figure, markdown_table, parser, run_jobs, save_figure, write_csv
from experiments.machine import machine_summary
from rip_gym.evaluation.evaluate import swing_up_time
from rip_gym.policies.base import warm_up
from rip_gym.policies.registry import make_policy, parse_policy_specs

DT = 0.005
#: The emulator's tick (s): its plant's RK4 step, the path's delay's unit.
TICK = 0.001
HANGING = (0.0, -math.pi / 2, 0.0, 0.0)
#: The controllers the rigs page's first run has a user try, and the excitation before them.
POLICIES = ("excite", "nmpc", "nmpc-robust", "energy", "sac", "ppo")
BACKENDS = ("sim", "rig")
#: The emulated link's jitter (s), as ``experiments.benchmark_rig``'s.
JITTER = 1e-4
COLUMNS = ("policy", "backend", "runs", "median_max_abs_theta1", "max_abs_theta1", "swung_up", "median_t_up")


def episode(env: gym.Env, spec: Any, steps: int, reset: dict[str, Any]) -> dict[str, Any]:
    """`spec`'s policy on `env` for `steps` steps: θ1 at each sample, its largest |θ1|, the swing-up."""
    policy = make_policy(spec.name, env, **spec.kwargs)
    warm_up(policy, env.unwrapped.obs_mode)
    obs, info = env.reset(**reset)
    states, stop = [_state(info)], None
    for k in range(steps):
        action, _ = policy.predict(obs, episode_start=np.array([k == 0]))
        obs, _, terminated, _, info = env.step(action)
        states.append(_state(info))
        if terminated:
            stop = info.get("stop", "terminated")
            break
    s = np.array(states)
    t_up = swing_up_time(np.arange(len(s)) * DT, s)
    return {"theta1": s[:, 0].round(5).tolist(), "max_abs_theta1": float(np.max(np.abs(s[:, 0]))),
            "t_up": t_up, "stop": stop}  # fmt: skip


def _state(info: dict[str, Any]) -> np.ndarray:
    """The rig's measured state, or the simulated env's true one (θ1 unwrapped in both); after
    the rig's reset, hanging at rest, where it zeroes the encoders and the estimates start."""
    return np.asarray(info.get("measured", info.get("state", HANGING)), dtype=float)


def simulated(spec: Any, seed: int, seconds: float) -> dict[str, Any]:
    """A run on the simulated env with the rig's settings; seed `seed` draws the path's delay."""
    delay = float(np.random.default_rng(seed).uniform(TICK, 2 * TICK))
    env = gym.make(rip_gym.ENV_ID, substeps=round(DT / TICK), action_delay=delay)
    try:
        return {**episode(env, spec, math.ceil(seconds / DT - 1e-9), {"seed": seed, "options": {"state": HANGING}}),
                "action_delay": delay}  # fmt: skip
    finally:
        env.close()


def emulated(spec: Any, seed: int, seconds: float) -> dict[str, Any]:
    """A run on the emulated rig of seed `seed`, in wall-clock time."""
    from rip_gym.rig.emulator import start_emulator

    with start_emulator(seed=seed, jitter=JITTER) as rig:
        env = gym.make(rip_gym.RIG_ENV_ID, device=rig.url, still_time=0.1)
        try:
            return episode(env, spec, math.ceil(seconds / DT - 1e-9), {})
        finally:
            env.close()


RUNNERS = {"sim": simulated, "rig": emulated}


def jobs(specs: Sequence[Any], backends: Sequence[str], seeds: int, seconds: float, out: pathlib.Path) -> list[Job]:
    """One cached job a policy, backend and seed."""
    return [
        Job(
            out / "runs" / f"{backend}-{spec.text.replace(':', '_').replace('/', '_')}-{seed}.json",
            {"policy": spec.text, "backend": backend, "seed": seed, "seconds": seconds},
            lambda bar, spec=spec, backend=backend, seed=seed: RUNNERS[backend](spec, seed, seconds),
            1,
        )
        for spec in specs
        for backend in backends
        for seed in range(seeds)
    ]


def summary(spec: Any, backend: str, runs: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """A CSV row: the median and the largest of the runs' max |θ1| (rad), the swing-ups."""
    travel = [run["max_abs_theta1"] for run in runs]
    ups = [run["t_up"] for run in runs if run["t_up"] is not None]
    return {
        "policy": spec.text, "backend": backend, "runs": len(runs),
        "median_max_abs_theta1": float(np.median(travel)), "max_abs_theta1": float(np.max(travel)),
        "swung_up": len(ups), "median_t_up": float(np.median(ups)) if ups else None,
    }  # fmt: skip


def plot(specs: Sequence[Any], results: dict[tuple[str, str], list[dict]], path: pathlib.Path) -> pathlib.Path:
    """θ1 (degrees) against time, a panel a policy, every run of each backend."""
    cols = min(3, len(specs))
    rows = math.ceil(len(specs) / cols)
    fig, axes = figure(rows, cols, (4.2 * cols, 3.0 * rows))
    styles = {"sim": {"color": "tab:blue", "lw": 0.8, "alpha": 0.6}, "rig": {"color": "tab:red", "lw": 1.0, "alpha": 0.8}}
    for ax, spec in zip(axes.flat, specs):
        for (text, backend), runs in results.items():
            if text != spec.text:
                continue
            for j, run in enumerate(runs):
                theta1 = np.degrees(run["theta1"])
                label = f"{backend} ({len(runs)} seeds)" if j == 0 else None
                ax.plot(np.arange(len(theta1)) * DT, theta1, label=label, **styles[backend])
        ax.set(title=spec.text, xlabel="t (s)", ylabel="θ1 (deg)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize="small")
    for ax in list(axes.flat)[len(specs):]:
        ax.set_visible(False)
    return save_figure(fig, path)


def main(argv: Sequence[str] | None = None) -> list[dict[str, Any]]:
    p = parser(__doc__, pathlib.Path("results/arm_travel"), seeds=20, duration=5.0)
    p.add_argument("--policies", default=",".join(POLICIES), help=f"comma list of policy specs (default {','.join(POLICIES)})")
    p.add_argument("--backends", default=",".join(BACKENDS), help="sim, rig or both (default sim,rig)")
    args = p.parse_args(argv)
    backends = [b.strip() for b in args.backends.split(",")]
    unknown = sorted(set(backends) - set(BACKENDS))
    if unknown:
        p.error(f"unknown backend(s) {unknown}; allowed: {', '.join(BACKENDS)}")
    if args.seeds < 1 or not args.duration > 0:
        p.error(f"--seeds must be >= 1 and --duration > 0 s, got {args.seeds} and {args.duration}")
    specs = parse_policy_specs([s for s in args.policies.split(",") if s.strip()])
    print(machine_summary())
    done = run_jobs(jobs(specs, backends, args.seeds, args.duration, args.out), "arm travel", "run")
    results: dict[tuple[str, str], list[dict]] = {}
    for job, run in zip(jobs(specs, backends, args.seeds, args.duration, args.out), done):
        results.setdefault((job.config["policy"], job.config["backend"]), []).append(run)
    rows = [summary(spec, backend, results[spec.text, backend]) for spec in specs for backend in backends]
    print(f"csv: {write_csv(rows, COLUMNS, args.out / 'arm_travel.csv')}")
    print(f"plot: {plot(specs, results, args.out / 'arm_travel.png')}")
    print(markdown_table(COLUMNS, [[f"{v:.2f}" if isinstance(v, float) else v for v in row.values()] for row in rows]))
    return rows


if __name__ == "__main__":
    main()
