"""A one-line description of the machine, printed with every benchmark."""

from __future__ import annotations

import os
import platform
import time

import numba
import numpy as np


def machine_summary() -> str:
    """CPU model, core count, Python, NumPy and numba versions, the date and the load.

    The load average (1, 5, 15 min) says how much of the machine other jobs held.
    """
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return (
        f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, "
        f"NumPy {np.__version__}, numba {numba.__version__}; "
        f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, load average {_load()}"
    )


def _load() -> str:
    try:
        return " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:  # not on this platform
        return "unknown"
