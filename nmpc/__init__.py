"""Plugin nmpc, layer 4: the gradient-based NMPC of Jung & Wen (2003), Section 3, for rip-gym.

- [`nmpc.receding`][]: one receding-horizon sample, compiled (the Newton step of
  [`rip_gym.model.shooting`][], the saturated first input, the shift);
- [`nmpc.policy`][]: [`NMPCPolicy`][nmpc.policy.NMPCPolicy] (``env``) around it, fed the measured state (the
  env's velocity estimates), the registry's ``"nmpc-alone-washout"``;
- [`nmpc.observed`][]: [`ObservedNMPCPolicy`][nmpc.observed.ObservedNMPCPolicy], the same NMPC fed the linear
  observer's estimate near the top, as the paper ran it, the registry's ``"nmpc-alone"``;
- [`nmpc.hybrid`][]: `make_nmpc_hybrid`, the NMPC handing over to the linear
  balancer near the top, the registry's ``"nmpc"``;
- [`nmpc.robust`][]: [`make_robust_nmpc`][nmpc.robust.make_robust_nmpc], NMPC alone with the extended Kalman filter
  and the horizon shortened near the top, the registry's ``"nmpc-robust"``.
"""

from nmpc.hybrid import make_nmpc_hybrid
from nmpc.observed import ObservedNMPCPolicy
from nmpc.policy import NMPCPolicy
from nmpc.receding import equilibrium_input
from nmpc.robust import make_robust_nmpc

__all__ = ["NMPCPolicy", "ObservedNMPCPolicy", "equilibrium_input", "make_nmpc_hybrid", "make_robust_nmpc"]
