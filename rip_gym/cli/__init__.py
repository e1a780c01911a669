"""Layer 7, the command line ``rip-gym``: subcommands of rip-gym's own and of installed plugins.

The top layer: nothing below imports it.
"""
