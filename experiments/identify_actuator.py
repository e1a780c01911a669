"""The actuator identified: delays and lags recovered from recordings, and the emulated rig's path delay.

Run: ``python -m experiments.identify_actuator [--seconds 20] [--rig-seconds 20] [--latency-ms 8]
[--rig-arg dt=0.015]``.

Simulated: for each delay of `DELAYS` and lag of `LAGS`, hidden rig ``seed``
(:func:`experiments.identify.hidden_rig`, the rig differing from the fit's reference) is
excited for ``--seconds`` in the env with those ``action_delay`` and ``torque_lag``; the
recording is the commands and the encoder angles, as a rig's log holds them, and
``identify(actuator=True)`` fits them. Printed: each pair's fitted delay and lag with their
errors, and the worst against the goals (a delay within 0.5 ms, a lag within 10 %).

On the emulated rig: ``rip-gym run excite`` for ``--rig-seconds`` on an emulator with a link
latency of ``--latency-ms`` and the emulator's log on, then ``rip-gym identify --actuator``
on its ``run.csv``. The path's measured delay is read from the two logs: each row's command
takes effect at the emulator's first tick that applies it; its delay is that tick's time
less the time of the sample it was computed on (the row's ``device_us``, the device's
clock, as the emulator log's ``t``). The fit's delay is compared with their mean. A reading
waits for the device's answer, which the latency delays: at the default 5 ms period and 8 ms
of latency the loop cannot keep its period (samples 9-10 ms apart on the device's clock, a
log whose ``t`` says 5 ms), so the figures of docs/identification.md are at ``--rig-arg
dt=0.015``; the number of samples off the period's grid is printed.
"""

from __future__ import annotations

import argparse
import json
import pathlib
from collections.abc import Sequence

import gymnasium as gym
import numpy as np

import rip_gym
from experiments.identify import hidden_rig
from experiments.identify_rig import rip_gym as run_rip_gym
from experiments.machine import machine_summary
from rip_gym.identification import identify, read_csv, record
from rip_gym.policies.excite import ExcitationPolicy
from rip_gym.rig.emulator import read_log, start_emulator

DELAYS = (0.0, 0.005, 0.0071, 0.0123, 0.015, 0.02)
LAGS = (0.0, 0.01, 0.02, 0.03)
#: The goals of issue 28: a delay within 0.5 ms, a lag within 10 % (0 within the delay's 0.5 ms).
DELAY_GOAL, LAG_GOAL = 5e-4, 0.1


def simulated(delay: float, lag: float, seconds: float, seed: int) -> dict[str, float]:
    """The fitted actuator of a recording with `delay` and `lag` on hidden rig `seed`."""
    truth = hidden_rig(np.random.default_rng(seed))
    env = gym.make(rip_gym.ENV_ID, params=truth.as_dict(), action_delay=delay, torque_lag=lag,
                   max_episode_steps=round(seconds / 0.005))  # fmt: skip
    runs = record(ExcitationPolicy(env, seed=seed), env, 1, seed=seed)
    fit = identify(runs, 0.0, actuator=True).actuator
    return {"delay": fit.delay, "lag": fit.lag, "delay_std": fit.delay_std, "lag_std": fit.lag_std,
            "correlation": fit.correlation}  # fmt: skip


def sample_times(run_csv: pathlib.Path) -> np.ndarray:
    """The device's time (s) of each row's sample (its ``device_us``)."""
    lines = [line for line in run_csv.read_text().splitlines() if line and not line.startswith("#")]
    column = lines[0].split(",").index("device_us")
    return np.array([float(line.split(",")[column]) for line in lines[1:]]) * 1e-6


def path_delays(run_csv: pathlib.Path, log: pathlib.Path) -> np.ndarray:
    """Each row's delay (s) from its sample to the emulator's first tick applying its command."""
    run, ticks, sample_t = read_csv(run_csv), read_log(log), sample_times(run_csv)
    delays = []
    for k in range(1, len(run)):
        if np.float32(run.u[k]) == np.float32(run.u[k - 1]):
            continue  # a repeated command has no moment of its own
        after = np.flatnonzero((ticks["t"] >= sample_t[k]) & (np.float32(ticks["torque"]) == np.float32(run.u[k])))
        if after.size:
            delays.append(ticks["t"][after[0]] - sample_t[k])
    return np.array(delays)


