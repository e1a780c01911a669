"""Speed of the environment against Gymnasium's classic-control peers, in one run.

Run: ``python -m experiments.benchmark_env``. Prints the median µs of one ``step``
through ``gym.make`` (rip-gym, Pendulum-v1, CartPole-v1, each with a fixed action),
env-steps per second of the native vector envs (rip-gym, CartPoleVectorEnv) at 64 and
1024 sub-envs, the model's NMPC/ILC hot loop (80 steps with Jacobians), and the time of
a fresh ``import rip_gym`` + first step (compiled code loaded from the cache).
"""

from __future__ import annotations

import subprocess
import sys
import time

import gymnasium as gym
import numpy as np
from gymnasium.envs.classic_control.cartpole import CartPoleVectorEnv

import rip_gym
from experiments.machine import machine_summary
from rip_gym.model import discrete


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
    print("80-step rollout with Jacobians, median µs:")
    for method in discrete.METHODS:
        print(f"  {method:<6} {rollout_us(method):6.2f}")
    print(f"fresh interpreter: import + make + first step (cached code): {fresh_import_s():.2f} s")


if __name__ == "__main__":
    main()
