"""Layer 2, the simulated rig: the plant with Coulomb friction, the sensors, and the batched simulator.

Built on [`rip_gym.model`][] only; the envs of [`rip_gym.envs`][] wrap the simulator.
"""
