"""Plugin nmpc, layer 4: gradient-based NMPC of Jung & Wen (2003), Section 3, for rip-gym.

``NMPCPolicy(env)`` is the controller (a ``rip_gym.policies.base.Policy``);
``nmpc.newton`` holds the compiled Newton step it runs every sample.
"""

from nmpc.newton import equilibrium_input, newton_direction, newton_step, penalty
from nmpc.policy import NMPCPolicy, horizon_steps

__all__ = ["NMPCPolicy", "horizon_steps", "equilibrium_input", "newton_direction", "newton_step", "penalty"]
