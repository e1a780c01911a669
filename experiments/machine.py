"""A one-line description of the machine, printed with every benchmark."""

from __future__ import annotations

import os
import platform

import numba
import numpy as np


def machine_summary() -> str:
    """CPU model, core count, Python, NumPy and numba versions."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return (
        f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, "
        f"NumPy {np.__version__}, numba {numba.__version__}"
    )
