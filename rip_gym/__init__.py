"""Layer 1: rip-gym: the rotary inverted (Furuta) pendulum of Jung & Wen (2003) as a Gymnasium benchmark.

``import rip_gym`` registers ``RotaryInvertedPendulum-v0`` (single env) with its native
vector env, so ``gym.make("RotaryInvertedPendulum-v0")`` and
``gym.make_vec("RotaryInvertedPendulum-v0", num_envs=N)`` work; without the import,
``gym.make("rip_gym:RotaryInvertedPendulum-v0")`` imports it.
"""

from gymnasium.envs.registration import register, registry

from rip_gym.model.params import PRESETS, PendulumParams, get_params

__all__ = ["ENV_ID", "PRESETS", "PendulumParams", "get_params"]
__version__ = "0.1.0"

ENV_ID = "RotaryInvertedPendulum-v0"

if ENV_ID not in registry:
    register(
        id=ENV_ID,
        entry_point="rip_gym.envs.env:RotaryInvertedPendulumEnv",
        vector_entry_point="rip_gym.envs.vector:RotaryInvertedPendulumVectorEnv",
        max_episode_steps=1000,
    )
