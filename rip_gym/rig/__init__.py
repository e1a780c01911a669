"""Layer 3: real rigs behind the env's interface: the device protocol, the emulated rig, the devices.

``protocol`` is the binary frame format a board's firmware speaks; ``emulator`` an emulated
rig that speaks it over a socket; ``device`` the host's side of it and the device plugins;
``env`` the Gymnasium env of a rig.
"""
