"""Controllers as policies with stable-baselines3's ``predict`` interface."""

from rip_gym.policies.base import Policy, ZeroPolicy, observation_to_state

__all__ = ["Policy", "ZeroPolicy", "observation_to_state"]
