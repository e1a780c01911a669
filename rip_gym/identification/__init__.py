"""Layer 5, identification: the Appendix-B model's base parameters from recorded torques and encoder angles.

``runs`` records and reads runs (CSV, Minari); ``base`` names the base parameters and
maps them to a full parameter set; ``regressor`` writes the model linear in them;
``mistakes`` finds a log's wrong units and directions; ``fit`` estimates them
(:func:`identify`).
"""

from rip_gym.identification.base import BASE, base_of, params_from_base
from rip_gym.identification.fit import ConventionWarning, Identification, NotExcitedWarning, identify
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
