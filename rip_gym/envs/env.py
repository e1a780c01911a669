"""Layer 3: the Gymnasium environment of the rotary inverted (Furuta) pendulum."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from rip_gym.envs.common import (
    RUNAWAY_INFO,
    SimulatorBacked,
    action_space,
    check_action,
    check_episode_steps,
    check_options,
    check_render_mode,
    check_seed,
    warn_runaway,
)
from rip_gym.sim.simulator import (
    STATE_SLOTS,
    W_REWARD,
    W_RUNAWAY,
    W_TERMINATED,
    W_TORQUE,
    Simulator,
    check_settings,
    initial_state,
)

__all__ = ["RotaryInvertedPendulumEnv", "action_space", "check_action"]


class RotaryInvertedPendulumEnv(SimulatorBacked, gym.Env[np.ndarray, np.ndarray]):
    """Swing-up and balance of the rotary inverted pendulum of Jung & Wen (2003).

    Keywords (``settings``) are those of [`rip_gym.sim.simulator.Simulator`][], described
    below and in the README's table; an unknown one raises ``ValueError`` naming them.

    ## Description
    A horizontal arm (link 1), driven by a motor about the vertical axis, carries a
    pendulum (link 2) that swings in the plane normal to the arm. The task is to swing
    the pendulum up from hanging and balance it upright, with the torque limited to
    ±0.45 N·m. The plant is the model of the paper's Appendix B in Hamiltonian form
    (``rip_gym.model.dynamics``), with viscous and Coulomb friction; parameters from
    ``rip_gym.model.params`` (``params="default"`` corrects the printed Fv1; see there).

    Angles: θ1 the arm, θ2 the pendulum, θ2 = −π/2 hanging, +π/2 upright.

    ## Simulation
    Every ``dt`` (default 5 ms, the paper's) the action is saturated to [−1, 1], scaled
    by ``torque_limit`` and held (zero-order hold) over ``substeps`` RK4 steps; Coulomb
    friction by the stick-slip scheme of ``rip_gym.sim.plant``.

    The substep ``dt/substeps`` must not exceed the largest one RK4 is stable and
    accurate with for the plant's parameters, ``rip_gym.sim.plant.max_substep``:
    2.6155 / (2 ρ), ρ the fastest eigenvalue of the linearization over every θ2 and
    speeds up to ±100 rad/s (5.16 ms for ``params="default"``, 4.87 ms for the printed
    set); longer raises ``ValueError`` naming it and the substeps needed. With
    ``randomize`` it is checked at 16 corners of the spread box too.

    ## Action space
    ``Box(-1, 1, (1,), float32)``: torque / ``torque_limit``. Values beyond ±1
    saturate, as the amplifier does; NaN, inf or another shape raise ``ValueError``.

    ## Observation space
    Only what the sensors give: encoder angles, quantized to ``2π/encoder_counts``
    (default 1024 counts; None for ideal), plus optional ``angle_noise`` (rad), and the
    velocity estimates of ``velocity_estimator`` (``"washout"`` default, ``"euler"``,
    ``"exact"``; see ``rip_gym.sim.sensors``), plus optional ``velocity_noise`` (rad/s),
    clipped to ±100 rad/s.

    ``obs_mode="trig"`` (default, for RL), ``Box(6,)``:

        [cos θ1, sin θ1, cos θ2, sin θ2, θ̇1, θ̇2]

    ``obs_mode="angles"`` (for classical controllers), ``Box(4,)``:

        [θ1, θ2, θ̇1, θ̇2],  angles wrapped to [−π, π)

    The true state goes in ``info["state"]`` = (θ1, θ2, θ̇1, θ̇2) (angles unwrapped)
    and the applied, saturated torque (N·m) in ``info["torque"]``.

    ## Reward
    From the true state and the saturated action a ∈ [−1, 1], with ``reward_weights``
    (defaults in ``rip_gym.sim.simulator.REWARD_WEIGHTS``):

        r = upright·sin θ2 − arm_angle·wrap(θ1)² − arm_velocity·θ̇1²
            − pendulum_velocity·θ̇2² − torque·a²

    sin θ2 is −1 hanging and +1 upright, so balancing earns about +1 a step.

    ## Episode end
    Truncation after ``max_episode_steps`` (``gym.make``'s argument, registered as
    1000 steps, the paper's 5 s; given to the class itself, the env truncates on its own).

    A step that runs away (a true speed beyond ±100 rad/s, the range the substep bound
    holds over; an angle beyond ±1e8 rad; or a non-finite state, say from a huge
    ``torque_limit`` or ``torque_bias``) is not taken: the rig stays where the step
    began, the observation and reward are those of that state (finite, in the space),
    the episode terminates, ``info["runaway"]`` is True (the key is absent on other steps)
    and a [`RunawayWarning`][rip_gym.envs.common.RunawayWarning] says so. ``reset(options={"state": ...})``
    refuses starts outside those ranges. No termination by default: the paper's arm travels
    −300°, so the arm is unlimited; ``arm_limit`` (rad) terminates an episode when
    |θ1| exceeds it.

    ## Starting state
    Hanging at rest with uniform noise of ±0.05 (rad, rad/s) on each state variable,
    drawn from ``np_random``; ``reset(options={"state": (θ1, θ2, θ̇1, θ̇2)})`` starts
    exactly there. Velocity estimators start at 0 (``"exact"``: the true velocity).

    ## Input disturbance
    ``torque_bias`` (N·m, constant) and ``torque_noise`` (N·m, the std of a Gaussian
    torque drawn each step from ``np_random``) act on the arm beside the amplifier: they
    are not saturated and not in ``info["torque"]``.

    ## Voltage drive
    ``motor`` (``"qube-servo-2"`` or ``{"resistance": Ω, "torque_constant": N·m/A,
    "back_emf": V·s/rad}``) makes the action a voltage, V = a·``voltage_limit`` (default 3 V),
    and the motor's torque k_t (V − k_m θ̇1)/R_m: ``torque_limit`` is then the stall torque
    (k_t/R_m)·``voltage_limit`` (not a keyword beside ``motor``), ``info["torque"]`` the
    voltage's part (k_t/R_m) V, and the back-EMF's −(k_t k_m/R_m) θ̇1 damps the arm with Fv1
    (``sim.plant_params``). ``gym.make("RotaryInvertedPendulumQube-v0")`` is Quanser's
    QUBE-Servo 2 (``rip_gym.QUBE_SETTINGS``). Semantics in ``rip_gym.sim.actuator``.

    ## Latency, actuator lag and pushes
    ``action_delay`` (s, fractional allowed): the torque applied in [t, t + dt) is the
    command of t − d; where d is not a multiple of dt the torque switches inside the
    period at the right time, and before the first command arrives it is 0.
    ``sensor_delay`` (s, a whole number of periods): the observation is that many periods
    old (the first reading until then). ``torque_lag`` (s): a first-order actuator,
    τ u̇ = u_cmd − u, from 0 N·m. ``pushes``: Gaussian pulses of disturbance torque on a
    joint, ``{"rate": 1/s, "peak": N·m, "width": s (σ), "joint": "arm" | "pendulum" |
    "either", "after": s}`` with rate, peak and width each a number or a [low, high] range,
    drawn from ``np_random``; the push applied over the step (N·m, arm and pendulum) goes in
    ``info["push"]``. ``info["torque"]`` is then the actuator's mean torque over the step.
    Each delay must be shorter than the episode (checked where the episode's length is known:
    ``max_episode_steps`` given to the class, the vector env, ``rip_gym.envs.make.make_env``).
    Semantics in ``rip_gym.sim.actuator``.

    ## DFKI's applied torque
    ``torque_response`` (a factor k in (0, 2]), ``torque_noise_mode="command"`` and
    ``perturbations`` run DFKI's chain instead: the command filtered by
    u_prev + k (u − u_prev), u_prev the torque applied the period before; the torque noise
    added before the limit and clipped; DFKI's Gaussian perturbations added after it,
    the arm's into ``info["torque"]`` and the filter's state, the push of the step in
    ``info["push"]``. Semantics in ``rip_gym.sim.actuator``.

    ## Model mismatch and randomization
    ``params`` are the plant's (a preset name, a ``PendulumParams``, or a mapping of
    overrides of ``"default"``); controllers keep their own model. ``randomize`` (a
    relative spread, or a mapping ``{parameter: spread}``) draws each episode's plant
    parameters as p·(1 + spread·U(−1, 1)) from ``np_random``; a ``[low, high]`` pair for a
    parameter draws its scale, p·U(low, high), and ``"action_delay"`` and ``"torque_lag"``
    with a ``[low, high]`` pair (s) draw the episode's delay and lag, after the start, in that
    order (``sim.episode_keywords`` holds them).

    ## Observation history
    ``history`` (K, or ``{"commands": K, "observations": J}``) appends to the observation the
    last K commands (saturated, newest first) and the J observations before it (newest
    first), so that a policy told nothing of its actuator can infer it; after a reset the
    commands are 0 and the past observations the first one (``rip_gym.sim.history``).

    ## Rendering
    ``render_mode="rgb_array"`` returns uint8 frames (a 3-D view with the torque
    shown); ``"human"`` shows them in a window at ``metadata["render_fps"]``.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 200}  # 1/dt: real time

    def __init__(
        self, render_mode: str | None = None, max_episode_steps: int | None = None, **settings: Any
    ) -> None:
        check_render_mode(render_mode, self.metadata["render_modes"])
        check_settings(settings, also=("render_mode", "max_episode_steps"))
        self.max_episode_steps = None if max_episode_steps is None else check_episode_steps(max_episode_steps)
        self._elapsed = 0
        self.sim = Simulator(1, **settings)
        if self.max_episode_steps is not None:
            self.sim.check_episode(self.max_episode_steps)
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self.sim.dt)}
        self.action_space = action_space()
        self.observation_space = self.sim.observation_space
        self._rngs: list[np.random.Generator] = []

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        # Everything is checked before the generator is seeded: a refused reset changes nothing.
        seed = check_seed(seed)
        start = check_options(options, ("state",)).get("state")
        start = None if start is None else initial_state(start)
        super().reset(seed=seed)
        self._rngs = [self.np_random]
        self.sim.reset_rig(0, self.np_random, start)
        self._elapsed = 0
        if self.render_mode == "human":
            self.render()
        return self.sim.obs[0].copy(), self._info()

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if not self._rngs:
            raise RuntimeError("call reset() before step()")
        self.sim.step(check_action(action, (1,)), self._rngs)
        w = self.sim.W[0]
        terminated, truncated, info = bool(w[W_TERMINATED]), False, self._info()
        if terminated and w[W_RUNAWAY]:
            info[RUNAWAY_INFO] = True
            warn_runaway()
        if self.max_episode_steps is not None:
            self._elapsed += 1
            truncated = self._elapsed >= self.max_episode_steps
        if self.render_mode == "human":
            self.render()
        return self.sim.obs[0].copy(), float(w[W_REWARD]), terminated, truncated, info

    def _info(self) -> dict[str, Any]:
        w = self.sim.W[0]
        info = {"state": w[STATE_SLOTS].copy(), "torque": float(w[W_TORQUE])}
        if self.sim.pushing:
            info["push"] = self.sim.push_torques()[0]
        return info

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' or 'human'")
            return None
        frame = self._frame(0)
        if self.render_mode == "human":
            self._renderer.show(frame, self.metadata["render_fps"])
            return None
        return frame

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
