"""Layer 0: one line on stderr when numba compiles, which a first run does for minutes.

The kernels are compiled with ``cache=True``: the first run compiles them into numba's
cache (``__pycache__`` beside the sources, or ``$NUMBA_CACHE_DIR``), later runs load them
in seconds. With its output piped, the first run would say nothing while it compiles.
numba announces every compilation with its ``numba:compile`` event, and only a
compilation: a kernel loaded from the cache raises none, so a warm run prints nothing.
[`announce_compiling`][rip_gym.compiling.announce_compiling] (called by ``rip_gym.model``,
which every kernel's module imports) prints `NOTICE` at a process's first compilation.
"""

from __future__ import annotations

import sys
from typing import Any

__all__ = ["NOTICE", "announce_compiling"]

NOTICE = "rip-gym: compiling (first run only): numba compiles the kernels into its cache, for a minute or more"

_registered = False


def announce_compiling() -> None:
    """Print `NOTICE` on stderr at this process's first numba compilation, once."""
    global _registered
    if _registered:
        return
    from numba.core import event

    class _Notice(event.Listener):
        said = False

        def on_start(self, _event: Any) -> None:
            if not self.said:
                self.said = True
                print(NOTICE, file=sys.stderr, flush=True)

        def on_end(self, _event: Any) -> None:
            pass

    event.register("numba:compile", _Notice())
    _registered = True
