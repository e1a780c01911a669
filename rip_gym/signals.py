"""Layer 0: interruption of long jobs: SIGTERM as Ctrl-C, and workers that die with their parent.

Training, learning and comparisons stop the same way on Ctrl-C and on ``kill``: their
handlers of ``KeyboardInterrupt`` write what is finished and exit; a worker process
never sees Ctrl-C (it is held while the worker starts, [`interrupts_held`][rip_gym.signals.interrupts_held], and
ignored from then on: its parent stops it) and is killed by the kernel if its parent
dies, even by SIGKILL, so that none outlives the job.
"""

from __future__ import annotations

import contextlib
import ctypes
import signal
import sys
from collections.abc import Iterator
from typing import Any

__all__ = ["interrupts_held", "sigterm_as_interrupt", "worker_process"]

_PR_SET_PDEATHSIG = 1  # <sys/prctl.h>


@contextlib.contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """A ``kill`` (SIGTERM) raises ``KeyboardInterrupt`` in the main thread, as Ctrl-C does."""

    def handler(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    try:
        previous = signal.signal(signal.SIGTERM, handler)
    except ValueError:  # not the main thread: leave signals alone
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


@contextlib.contextmanager
def interrupts_held() -> Iterator[None]:
    """Ctrl-C held back (blocked) in this thread, and in the processes it starts meanwhile.

    A worker started within inherits the block, so that a Ctrl-C while it is still
    importing prints no traceback of its own ([`worker_process`][rip_gym.signals.worker_process] then drops it);
    this process receives a Ctrl-C that came meanwhile when the block ends.
    """
    if not hasattr(signal, "pthread_sigmask"):  # Windows: nothing to hold
        yield
        return
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


def worker_process() -> None:
    """Make this process a worker: Ctrl-C is its parent's to handle, and the parent's death kills it.

    On Linux the kernel sends SIGKILL when the parent exits (``prctl(PR_SET_PDEATHSIG)``);
    elsewhere only the Ctrl-C part applies.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # drops a Ctrl-C held since the start (interrupts_held)
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
    if sys.platform.startswith("linux"):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
