"""Plugin nmpc, layer 4: the paper's NMPC handing over to the linear balancer near the top.

`make_nmpc_hybrid` is the registry's ``"nmpc"``: a
[`HybridPolicy`][rip_gym.policies.hybrid.HybridPolicy] of [`nmpc.policy.NMPCPolicy`][] and the
[`LQRBalancer`][rip_gym.policies.balancer.LQRBalancer] (Section 5.2: "NMPC with a linear
observer-based balancer near the top matches the simulation").
"""

from __future__ import annotations

from nmpc.policy import NMPCPolicy
from rip_gym.policies.hybrid import make_hybrid

__all__ = ["make_nmpc_hybrid"]

#: ``(env, params=None, swing_up=None, balancer=None, capture=..., release=...) -> HybridPolicy``
#: ([`rip_gym.policies.hybrid.make_hybrid`][]); ``swing_up`` holds NMPCPolicy's keywords.
make_nmpc_hybrid = make_hybrid(NMPCPolicy)
