"""Layer 5, evaluation: episodes and their metrics, seeded evaluation, and comparison across scenarios.

Built on the envs and the policy registry; training and the command line use it.
"""
