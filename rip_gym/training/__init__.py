"""Layer 6, training: stable-baselines3 baselines trained on the native vector env.

Built on the envs, the policies and evaluation (periodic evaluation of the model).
"""
