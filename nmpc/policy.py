"""Plugin nmpc, layer 4: the paper's NMPC (Jung & Wen, Section 3) as a rip-gym policy.

Each call of `NMPCPolicy.act` turns the measured state (encoder angles, washout
velocities in the default env) into the Hamiltonian state through the model's M(θ2),
takes one Newton step on the horizon's input sequence ([`nmpc.receding`][]), applies
the first input saturated to ±0.45 N·m, and shifts the sequence by one sample,
appending the equilibrium input u_d.

Beyond the paper: ``horizon_near`` shortens the horizon when the pendulum is within
``near_threshold`` of upright. The paper found the 80-step horizon too long to react
to gravity while balancing and reports "some success" with a shorter one near the top
(Section 5.2). The sequence keeps its full length; near the top the Newton step only
optimizes its first M_near entries and the rest shift through unchanged, so leaving
the neighbourhood resumes the full horizon with a sensible tail.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numba
import numpy as np

from nmpc.receding import (
    BRANCHES,
    INFO_FIELDS,
    equilibrium_input,
    nmpc_batch_k,
    nmpc_reset_row_k,
    nmpc_row_k,
)
from rip_gym.model.discrete import METHODS
from rip_gym.model.dynamics import UPRIGHT, momenta, with_coulomb
from rip_gym.model.params import PendulumParams, get_params
from rip_gym.model.shooting import (
    DEFAULT_DAMPING,
    DEFAULT_MIN_STEP,
    horizon_steps,
    momentum_weight,
    positive,
    work_arrays,
)
from rip_gym.policies.base import BatchPolicy
from rip_gym.policies.hybrid import FRESH, SWING, hybrid_turn_k

__all__ = ["MERITS", "PARALLEL_FROM", "NMPCPolicy", "nmpc_hybrid_k"]

#: From this many envs on, a batch is split across two threads: an env's NMPC sample
#: takes 20-60 µs (a balancing env's 1 µs), and waking the worker thread about 40 µs.
PARALLEL_FROM = 16
#: The step size's merits (``merit``): "plain" ``‖e‖² + z`` on the Hamiltonian error, the
#: paper's, which adds rad² to (kg·m²/s)², so the momentum errors barely count; "weighted"
#: ``e_θ1² + e_θ2² + τ² ‖M(θ_d)⁻¹ e_p‖² + z``, the momentum errors as rate errors at the
#: target weighed by τ = ``velocity_weight``, as ILC's merit weighs its rate errors
#: ([`rip_gym.model.shooting.momentum_weight`][]). Only the Armijo test changes.
MERITS = ("plain", "weighted")


@numba.njit(cache=True, nogil=True)
def nmpc_hybrid_k(hconsts, hrows, bconsts, brows, consts, rows, work, states, starts, torques, first, stride):
    """The hand-over to the balancer ([`hybrid_turn_k`][rip_gym.policies.hybrid.hybrid_turn_k]) with the NMPC
    outside its reign, for the envs first, first + stride, …: the paper's NMPC + balancer."""
    for i in range(first, states.shape[0], stride):
        turn = hybrid_turn_k(hconsts, hrows, bconsts, brows, i, states[i], starts[i], torques)
        if turn & FRESH:
            nmpc_reset_row_k(rows, i)
        if turn & SWING:
            torques[i] = nmpc_row_k(consts, rows, work, i, states[i])


def _check_reach(actuator: Mapping[str, float], horizon: float) -> None:
    """Refuse delays that reach beyond the horizon (s): the plan would start after its end."""
    reach = actuator["action_delay"] + actuator["sensor_delay"]
    if reach > horizon:
        raise ValueError(
            f"actuator action_delay + sensor_delay = {reach:g} s reaches beyond the NMPC's horizon of "
            f"{horizon:g} s; allowed: at most the horizon"
        )


