"""Layer 4: energy-based swing-up (Åström & Furuta, 2000), adapted to this model's coordinates.

The pendulum's own energy, in the arm's frame, with zero at upright rest:

    E = ½ m22 θ̇2² + m2 g lc2 (sin θ2 − 1),    m22 = m2 lc2² + I11_2

(θ2 = +π/2 upright, so E_up = 0, and hanging at rest E = −2 m2 g lc2 = −0.045 J.)

Derivation. The pendulum's row of the Lagrange equations (``rip_gym.model.dynamics``; m12 =
−b sin θ2 with b = m2 l1 lc2 − I12_2 > 0 and I13_2 = 0 on this rig) is:

    m22 θ̈2 = b sin θ2 θ̈1 + ½ ∂m11/∂θ2 θ̇1² − m2 g lc2 cos θ2 − Fv2 θ̇2

so, along the motion,

    dE/dt = m22 θ̇2 θ̈2 + m2 g lc2 cos θ2 θ̇2
          = b θ̈1 θ̇2 sin θ2  +  ½ ∂m11/∂θ2 θ̇1² θ̇2  −  Fv2 θ̇2²

The arm's acceleration θ̈1 is the input to the pendulum's energy, with the power
gain b θ̇2 sin θ2; the second term (centrifugal, from the arm's speed) and friction
are disturbances. Since θ̈1 grows with the torque u (by m22/det M > 0), the law:

    u = sat_umax( k (E_up − E) sgn(θ̇2 sin θ2) )

makes dE/dt ∝ k (E_up − E) |θ̇2 sin θ2| ≥ 0 below the upright energy and ≤ 0 above:
E is driven to E_up, the energy of the homoclinic orbit that ends at the top, where the
linear balancer catches it ([`make_hybrid`][rip_gym.policies.hybrid.make_hybrid]).
Note that with θ2 measured from the horizontal the switching function is θ̇2 sin θ2,
not the θ̇ cos θ of Åström & Furuta's angle from the upright: sin θ2 is the cosine of
the angle from the top. sgn 0 is taken as +1, so that a pendulum at rest (where the
switching function vanishes) is kicked instead of left hanging.

Gains. A gain as large as `GAIN` (100 N·m/J) makes the law bang-bang, ±u_max,
until E is within u_max/k = 4.5 mJ (10 % of the 45 mJ to gain) of E_up: the fastest
pumping, with a linear zone near E_up that stops it before it overshoots. The motor is
strong for this pendulum: one full-torque kick of about 70 ms pumps the 45 mJ, and the
pendulum then coasts over the top on the homoclinic orbit, the law trimming its energy
with torques under 0.16 N·m; the balancer catches it at 0.25 s (seed 0: arm at 1.9
rad/s, pendulum at 3.4 rad/s) and the pendulum is up (metric of ``rip_gym.evaluation.evaluate``)
at 0.26 s. Over 20 seeds (``rip-gym evaluate energy --episodes 20``) k = 30, 100
and 300 all swing up and hold 20 of 20, on the default plant, with m2 + 10 % and with
10 % randomization of every parameter; k = 10 (u_max/k = the whole 45 mJ, never
bang-bang) pumps too gently: E settles on a limit cycle near −17 mJ, where the small
torques' pumping no longer beats the disturbance terms above, and swings up 0 of 20.
The arm is left free (it peaks at 10 rad/s, which the balancer takes);
`ARM_DAMPING`, a term −d θ̇1, is there for plants whose arm winds up, off by default.

The arm's travel. Left free, the kick leaves the arm moving at 2-3 rad/s when the balancer
catches the pendulum, and the balancer stops it only 1-1.5 rad further: 1.9-2.8 rad of
|θ1| (the rigs page measures it). ``arm_travel`` L adds a spring and a damper on the arm:

    − c θ1 − d_c θ̇1,    c = u_max / L,    d_c = 2 √(c m11),   m11 the arm's inertia, pendulum hanging

the full torque pulling the arm back at the travel's edge, critically damped on the
arm's inertia; it acts only while pumping, and the pendulum's energy law makes up for the
arm's acceleration. On the simulated env with the rig's settings (20 seeds), L = 1.5 rad
holds |θ1| within 1.10-1.44 rad, and the swing-up takes as long (see the rigs page). The
observation wraps θ1 to [−π, π), so a travel beyond π rad cannot be told.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numba
import numpy as np

from rip_gym.checks import real
from rip_gym.model.dynamics import mass_k
from rip_gym.model.elementary import sin
from rip_gym.model.params import PendulumParams, get_params
from rip_gym.policies.base import BatchPolicy
from rip_gym.policies.hybrid import SWING, hybrid_turn_k, make_hybrid

__all__ = [
    "ARM_DAMPING",
    "GAIN",
    "EnergySwingUp",
    "energy_batch_k",
    "energy_hybrid_k",
    "energy_row_k",
    "make_energy_hybrid",
    "tell_travel",
]

#: Energy gain k (N·m/J): bang-bang until |E − E_up| < u_max/k = 4.5 mJ; 30-300 all
#: swing up 20 of 20 seeds, 10 none (see the module's docstring).
GAIN = 100.0
#: Arm damping d (N·m·s/rad), subtracted as −d θ̇1 before saturation; not needed on
#: the default plant, whose arm peaks at 10 rad/s in the swing-up.
ARM_DAMPING = 0.0


@numba.njit(cache=True)
def energy_row_k(consts, state):
    """The law's torque (N·m) for one measured state; ``consts`` = (m22, m2 g lc2, k, d, c, u_max),
    c the arm's stiffness (N·m/rad, 0 without ``arm_travel``).

    The arithmetic is [`pendulum_energy`][rip_gym.model.dynamics.pendulum_energy]'s and [`pumping_direction`][rip_gym.model.dynamics.pumping_direction]'s, in their
    order, so the two give the same bits.
    """
    m22, mgl, gain, damping, stiffness, saturation = consts
    th1, th2, w1, w2 = state[0], state[1], state[2], state[3]
    energy = 0.5 * m22 * w2 * w2 + mgl * (sin(th2) - 1.0)
    direction = -1.0 if w2 * sin(th2) < 0.0 else 1.0
    u = gain * (0.0 - energy) * direction - damping * w1 - stiffness * th1
    return min(max(u, -saturation), saturation)


@numba.njit(cache=True, nogil=True)
def energy_batch_k(consts, states, starts, torques, first, stride):
    """Torques of the envs first, first + stride, … (the law keeps no state, so `starts` is unused)."""
    for i in range(first, states.shape[0], stride):
        torques[i] = energy_row_k(consts, states[i])


@numba.njit(cache=True, nogil=True)
def energy_hybrid_k(hconsts, hrows, bconsts, brows, consts, states, starts, torques, first, stride):
    """The hand-over to the balancer ([`hybrid_turn_k`][rip_gym.policies.hybrid.hybrid_turn_k]) with the
    energy pumping outside its reign, for the envs first, first + stride, …"""
    for i in range(first, states.shape[0], stride):
        if hybrid_turn_k(hconsts, hrows, bconsts, brows, i, states[i], starts[i], torques) & SWING:
            torques[i] = energy_row_k(consts, states[i])


class EnergySwingUp(BatchPolicy):
    """Åström–Furuta energy pumping: ``u = sat(k (E_up − E) sgn(θ̇2 sin θ2) − d θ̇1 − c θ1)``.

    Parameters
    ----------
    env : gym.Env
        A rip-gym env (``dt``, torque limit and observation layout are read from it).
    params : str, PendulumParams or mapping
        The controller's model, for E (``rip_gym.model.params.get_params``).
    gain : float
        Energy gain k (N·m/J), default `GAIN`.
    arm_damping : float
        d (N·m·s/rad), default `ARM_DAMPING`.
    saturation : float or None
        Torque bound (N·m); None: the env's torque limit.
    arm_travel : float or None
        The arm's travel L (rad, in (0, π]): a spring c = saturation / L and a critical
        damper on the arm while pumping (the module's docstring); None (default): c = 0.
    actuator : mapping, str or None
        The actuator it is told ([`rip_gym.policies.base.told_actuator`][]): the law then
        acts on the state predicted for the instant its command acts; None: not told.

    Raises
    ------
    ValueError
        For a gain that is not > 0, a negative damping, saturation not > 0, an
        arm_travel outside (0, π] (NaN included), or an actuator that is refused.
    """

    #: Its compiled hand-over to the balancer, for [`HybridPolicy`][rip_gym.policies.hybrid.HybridPolicy].
    hybrid_kernel = staticmethod(energy_hybrid_k)

    def __init__(
        self,
        env: gym.Env,
        params: str | PendulumParams | Mapping[str, float] | None = "default",
        gain: float = GAIN,
        arm_damping: float = ARM_DAMPING,
        saturation: float | None = None,
        arm_travel: float | None = None,
        actuator: Mapping[str, float] | str | None = None,
    ) -> None:
        super().__init__(env)
        self.params = get_params(params)
        self.tell(env, actuator, self.params)
        if not gain > 0:
            raise ValueError(f"gain must be > 0 N·m/J, got {gain!r}")
        if not arm_damping >= 0:
            raise ValueError(f"arm_damping must be >= 0 N·m·s/rad, got {arm_damping!r}")
        self.gain, self.arm_damping = float(gain), float(arm_damping)
        self.saturation = (
            self.torque_limit if saturation is None else min(float(saturation), self.torque_limit)
        )
        if not self.saturation > 0:
            raise ValueError(f"saturation must be > 0 N·m, got {saturation!r}")
        p = self.params
        # m22 and m2 g lc2 as pendulum_energy computes them, so the kernel rounds alike.
        m22, mgl = p.m2 * p.lc2 * p.lc2 + p.I11_2, p.m2 * p.g * p.lc2
        self.arm_travel = None if arm_travel is None else real("arm_travel", arm_travel, 0.0, high=math.pi, strict=True)
        self.arm_stiffness, damping = 0.0, self.arm_damping
        if self.arm_travel is not None:
            self.arm_stiffness = self.saturation / self.arm_travel
            damping += 2.0 * math.sqrt(self.arm_stiffness * mass_k(p.packed(), -math.pi / 2)[0])
        self._consts = (m22, mgl, self.gain, damping, self.arm_stiffness, self.saturation)
        self.reset()

    def _kernel_data(self, thread: int) -> tuple:
        return (self._consts,)

    def _compute(self, states: np.ndarray, starts: np.ndarray, torques: np.ndarray) -> None:
        """Torques pumping each measured state's energy toward the upright's."""
        self.run_split(energy_batch_k, states, starts, torques)

    def __repr__(self) -> str:
        return (
            f"EnergySwingUp(gain={self.gain:g}, arm_damping={self.arm_damping:g}, "
            f"saturation={self.saturation:g}"
            + ("" if self.arm_travel is None else f", arm_travel={self.arm_travel:g}")
            + ")"
        )


def tell_travel(arm_travel: float, swing_up: dict[str, Any], balancer: dict[str, Any]) -> None:
    """The hybrid's ``arm_travel`` is the pumping's (`EnergySwingUp`); the balancer is left as it is."""
    swing_up["arm_travel"] = arm_travel


#: Energy pumping handing over to the LQR balancer (the registry's ``"energy"``); its
#: ``arm_travel`` is `EnergySwingUp`'s.
make_energy_hybrid = make_hybrid(EnergySwingUp, tell_travel)
