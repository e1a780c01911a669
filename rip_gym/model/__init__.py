"""Layer 1, the model: the paper's parameters, its Hamiltonian dynamics and their discrete maps.

Nothing here knows of a simulated rig, an env or a controller; everything above shares it.
"""

from rip_gym.compiling import announce_compiling, refresh_stale_kernels

# every kernel's module imports this package first: register before anything compiles, and
# before a kernel is loaded from the cache
announce_compiling()
refresh_stale_kernels()
