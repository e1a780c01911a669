"""Speed of the paper's NMPC: one Newton step per sample, against CasADi + IPOPT.

Run: ``python -m experiments.benchmark_nmpc [--merit plain|weighted]`` (the NMPC's
step-size merit, :data:`nmpc.policy.MERITS`; default the paper's ``plain``). Prints

* median and p99 µs of one NMPC step (``NMPCPolicy.act``: the Python call, the
  compiled rollout with Jacobians, terminal sensitivity, 5×5 solve, Armijo trials and
  the shift) at M = 80, 160, 320, timed inside a closed-loop episode (ideal sensing,
  so the solves are the real mix of swing-up and balancing);
* the wall time of a 1000-step (5 s) closed-loop episode, env included, with ideal and
  with the default sensing;
* if ``casadi`` is importable, the median and p99 ms of a CasADi + IPOPT NMPC on the
  same model (Euler map, no Coulomb friction, same parameters, same horizon M = 80)
  that minimizes the same merit ``‖e‖² + z`` to convergence each sample, warm-started
  with the shifted previous solution, and the ratio of the medians.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Sequence

import gymnasium as gym
import numpy as np

import rip_gym
from experiments.machine import machine_summary
from nmpc import NMPCPolicy
from nmpc.policy import MERITS
from rip_gym.model.angles import wrap
from rip_gym.model.dynamics import UPRIGHT, momenta

IDEAL = dict(encoder_counts=None, velocity_estimator="exact", obs_mode="angles")
DT = 0.005


def step_times_us(steps: int, episode_steps: int = 1000, seed: int = 0, merit: str = "plain") -> np.ndarray:
    """µs of each ``act`` in a closed-loop episode with horizon M = steps (after a warm-up)."""
    env = gym.make(rip_gym.ENV_ID, max_episode_steps=episode_steps, **IDEAL)
    pol = NMPCPolicy(env, horizon=steps * DT, merit=merit)
    obs, _ = env.reset(seed=seed)
    for _ in range(20):  # load the compiled code and warm the caches
        pol.act(obs.astype(np.float64))
    pol.reset()
    obs, _ = env.reset(seed=seed)
    times = np.empty(episode_steps)
    for i in range(episode_steps):
        state = obs.astype(np.float64)
        t0 = time.perf_counter_ns()
        torque = pol.act(state)
        times[i] = time.perf_counter_ns() - t0
        obs, _, terminated, truncated, _ = env.step(np.array([torque / 0.45], dtype=np.float32))
        if terminated or truncated:  # e.g. the runaway guard: time the steps of a new episode
            obs, _ = env.reset()
            pol.reset()
    return times / 1e3


def episode_seconds(
    env_kwargs: dict, seed: int = 0, steps: int = 1000, merit: str = "plain"
) -> tuple[float, float | None, int]:
    """Wall time of a closed-loop episode (env + predict + NMPC), the swing-up time (s) and the
    steps taken (fewer than `steps` if the episode terminated)."""
    env = gym.make(rip_gym.ENV_ID, max_episode_steps=steps, **env_kwargs)
    pol = NMPCPolicy(env, merit=merit)
    obs, _ = env.reset(seed=seed)
    pol.predict(obs)  # warm-up
    pol.reset()
    obs, _ = env.reset(seed=seed)
    t_up = None
    t0 = time.perf_counter()
    taken = 0
    for taken in range(1, steps + 1):
        action, _ = pol.predict(obs)
        obs, _, terminated, _, info = env.step(action)
        if t_up is None and abs(wrap(info["state"][1] - np.pi / 2)) < 0.2:
            t_up = taken * DT
        if terminated:
            break
    return time.perf_counter() - t0, t_up, taken


def casadi_solver(k: np.ndarray, steps: int, gamma: float = 0.45, u_max: float = 0.1):
    """IPOPT on the merit ‖e‖² + z of the same Euler model, single shooting over u (M,)."""
    import casadi as ca

    x, u = ca.SX.sym("x", 4), ca.SX.sym("u")
    s, c = ca.sin(x[1]), ca.cos(x[1])
    m11 = k[0] + k[1] * c**2 + k[2] * s**2 + 2 * k[3] * s * c
    m12, m22 = k[4] * s + k[5] * c, k[6]
    dm11 = 2 * (k[2] - k[1]) * s * c + 2 * k[3] * (c**2 - s**2)
    dm12 = k[4] * c - k[5] * s
    det = m11 * m22 - m12**2
    w1, w2 = (m22 * x[2] - m12 * x[3]) / det, (m11 * x[3] - m12 * x[2]) / det
    f = ca.vertcat(w1, w2, u - k[8] * w1, 0.5 * dm11 * w1**2 + dm12 * w1 * w2 - k[7] * c - k[10] * w2)
    step = ca.Function("F", [x, u], [x + DT * f])
    U, x0 = ca.SX.sym("U", steps), ca.SX.sym("x0", 4)
    xM = step.fold(steps)(x0, U.T)
    xd = momenta(UPRIGHT, k)
    e = xM - xd
    e = ca.vertcat(ca.atan2(ca.sin(e[0]), ca.cos(e[0])), ca.atan2(ca.sin(e[1]), ca.cos(e[1])), e[2], e[3])
    z = gamma * ca.sumsqr(ca.fmax(ca.fabs(U) - u_max, 0))
    opts = {"ipopt.print_level": 0, "print_time": 0, "ipopt.sb": "yes", "ipopt.max_iter": 100}
    return ca.nlpsol("nmpc", "ipopt", {"x": U, "p": x0, "f": ca.sumsqr(e) + z}, opts)


def casadi_times_ms(steps: int = 80, episode_steps: int = 200, seed: int = 0) -> tuple[np.ndarray, float | None]:
    """ms per CasADi + IPOPT solve in a closed loop of `episode_steps`, and the swing-up time."""
    env = gym.make(rip_gym.ENV_ID, max_episode_steps=episode_steps, **IDEAL)
    k = rip_gym.get_params("default").packed()
    solver = casadi_solver(k, steps)
    obs, _ = env.reset(seed=seed)
    u = np.zeros(steps)
    times, t_up = np.empty(episode_steps), None
    for i in range(episode_steps):
        x0 = momenta(obs.astype(np.float64), k)
        t0 = time.perf_counter_ns()
        u = np.asarray(solver(x0=u, p=x0)["x"]).reshape(-1)
        times[i] = time.perf_counter_ns() - t0
        obs, _, _, _, info = env.step(np.array([np.clip(u[0], -0.45, 0.45) / 0.45], dtype=np.float32))
        u = np.r_[u[1:], 0.0]  # shift, append u_d = 0
        if t_up is None and abs(wrap(info["state"][1] - np.pi / 2)) < 0.2:
            t_up = (i + 1) * DT
    return times / 1e6, t_up


def main(argv: Sequence[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--merit", choices=MERITS, default="plain", help="the NMPC's step-size merit (default plain)")
    merit = p.parse_args(argv).merit
    print(f"machine: {machine_summary()}")
    print(f"one NMPC step (NMPCPolicy.act, merit {merit}), µs, in a 1000-step closed loop, ideal sensing:")
    medians = {}
    for steps in (80, 160, 320):
        t = step_times_us(steps, merit=merit)
        medians[steps] = float(np.median(t))
        print(f"  M = {steps:3d}: median {np.median(t):7.1f}   p99 {np.percentile(t, 99):7.1f}   max {t.max():8.1f}")
    for name, kwargs in (("ideal sensing", IDEAL), ("default env (1024 counts, washout)", {})):
        seconds, t_up, taken = episode_seconds(kwargs, merit=merit)
        print(f"closed-loop episode of {taken} steps (1000 unless it terminated), {name}: {seconds:.3f} s "
              f"(pendulum within 0.2 rad of upright at {t_up} s)")  # fmt: skip
    try:
        import casadi
    except ImportError:
        print("CasADi + IPOPT comparison skipped: casadi is not installed (pip install casadi)")
        return
    t, t_up = casadi_times_ms()
    print(
        f"CasADi {casadi.__version__} + IPOPT, same model and merit, M = 80, 200-step closed loop "
        f"(ideal sensing; swing-up at {t_up} s): median {np.median(t):.2f} ms, p99 {np.percentile(t, 99):.2f} ms"
    )
    print(f"  ratio of medians CasADi/IPOPT : one Newton step = {np.median(t) * 1e3 / medians[80]:.0f}")


if __name__ == "__main__":
    main()
