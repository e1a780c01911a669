"""Layer 3, the environments: the Gymnasium env, its native vector env, the SB3 VecEnv, rendering.

Built on [`rip_gym.sim`][]; policies, evaluation and training build their envs here.
"""
