"""The plants of the experiments: the paper's rig as it is stood in for here, and its model.

*Experiment* (:func:`experiment_env`; the NMPC's Figures 3-10 and tables, every ILC
experiment): a stand-in for the paper's hardware, the same in every run (as the
paper's runs used one rig), with

- Coulomb friction, which the controllers' model leaves out;
- a fixed parameter mismatch, :data:`EXPERIMENT_MISMATCH`: pendulum mass m2 + 5 %,
  arm viscous friction Fv1 × 1.5 and arm Coulomb friction Fc1 × 1.5 against the
  ``"default"`` set that the controllers and the balancer use. The paper blames the
  fragile NMPC balancing on "modeling error ..., the relatively poor velocity
  estimation ... and poor estimate of the Coulomb friction" (Section 5.2); the
  mismatch stands for the first and the last, the sensing for the second;
- 1024-count encoders and, by default, washout velocity estimates (the paper's for
  the NMPC; its ILC runs use Euler differences, ``velocity_estimator="euler"``).

*Simulation* (:func:`simulation_env`, the paper's Figure 2): the controllers' own
analytical model, i.e. the ``"default"`` parameter set with the Coulomb friction
switched off (``Fc1 = Fc2 = 0``), ideal encoders and exact velocities. The only
differences left between plant and NMPC model are the discretization (RK4 substeps
against the NMPC's Euler map) and the zero-order hold.

Runs differ only by their seed, which draws the env's initial state (hanging,
±0.05 rad and rad/s of uniform noise).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import rip_gym

__all__ = ["EXPERIMENT_MISMATCH", "experiment_env", "experiment_params", "scaled", "simulation_env"]

#: Relative factors of the experiment plant's parameters against ``"default"``.
EXPERIMENT_MISMATCH: Mapping[str, float] = {"m2": 1.05, "Fv1": 1.5, "Fc1": 1.5}
_OBS_MODE = "angles"


def scaled(**factors: float) -> dict[str, float]:
    """Parameter overrides: the ``"default"`` parameters named in `factors`, times their factor."""
    nominal = rip_gym.get_params("default").as_dict()
    return {name: nominal[name] * factor for name, factor in factors.items()}


def experiment_params() -> dict[str, float]:
    """The experiment plant's parameter overrides: ``"default"`` × :data:`EXPERIMENT_MISMATCH`."""
    return scaled(**EXPERIMENT_MISMATCH)


def experiment_env(dt: float = 0.005, **overrides: Any) -> dict[str, Any]:
    """Env keywords of the experiment plant (see the module's docstring).

    Parameters
    ----------
    dt : float
        Control period (s).
    **overrides
        Further env keywords (e.g. ``velocity_estimator="exact"``, or ``params`` for
        another mismatch on the same rig), applied last.
    """
    return {
        "params": experiment_params(),
        "dt": dt,
        "encoder_counts": 1024,
        "velocity_estimator": "washout",
        "obs_mode": _OBS_MODE,
        **overrides,
    }


def simulation_env(dt: float = 0.005) -> dict[str, Any]:
    """Env keywords of the simulation: the controllers' model, ideal sensing."""
    return {
        "params": {"Fc1": 0.0, "Fc2": 0.0},
        "dt": dt,
        "encoder_counts": None,
        "velocity_estimator": "exact",
        "obs_mode": _OBS_MODE,
    }
