"""Layer 5, identification: the Appendix-B model's base parameters from recorded torques and encoder angles.

``runs`` records and reads runs (CSV, Minari); ``base`` names the base parameters and
maps them to a full parameter set; ``regressor`` writes the model linear in them;
``mistakes`` finds a log's wrong units and directions; ``fit`` estimates them
(`identify`).
"""

from __future__ import annotations

import importlib
from typing import Any

from rip_gym.identification.base import BASE, base_of, params_from_base
from rip_gym.identification.runs import Run, load_runs, read_csv, record, record_minari, write_csv

__all__ = [
    "BASE",
    "ConventionWarning",
    "Identification",
    "NotExcitedWarning",
    "Run",
    "base_of",
    "identify",
    "load_runs",
    "params_from_base",
    "read_csv",
    "record",
    "record_minari",
    "write_csv",
]

#: ``fit``'s names, imported when first asked for: its SciPy takes seconds to import, which
#: ``rip-gym run`` (which needs the runs' CSV writer alone) should not wait for.
_FROM_FIT = ("ConventionWarning", "Identification", "NotExcitedWarning", "identify")


def __getattr__(name: str) -> Any:
    if name not in _FROM_FIT:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.fit"), name)


def __dir__() -> list[str]:
    return sorted({*globals(), *_FROM_FIT})