class NMPCPolicy(BatchPolicy):
    """Gradient-based NMPC of Jung & Wen (Section 3): one Newton step per sample.

    Parameters
    ----------
    env : gym.Env
        A rip-gym env; dt, the torque limit and the observation layout are read from it.
    horizon : float
        Prediction horizon T (s); M = round(T / dt) steps (0.4 s: M = 80 at 5 ms).
    params : str, PendulumParams or mapping
        The internal model's parameters (``rip_gym.model.params.get_params``), independent of
        the plant's, so the plant may differ (model mismatch). Their Coulomb friction is
        in the model only with ``coulomb_width``.
    gamma, u_max : float
        Exterior penalty ``γ (|u| − u_max)²`` beyond ``u_max`` (N·m); paper: 0.45, 0.1.
    saturation : float
        Hard bound (N·m) on the applied input; paper: 0.45. (The env saturates at its
        own torque limit too.)
    method : {"euler", "rk4"}
        Discretization of the internal model; the paper's finite difference is Euler.
    damping : float
        Tikhonov δ of the equilibrated 5×5 normal equations (``rip_gym.model.shooting``).
    min_step : float
        Smallest Armijo step η in (0, 1]; below it the sequence is kept for this sample.
    horizon_near : float or None
        Beyond the paper: a shorter horizon (s) used while |wrap(θ2 − π/2)| <
        ``near_threshold``; None (default) keeps T everywhere.
    near_threshold : float
        Pendulum angle error (rad) below which ``horizon_near`` applies.
    pendulum_branch : {"endpoint", "current"}
        Which upright the pendulum aims at. ``"endpoint"`` (the specification's
        reading of the paper): the predicted end angle's error is wrapped to
        [−π, π), so any upright will do, also one reached after an extra turn.
        ``"current"`` (beyond the paper): the upright nearest to the measured angle,
        unwrapped, so a plan that turns over once more has an error of 2π.
    merit : {"plain", "weighted"}
        The step size's merit (`MERITS`); "plain" is the paper's.
    velocity_weight : float
        τ (s) of the weighted merit: a rate error counts as the angle it makes in τ
        (ILC's default, 0.1 s); unused with "plain".
    coulomb_width : float or None
        Beyond the paper: the model carries the Coulomb friction of `params` (Fc1, Fc2),
        its sign smoothed over ± this many rad/s
        ([`rip_gym.model.dynamics.with_coulomb`][]); None (default): viscous only.
    actuator : mapping, str or None
        The actuator it is told ([`rip_gym.policies.base.told_actuator`][]): the horizon
        then starts at the state predicted for the instant the first input acts, the
        commands in flight fixed, and a lag is a state of its model, from the lag's
        predicted torque then ([`rip_gym.model.shooting.newton_step_k`][]); None: not told.

    Raises
    ------
    ValueError
        For a setting outside its allowed values, an actuator that is refused, or one
        whose delays (action and sensor) reach beyond the horizon.

    Attributes
    ----------
    steps : int
        M, the full horizon in steps.
    steps_near : int
        M_near (equal to M without ``horizon_near``).
    equilibrium_input : float
        u_d from ``F(x_d, u_d) = x_d`` for the model's discrete map.
    target : ndarray
        x_d, upright at rest, in the Hamiltonian state (θ1, θ2, p1, p2).
    merit_weight : ndarray
        W = τ M(θ_d)⁻¹ (2, 2) of the weighted merit; empty (0, 0) for the plain one.
    """

    parallel_from = PARALLEL_FROM
    #: Its compiled hand-over to the balancer, for [`HybridPolicy`][rip_gym.policies.hybrid.HybridPolicy].
    hybrid_kernel = staticmethod(nmpc_hybrid_k)

    def __init__(
        self,
        env: gym.Env,
        horizon: float = 0.4,
        params: str | PendulumParams | Mapping[str, float] | None = "default",
        gamma: float = 0.45,
        u_max: float = 0.1,
        saturation: float = 0.45,
        method: str = "euler",
        damping: float = DEFAULT_DAMPING,
        min_step: float = DEFAULT_MIN_STEP,
        horizon_near: float | None = None,
        near_threshold: float = 0.3,
        pendulum_branch: str = "endpoint",
        merit: str = "plain",
        velocity_weight: float = 0.1,
        coulomb_width: float | None = None,
        actuator: Mapping[str, float] | str | None = None,
    ) -> None:
        super().__init__(env)
        self.steps = horizon_steps(horizon, self.dt)
        self.steps_near = self.steps if horizon_near is None else horizon_steps(horizon_near, self.dt, "horizon_near")
        if self.steps_near > self.steps:
            raise ValueError(f"horizon_near={horizon_near!r} s must not exceed horizon={horizon!r} s")
        if method not in METHODS:
            raise ValueError(f"unknown method {method!r}; allowed: {sorted(METHODS)}")
        self.gamma = positive("gamma", gamma)
        self.u_max = positive("u_max", u_max)
        self.saturation = positive("saturation", saturation)
        self.damping = positive("damping", damping)
        self.min_step = positive("min_step", min_step)
        if self.min_step > 1.0:
            raise ValueError(f"min_step must be in (0, 1], got {min_step!r}")
        self.near_threshold = positive("near_threshold", near_threshold)
        if pendulum_branch not in BRANCHES:
            raise ValueError(f"unknown pendulum_branch {pendulum_branch!r}; allowed: {sorted(BRANCHES)}")
        self.pendulum_branch = pendulum_branch
        if merit not in MERITS:
            raise ValueError(f"unknown merit {merit!r}; allowed: {list(MERITS)}")
        self.merit = merit
        self.velocity_weight = positive("velocity_weight", velocity_weight)
        self.method = method
        self.params = get_params(params)
        self.tell(env, actuator, self.params)
        if self.actuator is not None:
            _check_reach(self.actuator, self.steps * self.dt)
        self.coulomb_width = coulomb_width
        self._k = self.params.packed() if coulomb_width is None else with_coulomb(self.params.packed(), coulomb_width)
        self.target = momenta(UPRIGHT, self._k)
        self.equilibrium_input, self.equilibrium_residual = equilibrium_input(
            self._k, self.target, self.dt, method
        )
        lag = 0.0 if self.actuator is None else self.actuator["torque_lag"]
        self._cfg = np.array(
            [self.dt, self.gamma, self.u_max, self.saturation, self.damping, self.min_step,
             self.equilibrium_input, lag]
        )  # fmt: skip
        icfg, icfg_near = (
            np.array([METHODS[method], m, BRANCHES[pendulum_branch]], dtype=np.int64)
            for m in (self.steps, self.steps_near)
        )
        self.merit_weight = (
            momentum_weight(self._k, self.target[1], self.velocity_weight) if merit == "weighted" else np.empty((0, 0))
        )
        self._consts = (self._k, self._cfg, icfg, icfg_near, self.target, self.near_threshold, self.merit_weight)
        self._works: dict[int, tuple] = {}
        self.reset()

    def _allocate(self, n: int) -> None:
        """Zero input sequences (the paper's initial guess) and no diagnostics."""
        super()._allocate(n)
        self._rows = (np.zeros((n, self.steps)), np.full((n, len(INFO_FIELDS)), np.nan))

    def _kernel_data(self, thread: int) -> tuple:
        if thread not in self._works:
            full = work_arrays(self.steps)
            self._works[thread] = (full, work_arrays(self.steps_near) if self.steps_near != self.steps else full)
        return self._consts, self._rows, self._works[thread]

    def _compute(self, states: np.ndarray, starts: np.ndarray, torques: np.ndarray) -> None:
        """One NMPC sample of each env."""
        self.run_split(nmpc_batch_k, states, starts, torques)

    @property
    def _u(self) -> np.ndarray:
        """Env 0's input sequence (M,), N·m, itself (not a copy)."""
        return self._rows[0][0]

    @property
    def input_sequence(self) -> np.ndarray:
        """Copy of env 0's predictive input sequence (M,), N·m, after the last shift."""
        return self._u.copy()

    @property
    def last_solve_info(self) -> dict[str, float]:
        """Diagnostics of env 0's last sample: ``nmpc.receding.INFO_FIELDS`` by name.

        ``error_norm`` (‖e‖ before the step), ``error_norm_after``, ``merit``,
        ``merit_after``, ``step`` (η; 0 if no decrease was found), ``armijo_iterations``,
        ``penalty`` (z), ``damping`` (δ used), ``horizon`` (steps) and ``torque``.
        """
        return dict(zip(INFO_FIELDS, self._rows[1][0].tolist()))

    def __repr__(self) -> str:
        extra: dict[str, Any] = {}
        if self.steps_near != self.steps:
            extra = {"steps_near": self.steps_near, "near_threshold": self.near_threshold}
        if self.merit != "plain":
            extra["merit"] = f"{self.merit!r}, velocity_weight={self.velocity_weight}"
        if self.coulomb_width is not None:
            extra["coulomb_width"] = self.coulomb_width
        return (
            f"NMPCPolicy(steps={self.steps}, dt={self.dt}, gamma={self.gamma}, u_max={self.u_max}, "
            f"saturation={self.saturation}, method={self.method!r}, params={self.params!r}"
            + "".join(f", {k}={v}" for k, v in extra.items())
            + ")"
        )
