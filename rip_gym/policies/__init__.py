"""Layer 4: controllers as policies with stable-baselines3's ``predict`` interface.

``make_policy(name, env)`` builds one by name (``zero``, ``lqr``, ``nmpc``,
``nmpc-alone``, or a user's, after ``register_policy``).
"""

from rip_gym.policies.balancer import LQRBalancer
from rip_gym.policies.base import Policy, ZeroPolicy, env_settings, observation_to_state
from rip_gym.policies.hybrid import CaptureRegion, HybridPolicy, make_hybrid
from rip_gym.policies.registry import make_policy, policy_names, register_policy

__all__ = [
    "CaptureRegion",
    "HybridPolicy",
    "LQRBalancer",
    "Policy",
    "ZeroPolicy",
    "env_settings",
    "make_hybrid",
    "make_policy",
    "observation_to_state",
    "policy_names",
    "register_policy",
]
