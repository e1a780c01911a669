"""What a command said on stderr, without what a cold numba cache adds to it."""

from rip_gym.compiling import NOTICE


def said_lines(err: str) -> list[str]:
    """The lines of `err` but :data:`rip_gym.compiling.NOTICE`, which a process prints at its
    first compilation: at a cold cache it lands in whichever test compiles first."""
    return [line for line in err.splitlines() if line != NOTICE]
