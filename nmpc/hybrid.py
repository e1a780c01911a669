"""Plugin nmpc, layer 4: the paper's NMPC handing over to the linear balancer near the top.

`make_nmpc_hybrid` is the registry's ``"nmpc"``: a
[`HybridPolicy`][rip_gym.policies.hybrid.HybridPolicy] of [`nmpc.policy.NMPCPolicy`][] and the
[`LQRBalancer`][rip_gym.policies.balancer.LQRBalancer] (Section 5.2: "NMPC with a linear
observer-based balancer near the top matches the simulation").

The arm's travel. The NMPC hands over with the arm moving at 3-5 rad/s, and the balancer,
whose Bryson weights let the arm go (`rip_gym.policies.balancer.STATE_MAX`: 2 rad),
stops it 1-1.6 rad further out: most of the 1.4-2.4 rad of |θ1| of a run is the
balancer's. ``arm_travel`` L weighs the arm in the balancer's LQR as an arm angle of
L / `TRAVEL_SHARE` (Bryson's rule), so the catch stops the arm sooner; the NMPC's plan is
left as it is (its end point already has the arm at rest at 0, but at any multiple of 2π:
the observation wraps θ1 and the end-point error wraps the arm's angle, so a plan may
still take the arm a full turn, 1 run of 20 on the rigs page).
"""

from __future__ import annotations

from typing import Any

from nmpc.policy import NMPCPolicy
from rip_gym.checks import real
from rip_gym.policies.balancer import STATE_MAX
from rip_gym.policies.hybrid import make_hybrid

__all__ = ["TRAVEL_SHARE", "make_nmpc_hybrid", "tell_travel"]

#: The travel over the balancer's Bryson maximum of the arm's angle: with the arm's angle
#: weighed as a quarter of the travel, the catch stops the arm within it (the rigs page).
TRAVEL_SHARE = 4.0


def tell_travel(arm_travel: float, swing_up: dict[str, Any], balancer: dict[str, Any]) -> None:
    """The balancer's Bryson maximum of θ1 becomes ``arm_travel / TRAVEL_SHARE``, unless its
    keywords set ``state_max``; the NMPC is left as it is.

    Raises
    ------
    ValueError
        For an arm_travel that is not a finite number > 0.
    """
    travel = real("arm_travel", arm_travel, 0.0, strict=True)
    balancer.setdefault("state_max", (travel / TRAVEL_SHARE, *STATE_MAX[1:]))


#: ``(env, params=None, swing_up=None, balancer=None, capture=..., release=..., arm_travel=None)
#: -> HybridPolicy`` ([`rip_gym.policies.hybrid.make_hybrid`][]); ``swing_up`` holds
#: NMPCPolicy's keywords, ``arm_travel`` (rad) is `tell_travel`'s.
make_nmpc_hybrid = make_hybrid(NMPCPolicy, tell_travel)
