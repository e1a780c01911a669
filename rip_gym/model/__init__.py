"""Layer 1, the model: the paper's parameters, its Hamiltonian dynamics and their discrete maps.

Nothing here knows of a simulated rig, an env or a controller; everything above shares it.
"""
