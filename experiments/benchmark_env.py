"""Speed of the environment against Gymnasium's classic-control peers, in one run.

Run: ``python -m experiments.benchmark_env``. Prints the median µs of one ``step``
through ``gym.make`` (rip-gym, Pendulum-v1, CartPole-v1, each with a fixed action),
env-steps per second of the native vector envs (rip-gym, CartPoleVectorEnv) at 64 and
1024 sub-envs, the simulator's step of 1024 rigs split on two threads against numba's
OpenMP ``prange`` (as the machine is, and with a busy process added on one core), the
model's NMPC/ILC hot loop (80 steps with Jacobians), one ``rgb_array`` frame (rip-gym,
Pendulum-v1, CartPole-v1), and the time of a fresh ``import rip_gym`` + first step
(compiled code loaded from the cache). The machine line gives the load average.
"""

from __future__ import annotations

import subprocess
import sys
import time

import gymnasium as gym
import numba
import numpy as np
from gymnasium.envs.classic_control.cartpole import CartPoleVectorEnv

import rip_gym
from experiments.machine import machine_summary
from rip_gym.model import discrete
from rip_gym.sim.simulator import Simulator, step_serial_k


def step_median_us(env: gym.Env, action, steps: int = 20000) -> float:
    """Median wall time of one env.step (µs), episodes reset as they end."""
    env.reset(seed=0)
    times = np.empty(steps)
    for i in range(steps):
        t0 = time.perf_counter_ns()
        _, _, term, trunc, _ = env.step(action)
        times[i] = time.perf_counter_ns() - t0
        if term or trunc:
            env.reset()
    return float(np.median(times)) / 1e3


def vector_steps_per_s(envs, action, seconds: float = 2.0) -> float:
    """Env-steps per second of a vector env over about `seconds`."""
    envs.reset(seed=0)
    for _ in range(20):
        envs.step(action)
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        envs.step(action)
        n += 1
    return n * envs.num_envs / (time.perf_counter() - t0)


@numba.njit(parallel=True)
def _step_prange(K, W, act, noise, cfg, icfg, obs):
    """The peer of the simulator's two-thread split: the same kernel on one part of the
    rigs per OpenMP thread (whose threads spin while they wait)."""
    n, parts = W.shape[0], numba.get_num_threads()
    for p in numba.prange(parts):
        lo, hi = p * n // parts, (p + 1) * n // parts
        step_serial_k(K[lo:hi], W[lo:hi], act[lo:hi], noise[lo:hi], cfg, icfg, obs[lo:hi])


def simulator_steps_per_s(n: int, seconds: float = 2.0) -> tuple[float, float]:
    """Env-steps per second of the simulator's step of `n` rigs: (two-thread split, prange)."""
    sim = Simulator(n)
    rngs = [np.random.default_rng(i) for i in range(n)]
    for i, rng in enumerate(rngs):
        sim.reset_rig(i, rng)
    act = np.full(n, 0.3)
    rates = []
    for step in (lambda: sim.step(act, rngs),
                 lambda: _step_prange(sim.K, sim.W, act, sim.noise, sim.cfg, sim.icfg, sim.obs)):  # fmt: skip
        for _ in range(20):  # compile, start the threads
            step()
        count, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            step()
            count += 1
        rates.append(count * n / (time.perf_counter() - t0))
    return rates[0], rates[1]


def simulator_with_busy_core(n: int) -> tuple[float, float]:
    """:func:`simulator_steps_per_s` while another process spins on one core."""
    busy = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        time.sleep(0.5)
        return simulator_steps_per_s(n)
    finally:
        busy.kill()
        busy.wait()


def frame_ms(env_id: str, action, frames: int = 200) -> float:
    """Median ms of one ``render()`` in ``rgb_array`` mode, one step of `action` between frames."""
    env = gym.make(env_id, render_mode="rgb_array")
    env.reset(seed=0)
    env.render()  # the first frame sets up the drawing
    times = np.empty(frames)
    for i in range(frames):
        _, _, term, trunc, _ = env.step(action)
        if term or trunc:
            env.reset()
        t0 = time.perf_counter_ns()
        env.render()
        times[i] = time.perf_counter_ns() - t0
    env.close()
    return float(np.median(times)) / 1e6


def rollout_us(method: str, horizon: int = 80, repeats: int = 2000) -> float:
    """Median µs of one horizon rollout with Jacobians (the NMPC and ILC hot loop)."""
    k = rip_gym.get_params().packed()
    x0, u = np.array([0.0, -1.5, 0.0, 0.0]), np.full(horizon, 0.1)
    X, A, B = discrete.rollout(x0, u, k, 0.005, method)
    code = discrete.METHODS[method]
    times = np.empty(repeats)
    for i in range(repeats):
        t0 = time.perf_counter_ns()
        discrete.rollout_k(k, x0, u, 0.005, code, X, A, B)
        times[i] = time.perf_counter_ns() - t0
    return float(np.median(times)) / 1e3


def fresh_import_s() -> float:
    """Seconds for a new interpreter to import rip_gym, make the env and step once."""
    code = "import numpy as np, gymnasium as gym, rip_gym; e = gym.make(rip_gym.ENV_ID); e.reset(seed=0); e.step(np.zeros(1))"
    subprocess.run([sys.executable, "-c", code], check=True)  # warm the cache if this is the first run
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", code], check=True)
    return time.perf_counter() - t0


def main() -> None:
    print(f"machine: {machine_summary()}")
    a = np.array([0.3], dtype=np.float32)
    print("one step through gym.make, median µs (fixed action):")
    print(f"  {rip_gym.ENV_ID:<28} {step_median_us(gym.make(rip_gym.ENV_ID), a):6.2f}")
    print(f"  {'Pendulum-v1':<28} {step_median_us(gym.make('Pendulum-v1'), a):6.2f}")
    print(f"  {'CartPole-v1':<28} {step_median_us(gym.make('CartPole-v1'), 1):6.2f}")
    print("native vector env, million env-steps/s:")
    for n in (64, 1024):
        ours = vector_steps_per_s(gym.make_vec(rip_gym.ENV_ID, num_envs=n), np.full((n, 1), 0.3, np.float32))
        cart = vector_steps_per_s(CartPoleVectorEnv(num_envs=n), np.ones(n, dtype=np.int64))
        print(f"  {n:>5} envs: rip-gym {ours / 1e6:6.2f}   CartPoleVectorEnv {cart / 1e6:6.2f}")
    print("simulator step of 1024 rigs, million env-steps/s:")
    for label, (split, prange) in (("as found", simulator_steps_per_s(1024)),
                                   ("one core busy", simulator_with_busy_core(1024))):  # fmt: skip
        print(f"  {label:<14} two-thread split {split / 1e6:6.2f}   numba prange {prange / 1e6:6.2f}")
    print(f"  (prange: {numba.get_num_threads()} threads, threading layer {numba.threading_layer()})")
    print("80-step rollout with Jacobians, median µs:")
    for method in discrete.METHODS:
        print(f"  {method:<6} {rollout_us(method):6.2f}")
    print("one rgb_array frame, median ms:")
    for env_id, action in ((rip_gym.ENV_ID, a), ("Pendulum-v1", a), ("CartPole-v1", 1)):
        print(f"  {env_id:<28} {frame_ms(env_id, action):6.2f}")
    print(f"fresh interpreter: import + make + first step (cached code): {fresh_import_s():.2f} s")


if __name__ == "__main__":
    main()