def on_rig(seconds: float, latency: float, folder: pathlib.Path, rig_args: Sequence[str] = ()) -> dict[str, float]:
    """The emulated rig with a link `latency` (s): the path's measured delay and the fitted actuator
    (`rig_args`: more ``--rig-arg`` of ``rip-gym run``)."""
    log = folder / "emulator.csv"
    with start_emulator(latency=latency, log=str(log)) as rig:
        run_rip_gym("run", "excite", "--device", rig.url, "--seconds", str(seconds), "--out", str(folder),
                    "--rig-arg", "still_time=0.1", *(a for arg in rig_args for a in ("--rig-arg", arg)))  # fmt: skip
    run_rip_gym("identify", str(folder / "run.csv"), "--actuator", "--json", str(folder / "identify.json"))
    found = json.loads((folder / "identify.json").read_text())
    measured = path_delays(folder / "run.csv", log)
    # A sample more than a tick off the period's grid: the host missed its deadline.
    steps = np.diff(sample_times(folder / "run.csv"))
    off_grid = int(np.sum(np.abs(steps - np.median(steps)) > 1.5e-3))
    return {"measured": float(np.mean(measured)), "median": float(np.median(measured)), "off_grid": off_grid,
            "fit": min(found["fit"]["theta1"] or 0.0, found["fit"]["theta2"] or 0.0), "measured_p5": float(np.percentile(measured, 5)),
            "measured_p95": float(np.percentile(measured, 95)), "rows": len(measured), **found["actuator"],
            "delay_std": found["actuator_std"]["action_delay"], "lag_std": found["actuator_std"]["torque_lag"]}  # fmt: skip


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0, help="excitation per simulated recording (default 20; 0: none)")
    parser.add_argument("--seed", type=int, default=0, help="hidden rig (default 0)")
    parser.add_argument("--rig-seconds", type=float, default=20.0, help="excitation on the emulated rig (default 20; 0: none)")
    parser.add_argument("--latency-ms", type=float, default=8.0, help="the emulated link's latency (default 8)")
    parser.add_argument("--rig-arg", action="append", default=[], metavar="KEY=VALUE",
                        help="a keyword of the rig's env for rip-gym run (dt=0.015: a period the round trip fits in)")
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("results/identify_actuator"),
                        help="folder of the rig's run, the emulator's log and the fit (default results/identify_actuator)")
    args = parser.parse_args(argv)
    print(machine_summary())
    worst_delay = worst_lag = 0.0
    for delay in DELAYS if args.seconds > 0 else ():
        for lag in LAGS:
            f = simulated(delay, lag, args.seconds, args.seed)
            e_delay, e_lag = f["delay"] - delay, f["lag"] - lag
            worst_delay = max(worst_delay, abs(e_delay))
            worst_lag = max(worst_lag, abs(e_lag) / lag if lag else 0.0)
            print(f"delay {1e3 * delay:5.2f} ms, lag {1e3 * lag:4.1f} ms: fitted {1e3 * f['delay']:6.3f} ± "
                  f"{1e3 * f['delay_std']:.2g} ms ({1e3 * e_delay:+.3f}), {1e3 * f['lag']:6.3f} ± {1e3 * f['lag_std']:.2g} ms "
                  f"({1e3 * e_lag:+.3f}), correlation {f['correlation']:+.3f}", flush=True)  # fmt: skip
    if args.seconds > 0:
        print(f"worst delay error {1e3 * worst_delay:.3f} ms (goal {1e3 * DELAY_GOAL:g} ms); worst lag error "
              f"{100 * worst_lag:.1f} % (goal {100 * LAG_GOAL:g} %)")  # fmt: skip
    if args.rig_seconds > 0:
        args.out.mkdir(parents=True, exist_ok=True)
        r = on_rig(args.rig_seconds, args.latency_ms * 1e-3, args.out, args.rig_arg)
        error = r["action_delay"] - r["measured"]
        print(f"emulated rig, latency {args.latency_ms:g} ms: the path's measured delay {1e3 * r['measured']:.3f} ms "
              f"(p5-p95 {1e3 * r['measured_p5']:.2f}-{1e3 * r['measured_p95']:.2f} ms over {r['rows']} commands); "
              f"fitted action_delay {1e3 * r['action_delay']:.3f} ± {1e3 * r['delay_std']:.2g} ms ({1e3 * error:+.3f} ms, "
              f"goal ±1 ms), torque_lag {1e3 * r['torque_lag']:.3f} ± {1e3 * r['lag_std']:.2g} ms; median measured "
              f"{1e3 * r['median']:.3f} ms; samples off the period's grid {r['off_grid']} of {r['rows']}; "
              f"held-out fit {r['fit']:.1f} %")  # fmt: skip


if __name__ == "__main__":
    main()
