"""Layer 3: the rest law, which brings a rig to rest hanging with the arm at its zero, between episodes.

A pendulum left to itself takes seconds to stop (its damping Fv2 is 1e-4 N·m·s/rad: a swing
decays by e in 2.7 s), and a reset that waits for it wastes the rig's time. The law acts on
the measured state (the angles from the counts, the velocity estimates), in two parts:

- far from rest, while the pendulum's energy above hanging at rest is over `ENERGY_BAND`,
  it takes the energy out with the swing-up's own law turned round (Åström & Furuta's,
  as in [`rip_gym.policies.energy`][], towards the hanging energy instead of the upright one):
  ``u = sat_{u_max/2}(k (E_down − E) sgn(θ̇2 sin θ2)) − c θ1 − d θ̇1``, the arm held by a
  spring and a damper that always have half the torque;
- near rest, a discrete LQR on the model linearized hanging (`REST_WEIGHTS`) damps the
  swing and brings the arm back to θ1 = 0 together.

The torque is saturated at the rig's limit. On the simulated env with 1024-count encoders
and washout velocities (20 starts each, the arm within ±1 rad at ±2 rad/s), it brings the
pendulum from 10 rad/s at the bottom to |θ̇2| < 0.05 rad/s with |θ1| < 0.2 rad for good in
1.82 s (median; at most 2.04 s), and from 25 rad/s, a fall from the top, in 2.12 s (2.39 s)
(``tests/test_rig_rest.py``'s ``time_to_rest``); with the arm within ±8 rad at ±16 rad/s and
the pendulum at 40 rad/s, in 2.52 s (2.88 s). On a rig, the encoders' counts are what it
sees: ``RigEnv.reset`` ends on a still window of torque 0, and the pendulum is left swinging
by a count at most, at rest by issue 29's 0.05 rad/s within 3 s in 45-49 of 50 resets
(``experiments/safe_reset.py``).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from rip_gym.model.angles import wrap
from rip_gym.model.dynamics import discretize, linearize, pendulum_energy, pumping_direction
from rip_gym.model.linalg import lqr_gain
from rip_gym.model.params import PendulumParams

__all__ = ["ENERGY_BAND", "REST_WEIGHTS", "RestLaw", "rest_law"]

#: The pendulum's energy above hanging at rest (J) beyond which the energy law acts: a swing
#: of about 55° (10 rad/s at the bottom has 6.8 mJ and the LQR takes it).
ENERGY_BAND = 0.01
#: The LQR's state weights on (θ1, θ2, θ̇1, θ̇2) and its torque weight: of R = 30, 100 and 300,
#: 30 had the shortest longest time to rest over 20 simulated starts at 10 rad/s (2.14 s against
#: 2.53 and 3.11 s; the medians 1.78-1.83 s).
REST_WEIGHTS = ((10.0, 10.0, 1.0, 1.0), 30.0)
#: The energy law's gain (N·m/J), arm spring (N·m/rad) and damper (N·m·s/rad): the arm's
#: spring and damper critically damped on the arm's inertia (2.8e-3 kg·m², pendulum hanging).
ENERGY_GAIN, ARM_SPRING, ARM_DAMPER = 100.0, 0.1, 0.033
#: The share of the torque limit the energy law may take: the arm's terms always have the
#: rest, so that an arm turning fast or a turn away is brought back however the pendulum spins
#: (with all of it, a pendulum spinning over the top let the arm run to 16 rad/s on the
#: emulated rig).
ENERGY_SHARE = 0.5


@dataclasses.dataclass(frozen=True)
class RestLaw:
    """The rest law of a model (see the module's docstring); ``law(state)`` is its torque (N·m).

    Attributes
    ----------
    K : (1, 4) ndarray
        The LQR's gain on (θ1, wrap(θ2 + π/2), θ̇1, θ̇2); θ1 is not wrapped (the arm comes
        back to its zero, a cable's turns undone), θ2 is (hanging is hanging a turn away).
    params : PendulumParams
        The model, for the pendulum's energy.
    torque_limit : float
        The saturation (N·m).
    """

    K: np.ndarray
    params: PendulumParams
    torque_limit: float

    def energy(self, theta2: float, theta2_dot: float) -> float:
        """The pendulum's energy above hanging at rest (J)."""
        p = self.params
        return pendulum_energy(theta2, theta2_dot, p) + 2.0 * p.m2 * p.g * p.lc2

    def __call__(self, state: np.ndarray) -> float:
        th1, th2, w1, w2 = (float(v) for v in state)
        energy = self.energy(th2, w2)
        if energy > ENERGY_BAND:
            direction = pumping_direction(th2, w2)
            share = ENERGY_SHARE * self.torque_limit  # the rest for the arm's spring and damper
            u = min(max(-ENERGY_GAIN * energy * direction, -share), share) - ARM_SPRING * th1 - ARM_DAMPER * w1
        else:
            k = self.K[0]
            # the pendulum's angle from hanging, wrapped: a rig's counts unwrap it a turn away
            u = -(k[0] * th1 + k[1] * float(wrap(th2 + math.pi / 2)) + k[2] * w1 + k[3] * w2)
        return min(max(u, -self.torque_limit), self.torque_limit)


def rest_law(params: PendulumParams, dt: float, torque_limit: float) -> RestLaw:
    """``law = rest_law(params, dt, torque_limit)``: the rest law of the model `params` at period `dt` (s)."""
    Ad, Bd = discretize(*linearize(params, -math.pi / 2), dt)
    weights, torque_weight = REST_WEIGHTS
    K, _, _ = lqr_gain(Ad, Bd, np.diag(weights), np.array([[torque_weight]]))
    return RestLaw(K, params, torque_limit)
