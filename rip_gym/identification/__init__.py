"""Layer 5, identification: the Appendix-B model's base parameters from recorded torques and encoder angles.

``runs`` records and reads runs (CSV, Minari); ``base`` names the base parameters and
maps them to a full parameter set; ``regressor`` writes the model linear in them;
``mistakes`` finds a log's wrong units and directions; ``fit`` estimates them
(:func:`identify`).
"""

from __future__ import annotations

import importlib
from typing import Any

#: Each name the package exports, and its module: imported when first asked for, so that
#: ``runs`` alone (``rip-gym run``'s log) does not import ``fit``'s SciPy (seconds).
_EXPORTS = {
    "BASE": "base", "base_of": "base", "params_from_base": "base",
    "ConventionWarning": "fit", "Identification": "fit", "NotExcitedWarning": "fit", "identify": "fit",
    "Run": "runs", "load_runs": "runs", "read_csv": "runs", "record": "runs", "record_minari": "runs",
    "write_csv": "runs",
}  # fmt: skip
__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name not in _EXPORTS:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{_EXPORTS[name]}"), name)


def __dir__() -> list[str]:
    return sorted([*globals(), *_EXPORTS])
