"""Layer 5, identification: the base parameters from recorded runs, in two stages, with standard errors and a fit on held-out data.

[`identify`][rip_gym.identification.fit.identify] estimates the base parameters (``rip_gym.identification.base``)
from one or more [`Run`][rip_gym.identification.runs.Run] and maps them to a full
[`PendulumParams`][rip_gym.model.params.PendulumParams] by that module's convention.

Conventions. A log may zero the pendulum elsewhere (an encoder zeroed hanging) or
stamp the torque one sample off (u[k] the torque applied up to t[k]). Before the
fit, [`identify`][rip_gym.identification.fit.identify] tries the θ2 offsets and torque shifts of
`THETA2_OFFSETS` and `TORQUE_SHIFTS`, keeps the Run convention unless
another fits far better, and warns ([`ConventionWarning`][rip_gym.identification.fit.ConventionWarning]) when it adapts the runs.
Runs in other units or directions (an encoder counting the other way, degrees,
milliseconds) it refuses, saying what to fix ([`rip_gym.identification.mistakes`][]).

Stage 1, linear. The equations of motion are linear in the base parameters
(``rip_gym.identification.regressor``): weighted least squares on the filtered
regressor, each equation weighted by its residual's spread (two passes). It is fast
and needs no starting point, but filtered accelerations of quantized angles make it
biased by several per cent (errors in the regressor), so it only starts stage 2.

Stage 2, simulation error. The data are cut into windows of ``window`` seconds; each
window's initial state (angles and rates) is free, and ``scipy.optimize.least_squares``
fits the base parameters so that the plant, simulated from those states under the
recorded torques, reproduces the measured angles. The plant is the env's own
(``rip_gym.sim.plant.plant_step_k``: RK4 with stick-slip Coulomb friction), compiled;
the Jacobian is taken by finite differences in 15 simulations (one per parameter, and
one per state component for all windows at once, since windows do not interact), and
is sparse, so the trust-region steps are solved by LSMR. Short windows keep the
problem nearly linear (a pendulum's phase error grows with time); a window of 1 s
still holds two swings.

Both stages put a weak Gaussian prior on each base parameter: centred on the
reference set's (``"default"``), with a standard deviation of its size
(``base.scales``). Data that excite a parameter outweigh that prior by far; for a
parameter they do not excite, the estimate stays near the reference, its standard
error stays near that size, and [`NotExcitedWarning`][rip_gym.identification.fit.NotExcitedWarning] says so (standard error
above `EXCITATION_TOLERANCE` of the size).

Standard errors are from the stage-2 Jacobian, with the noise level estimated from
the residual; they assume white residuals (quantization is nearly white), so they
are too small where the model is wrong.

Fit. Held-out data (the last ``holdout`` share of each run, or separate runs) are
cut into windows of `VALIDATION_WINDOW` seconds. Each is simulated freely under
the recorded torque from its initial state, which is estimated from the
`STATE_ESTIMATE` seconds before the window (a simulation fitted to the angles
there), so no sample of the window itself shapes its simulation. Per angle, fit =
100 (1 − ‖y − ŷ‖ / ‖y − ȳ‖) %, with ȳ each window's mean, the norms taken over all
windows together.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import time
import warnings
from collections.abc import Mapping, Sequence
from typing import Any

import numba
import numpy as np
import scipy.optimize
import scipy.sparse
from threadpoolctl import ThreadpoolController

from rip_gym.files import atomic_open
from rip_gym.identification import actuator as actuated
from rip_gym.identification.base import BASE, base_of, packed_of, params_from_base, scales
from rip_gym.identification.mistakes import (
    REVERSIBLE,
    check_angles,
    check_sampling,
    explains,
    negated,
    physical,
    reversed_message,
)
from rip_gym.identification.regressor import filtered_derivatives, lowpass, regressor
from rip_gym.identification.runs import Run
from rip_gym.model.dynamics import momentum_k
from rip_gym.model.params import PendulumParams, get_params
from rip_gym.sim.plant import plant_step_k

__all__ = [
    "EXCITATION_TOLERANCE",
    "VALIDATION_WINDOW",
    "ConventionWarning",
    "Identification",
    "NotExcitedWarning",
    "identify",
]

#: Defaults of [`identify`][rip_gym.identification.fit.identify]: the held-out share of each run, the derivative filter's
#: cutoff (Hz; 10 Hz passes the pendulum's 2 Hz and its harmonics and stops most of a
#: 1024-count encoder's quantization at 5 ms) and the stage-2 window (s).
DEFAULT_HOLDOUT, DEFAULT_CUTOFF, DEFAULT_WINDOW = 0.2, 10.0, 1.0
#: A base parameter whose standard error exceeds this share of its size is not excited.
EXCITATION_TOLERANCE = 0.1
#: Length (s) of the free simulations on held-out data.
VALIDATION_WINDOW = 2.0
#: Data (s) before each held-out window from which its initial state is estimated.
STATE_ESTIMATE = 0.25
#: An angle whose rms spread over the held-out windows is below this (rad), far below
#: any encoder's resolution, does not move, and has no fit.
STILL = 1e-6
#: Nominal angle noise (rad) that weighs the simulation error against the prior; the
#: quantization of a 1024-count encoder is 2π/1024/√12 = 1.8 mrad.
ANGLE_NOISE = 1e-3
#: Spread (rad, rad, rad/s, rad/s) by which the free initial states are scaled.
STATE_SCALE = np.array([0.01, 0.01, 0.5, 0.5])
#: Finite-difference step, in the scaled unknowns (parameter sizes, STATE_SCALE): small,
#: so that a step seldom flips one of the plant's stick-slip decisions (a jump that would
#: swamp the difference quotient), and far above the simulation's rounding (~1e-13).
FD_STEP = 1e-6
#: Relative change of the cost at which stage 2 stops: the cost is a sum of squares of
#: thousands of residuals of unit variance, so 1e-6 of it is far below a change of one
#: standard error in any parameter (a change of 1/2 in the cost).
FTOL = 1e-6
#: Finite-difference step of the actuator's unknowns (ACTUATOR_SCALE each): 1 µs, a step of
#: FD_STEP would move the torque's switch by 10 ns, which changes the angles by little
#: more than the simulation's rounding.
ACTUATOR_FD_STEP = 1e-4
#: Conventions a log may follow instead of the Run's: the pendulum's zero elsewhere than
#: level (an encoder zeroed hanging reads θ2 + π/2), and the torque column one sample
#: late or early (u[k] the torque applied up to t[k], not from it). Each is taken only if
#: it fits far better than the Run's: the product of the linear stage's equation errors
#: (θ2 zero), or the cost of a short simulation-error fit (timing), below
#: CONVENTION_MARGIN of the Run convention's.
THETA2_OFFSETS = (0.0, -np.pi / 2, np.pi / 2, np.pi)
TORQUE_SHIFTS = (0, 1, -1)
CONVENTION_MARGIN = 0.5
#: Windows and evaluations of the short fits that compare the torque timings: a wrong
#: timing costs 15-160 times the right one after 8 evaluations already.
TIMING_WINDOWS, TIMING_EVALUATIONS = 4, 8
#: Evaluations of stage 2 from each start of the actuator's (``_starts``) before the best goes on.
START_EVALUATIONS = 10
#: Lower bounds of the base parameters, as shares of their size: inertias and gravity
#: stay positive, frictions non-negative; a spring may push (the fit of a rig without one
#: scatters about 0).
_LOWER = np.array([1e-3, 1e-3, -np.inf, -np.inf, -np.inf, 1e-3, 1e-3, 0.0, 0.0, 0.0, 0.0, -np.inf, -np.inf])


class ConventionWarning(UserWarning):
    """The runs fit far better under another θ2 zero or torque timing; identify adapted them."""


class NotExcitedWarning(UserWarning):
    """The data do not determine a base parameter; it stays near the reference's value."""


@dataclasses.dataclass(frozen=True)
class ValidationWindow:
    """One held-out window: times (L,), torques (L,), measured and simulated angles (L, 2)."""

    run: str
    t: np.ndarray
    u: np.ndarray
    measured: np.ndarray
    simulated: np.ndarray


@dataclasses.dataclass(frozen=True)
class Identification:
    """The result of [`identify`][rip_gym.identification.fit.identify].

    Attributes
    ----------
    params : PendulumParams
        The full set, by the convention of ``rip_gym.identification.base``.
    std : dict
        Standard error of each field of ``params``; None for the fields the convention
        copies from the reference (``CONVENTION_FIELDS``, and I22_2 unless it had to be
        raised), which no data determine.
    base, base_std : dict
        The base parameters (``BASE``) and their standard errors.
    linear : dict
        The stage-1 (linear least squares) estimates of the base parameters.
    not_excited : tuple of str
        Base parameters the data do not determine.
    fit : dict
        ``theta1``, ``theta2``: fit (%) on held-out windows (None without held-out
        data); ``windows``, ``window_s``; ``residual_rad``: the stage-2 residual's rms
        per angle (None without stage 2); ``theta2_offset``, ``torque_shift``: the
        conventions the runs were found to follow (0 and 0 for a Run's); ``refined``;
        ``time_s``, the wall time of the whole fit.
    validation : tuple of ValidationWindow
        The held-out windows, measured and re-simulated.
    reference : PendulumParams
        The set that sized the prior and supplied the convention's fields.
    actuator : ActuatorFit or None
        The actuator's delay and lag, if asked for (``identify(actuator=True)``).
    """

    params: PendulumParams
    std: dict[str, float | None]
    base: dict[str, float]
    base_std: dict[str, float]
    linear: dict[str, float]
    not_excited: tuple[str, ...]
    fit: dict[str, Any]
    validation: tuple[ValidationWindow, ...]
    reference: PendulumParams
    actuator: actuated.ActuatorFit | None = None

    def to_json(self) -> dict[str, Any]:
        """``{"params", "std", "base", "base_std", "fit"}``, with PendulumParams field names;
        with an actuator fitted, also its ``"actuator"`` and ``"actuator_std"`` sections
        (``rip_gym.model.actuator``) and ``"actuator_correlation"``."""
        data = {
            "params": self.params.as_dict(),
            "std": self.std,
            "base": self.base,
            "base_std": self.base_std,
            "fit": self.fit,
        }
        if self.actuator is not None:
            data.update(actuator=self.actuator.section(), actuator_std=self.actuator.section_std(),
                        actuator_correlation=self.actuator.correlation)  # fmt: skip
        return data

    def save(self, path: str | pathlib.Path, params_only: bool = False) -> pathlib.Path:
        """Write [`to_json`][rip_gym.identification.fit.Identification.to_json] (or only its ``"params"`` and ``"std"``, and the
        actuator's sections if fitted) to `path`, atomically; ``params=PATH`` loads either, and
        ``actuator=PATH`` the actuator."""
        data = self.to_json()
        if params_only:
            data = {key: data[key] for key in ("params", "std", "actuator", "actuator_std") if key in data}
        path = pathlib.Path(path)
        with atomic_open(path) as fh:
            fh.write((json.dumps(data, indent=2) + "\n").encode())
        return path


@dataclasses.dataclass
class _Prepared:
    """A run with its filtered angles, rates and accelerations (n, 2), the samples
    [0, fit_stop) to fit and [val_start, n) to validate on."""

    run: Run
    theta: np.ndarray
    rate: np.ndarray
    accel: np.ndarray
    fit_stop: int
    val_start: int


#: Stack level of identify's caller for its warnings: identify, then the wrapper that
#: limits the BLAS threads.
_CALLER = 3


# The fit's arrays are small (at most some 10^5 numbers): BLAS threads gain nothing on
# them, and while another process holds a core, OpenBLAS's spin-waiting threads made each
# dot product inside LSMR up to 1000 times slower (a 1 s fit took 20 s). One thread.
@ThreadpoolController().wrap(limits=1, user_api="blas")
def identify(
    runs: Sequence[Run],
    holdout: float | Sequence[Run] = DEFAULT_HOLDOUT,
    *,
    reference: str | PendulumParams | Mapping[str, float] = "default",
    cutoff: float = DEFAULT_CUTOFF,
    window: float = DEFAULT_WINDOW,
    substeps: int = 2,
    refine: bool = True,
    actuator: bool = False,
) -> Identification:
    """Estimate the base parameters from `runs` and map them to a parameter set.

    Parameters
    ----------
    runs : sequence of Run
        Recorded runs (angles and applied torque).
    holdout : float or sequence of Run
        The share of each run, at its end, held out of the fit to measure it (0 for
        none), or separate runs to measure it on (then all of `runs` are fitted).
    reference : preset name, PendulumParams or mapping
        Centre and size of the prior, and the fields the convention keeps.
    cutoff : float
        Cutoff (Hz) of the derivative filter of stage 1.
    window : float
        Length (s) of stage 2's simulation windows.
    substeps : int
        RK4 steps per sample of the simulated plant.
    refine : bool
        Run stage 2 (False: the linear estimate only).
    actuator : bool
        Fit the actuator too: the runs' ``u`` is then the command, which reaches the plant
        through a delay and a lag (``rip_gym.identification.actuator``), fitted beside the
        base parameters in stage 2, started from the linear stage's best on a grid
        (`START_DELAYS` × `START_LAGS`) and along the sum it gives (``_starts``). The
        torque one sample early (``TORQUE_SHIFTS``' −1) is a delay then, not a convention.

    Returns
    -------
    Identification

    Raises
    ------
    ValueError
        For no runs, a holdout outside [0, 1), a cutoff at or above the Nyquist
        frequency, a window or substeps that are not positive, runs too short for a
        window, base parameters that no physical set has (see ``params_from_base``), or
        an actuator asked of the linear stage alone or of runs sampled at different periods.
    """
    started = time.perf_counter()
    if isinstance(substeps, bool) or not isinstance(substeps, int) or substeps < 1:
        raise ValueError(f"substeps must be a positive integer, got {substeps!r}")
    if not window > 0:
        raise ValueError(f"window must be a positive number of seconds, got {window!r}")
    runs, holdout = _checked(runs, holdout)
    logs = runs if _is_share(holdout) else runs + holdout
    if actuator:
        _check_actuator_fit(logs, refine)
    check_sampling(logs, cutoff)
    check_angles(logs)
    ref = get_params(reference)
    prior, size = base_of(ref), scales(ref)
    shifts = tuple(s for s in TORQUE_SHIFTS if s >= 0) if actuator else TORQUE_SHIFTS
    offset, shift = _conventions(runs, holdout, cutoff, prior, size, window, substeps, shifts)
    runs = [_aligned(r, shift, offset) for r in runs]
    holdout = holdout if _is_share(holdout) else [_aligned(r, shift, offset) for r in holdout]
    fitted, validated = _split(runs, holdout, cutoff)
    beta, cov, _ = _linear_stage(fitted, cutoff, prior, size)
    beta = linear = np.maximum(beta, _LOWER * size)
    residual = start = fitted_actuator = None
    if actuator:
        beta, start = _actuator_start(fitted, cutoff, prior, size)
    if refine:
        estimate, cov, residual = _refine(
            *(SimulationError(fitted, beta, prior, size, window, substeps, actuator=s) for s in _starts(start))
        )
        beta = estimate[: len(BASE)]
        if actuator:
            fitted_actuator = _actuator_result(estimate[len(BASE) :], cov[len(BASE) :, len(BASE) :])
            cov = cov[: len(BASE), : len(BASE)]
    base_std = np.sqrt(np.diag(cov))
    not_excited = tuple(name for name, s, z in zip(BASE, base_std, size) if s > EXCITATION_TOLERANCE * z)
    for name in not_excited:
        i = BASE.index(name)
        warnings.warn(
            f"the data do not excite {name}: its standard error {base_std[i]:.3g} is more than "
            f"{EXCITATION_TOLERANCE:.0%} of its size {size[i]:.3g}; it stays near the reference's {prior[i]:.4g}",
            NotExcitedWarning,
            stacklevel=_CALLER,
        )
    params = params_from_base(beta, ref)
    delay_lag = None if fitted_actuator is None else fitted_actuator.delay_lag
    windows = tuple(_validate(validated, packed_of(beta), substeps, delay_lag, beta[BASE.index("tau1")]))
    fit = {
        **_fit_percent(windows),
        "windows": len(windows),
        "window_s": VALIDATION_WINDOW,
        "residual_rad": None if residual is None else [float(r) for r in residual],
        "theta2_offset": offset,
        "torque_shift": shift,
        "refined": refine,
        "time_s": time.perf_counter() - started,
    }
    return Identification(
        params=params,
        std=_field_std(beta, cov, ref),
        base=dict(zip(BASE, map(float, beta))),
        base_std=dict(zip(BASE, map(float, base_std))),
        linear=dict(zip(BASE, map(float, linear))),
        not_excited=not_excited,
        fit=fit,
        validation=windows,
        reference=ref,
        actuator=fitted_actuator,
    )


def _check_actuator_fit(logs: Sequence[Run], refine: bool) -> None:
    """Raise ValueError unless the actuator can be fitted: by stage 2, on one sampling period."""
    if not refine:
        raise ValueError("the actuator is fitted by stage 2, the simulation error: actuator=True needs refine=True "
                         "(on the command line, --actuator without --linear)")  # fmt: skip
    periods = sorted({round(r.dt, 12) for r in logs})
    if len(periods) > 1:
        raise ValueError(f"the actuator is fitted on runs of one sampling period; these have {periods} s")


def _actuator_start(
    fitted: Sequence[_Prepared], cutoff: float, prior: np.ndarray, size: np.ndarray
) -> tuple[np.ndarray, tuple[float, float]]:
    """Stage 1 through the actuator: the base parameters and the (delay, lag) of the grid
    `START_DELAYS` × `START_LAGS` whose applied torque fits the arm's equation best."""
    dt = fitted[0].run.dt
    best = (np.inf, None, None)
    for delay in actuated.START_DELAYS:
        for lag in actuated.START_LAGS:
            through = [dataclasses.replace(p, run=dataclasses.replace(
                p.run, u=actuated.applied_torque(p.run.u, dt, delay, lag)[1])) for p in fitted]  # fmt: skip
            beta, _, sigma = _linear_stage(through, cutoff, prior, size)
            if sigma[0] < best[0]:
                best = (sigma[0], beta, (float(delay), float(lag)))
    return np.maximum(best[1], _LOWER * size), best[2]


def _starts(start: tuple[float, float] | None) -> list[tuple[float, float] | None]:
    """The starts of stage 2: the linear stage's actuator, and its sum S = delay + lag as a
    delay, as a lag and as half of each.

    The simulation error of a rig with Coulomb friction has ripples along the direction in
    which delay trades for lag (a stick or a slip flips with the timing), in which a start
    from the wrong side stops: the linear stage's start for a 20 ms delay, no lag, (15,
    10) ms, stopped at (16.6, 3.5) ms; its lag folded into the delay, at (20.0, 0.0) ms.
    Each start runs `START_EVALUATIONS`, the least-cost one on to the end."""
    if start is None:
        return [start]
    total = start[0] + start[1]
    starts = [start, (total, 0.0), (0.0, total), (total / 2, total / 2)]
    return [s for k, s in enumerate(starts) if s not in starts[:k]]


def _actuator_result(estimate: np.ndarray, cov: np.ndarray) -> actuated.ActuatorFit:
    """The fitted actuator from stage 2's (delay, lag) and their covariance; warns if the
    data do not tell the two apart."""
    std = np.sqrt(np.maximum(np.diag(cov), 0.0))
    correlation = float(cov[0, 1] / (std[0] * std[1])) if std[0] > 0 and std[1] > 0 else 0.0
    fit = actuated.ActuatorFit(float(estimate[0]), float(estimate[1]), float(std[0]), float(std[1]), correlation)
    if not fit.told_apart:
        warnings.warn(
            f"the data do not tell the actuator's delay from its lag: their standard errors are "
            f"{1e3 * fit.delay_std:.2g} and {1e3 * fit.lag_std:.2g} ms (above {1e3 * actuated.INDISTINCT:g} ms), their "
            f"correlation {correlation:+.3f}; their sum, {1e3 * (fit.delay + fit.lag):.2f} ± {1e3 * fit.total_std:.2g} ms, "
            "is determined; commands faster than 1/(2π lag) tell them apart",
            NotExcitedWarning,
            stacklevel=_CALLER + 1,
        )
    return fit


def _checked(runs: Sequence[Run], holdout: float | Sequence[Run]) -> tuple[list[Run], float | list[Run]]:
    """The runs, and the held-out share or runs, as lists, or a ValueError."""
    runs = list(runs)
    if not runs or not all(isinstance(r, Run) for r in runs):
        raise ValueError("identify needs one or more Run records")
    if _is_share(holdout):
        if not 0 <= holdout < 1:
            raise ValueError(
                f"holdout must be a share in [0, 1) of each run, or a list of runs, got {holdout!r}"
            )
        return runs, float(holdout)
    held = list(holdout)
    if not all(isinstance(r, Run) for r in held):
        raise ValueError("holdout must be a share in [0, 1) of each run, or a list of Run records")
    return runs, held


def _split(
    runs: list[Run], holdout: float | list[Run], cutoff: float
) -> tuple[list[_Prepared], list[_Prepared]]:
    """The prepared runs to fit and to validate on (inputs as `_checked` returns them)."""
    if _is_share(holdout):
        prepared = [
            _prepare(r, cutoff, max(len(r) - round(holdout * len(r)), round(STATE_ESTIMATE / r.dt)))
            for r in runs
        ]
        return prepared, [p for p in prepared if p.val_start < len(p.run)]
    return [_prepare(r, cutoff, len(r)) for r in runs], [
        _prepare(r, cutoff, round(STATE_ESTIMATE / r.dt)) for r in holdout
    ]


def _is_share(holdout: Any) -> bool:
    return isinstance(holdout, (int, float)) and not isinstance(holdout, bool)


def _aligned(run: Run, shift: int, offset: float) -> Run:
    """The run with θ2 + offset and u[k] replaced by u[k + shift] (the end that has no
    such torque repeats its last one)."""
    if shift == 0 and offset == 0.0:
        return run
    u = np.roll(run.u, -shift)
    if shift > 0:
        u[-shift:] = run.u[-1]
    elif shift < 0:
        u[:-shift] = run.u[0]
    return dataclasses.replace(run, u=u, theta2=run.theta2 + offset)


def _conventions(
    runs: list[Run],
    holdout: float | list[Run],
    cutoff: float,
    prior: np.ndarray,
    size: np.ndarray,
    window: float,
    substeps: int,
    shifts: Sequence[int] = TORQUE_SHIFTS,
) -> tuple[float, int]:
    """The θ2 offset and torque shift (of `shifts`) that the runs follow (see
    THETA2_OFFSETS), warning of any other than (0, 0)."""
    share = holdout if _is_share(holdout) else 0.0

    def prepared(shift: int, offset: float) -> list[_Prepared]:
        return _split([_aligned(r, shift, offset) for r in runs], share, cutoff)[0]

    def linear_error(offset: float) -> float:
        # θ2 + π fits as well with the signs of mgl and the coupling flipped: the signs decide.
        beta, _, sigma = _linear_stage(prepared(0, offset), cutoff, prior, size)
        return float(np.prod(sigma)) if physical(beta) else np.inf

    def timing_cost(shift: int, offset: float) -> float:
        fitted = prepared(shift, offset)
        beta = _linear_stage(fitted, cutoff, prior, size)[0]
        problem = SimulationError(fitted, beta, prior, size, window, substeps, TIMING_WINDOWS)
        return _solve(problem, TIMING_EVALUATIONS).cost

    errors = {offset: linear_error(offset) for offset in THETA2_OFFSETS}
    if not any(np.isfinite(list(errors.values()))):
        _refuse_if_reversed(runs, share, cutoff, prior, size)
    offset = _other_if_far_better(THETA2_OFFSETS, errors.__getitem__)
    shift = _other_if_far_better(shifts, lambda shift: timing_cost(shift, offset))
    if offset:
        warnings.warn(
            f"θ2 fits far better shifted by {offset:+.4f} rad: the runs' pendulum zero seems not to be the "
            "model's (θ2 = -π/2 hanging, +π/2 upright); identify adds the shift to θ2",
            ConventionWarning,
            stacklevel=_CALLER + 1,
        )
    if shift:
        warnings.warn(
            f"the torque fits far better {abs(shift)} sample {'later' if shift > 0 else 'earlier'}: u[k] seems "
            f"to be the torque applied from t[k{-shift:+d}], not from t[k]; identify shifts it",
            ConventionWarning,
            stacklevel=_CALLER + 1,
        )
    return offset, shift


def _refuse_if_reversed(
    runs: list[Run], share: float, cutoff: float, prior: np.ndarray, size: np.ndarray
) -> None:
    """Raise ValueError naming the column (`REVERSIBLE`) whose negation makes the
    runs fit a physical rig under some θ2 zero, and explain the torque, if one does."""
    for column in REVERSIBLE:
        for offset in THETA2_OFFSETS:
            flipped = [_aligned(negated(r, column), 0, offset) for r in runs]
            beta, _, sigma = _linear_stage(_split(flipped, share, cutoff)[0], cutoff, prior, size)
            if physical(beta) and explains(sigma, runs, cutoff):
                as_logged = _linear_stage(_split(runs, share, cutoff)[0], cutoff, prior, size)[0]
                raise ValueError(reversed_message(column, as_logged))


def _other_if_far_better(candidates: Sequence[Any], cost: Any) -> Any:
    """The first candidate (the Run convention), unless another costs less than
    CONVENTION_MARGIN of it."""
    costs = [cost(c) for c in candidates]
    best = int(np.argmin(costs))
    return candidates[best] if costs[best] < CONVENTION_MARGIN * costs[0] else candidates[0]


def _edge(dt: float, cutoff: float) -> int:
    """Samples at each end of a record where the zero-phase filter is unreliable: two
    periods of the cutoff."""
    return round(2.0 / (cutoff * dt))


def _prepare(run: Run, cutoff: float, split: int) -> _Prepared:
    theta, rate, accel = filtered_derivatives(run.angles, run.dt, cutoff)
    return _Prepared(run, theta, rate, accel, fit_stop=split, val_start=split)


def _linear_stage(
    prepared: Sequence[_Prepared], cutoff: float, prior: np.ndarray, size: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Stage 1: the base parameters, their covariance and each equation's error (rms, N·m)
    by weighted, regularized least squares."""
    arm, pendulum, torque = [], [], []
    for p in prepared:
        rows = np.column_stack([*regressor(p.theta, p.rate, p.accel), p.run.u])
        edge = _edge(p.run.dt, cutoff)
        rows = lowpass(rows, p.run.dt, cutoff)[edge : p.fit_stop - edge]
        n = len(BASE)
        arm.append(rows[:, :n])
        pendulum.append(rows[:, n : 2 * n])
        torque.append(rows[:, 2 * n])
    if sum(len(a) for a in arm) < len(BASE):
        raise ValueError(
            f"too few samples to fit: each run needs more than {2 * _edge(prepared[0].run.dt, cutoff)}"
        )
    # In the scaled unknowns z = (β − prior)/size the prior is the identity.
    a1, a2 = np.concatenate(arm) * size, np.concatenate(pendulum) * size
    y1 = np.concatenate(torque) - a1 @ (prior / size)
    y2 = -a2 @ (prior / size)
    sigma = np.array([1e-3, 1e-3])  # N·m, a first guess of each equation's error
    for _ in range(2):
        information = a1.T @ a1 / sigma[0] ** 2 + a2.T @ a2 / sigma[1] ** 2 + np.eye(len(BASE))
        z = np.linalg.solve(information, a1.T @ y1 / sigma[0] ** 2 + a2.T @ y2 / sigma[1] ** 2)
        sigma = np.maximum(
            [np.sqrt(np.mean((y1 - a1 @ z) ** 2)), np.sqrt(np.mean((y2 - a2 @ z) ** 2))], 1e-12
        )
    information = a1.T @ a1 / sigma[0] ** 2 + a2.T @ a2 / sigma[1] ** 2 + np.eye(len(BASE))
    return prior + z * size, np.linalg.inv(information) * np.outer(size, size), sigma


@numba.njit(cache=True)
def _simulate_windows_k(k, x0, u, starts, length, dt, substeps, out):
    """out[w, j] = (θ1, θ2) j samples after starts[w], from the state x0[w] = (θ1, θ2,
    θ̇1, θ̇2) at starts[w], under the torques u[starts[w] + j] (each held for dt[w])."""
    x = np.empty(4)
    tmp = np.empty(4)
    for w in range(starts.shape[0]):
        x[0], x[1] = x0[w, 0], x0[w, 1]
        x[2], x[3] = momentum_k(k, x0[w, 1], x0[w, 2], x0[w, 3])
        for j in range(length):
            out[w, j, 0], out[w, j, 1] = x[0], x[1]
            if j + 1 < length:
                plant_step_k(k, x, u[starts[w] + j], dt[w], substeps, tmp)


@dataclasses.dataclass
class _Windows:
    """Windows of `length` samples over the concatenated torques `u` of several runs; each
    window's run begins at the sample `first` of `u`."""

    u: np.ndarray
    starts: np.ndarray
    first: np.ndarray
    dt: np.ndarray
    x0: np.ndarray
    measured: np.ndarray
    length: int

    def simulate(
        self, k: np.ndarray, x0: np.ndarray, substeps: int, actuator: tuple[float, float] | None = None
    ) -> np.ndarray:
        """The windows' angles from the states x0; `u` the applied torques, or, given an
        actuator (delay, lag in s), the commands that pass it."""
        if actuator is not None and len(self.starts):
            return actuated.simulate_windows(k, x0, self.u, self.starts, self.first, self.length,
                                             float(self.dt[0]), substeps, *actuator)  # fmt: skip
        out = np.empty((len(self.starts), self.length, 2))
        _simulate_windows_k(k, x0, self.u, self.starts, self.length, self.dt, substeps, out)
        return out

    def biased(self, torque: float) -> _Windows:
        """The windows with `torque` (N·m) added to every sample's: the arm's constant torque τ1."""
        return dataclasses.replace(self, u=self.u + torque)

    def subset(self, windows: slice, length: int | None = None) -> _Windows:
        """The windows of the slice, their first `length` samples (all if None)."""
        length = self.length if length is None else length
        return dataclasses.replace(self, starts=self.starts[windows], first=self.first[windows], dt=self.dt[windows],
                                   x0=self.x0[windows], measured=self.measured[windows, :length],
                                   length=length)  # fmt: skip


def _windows_over(
    prepared: Sequence[_Prepared],
    spans: Sequence[tuple[int, int]],
    seconds: float,
    stride: float | None = None,
) -> _Windows:
    """Windows of `seconds`, one every `stride` seconds (default: back to back), within
    the samples [lo, hi) of each prepared run."""
    dt = prepared[0].run.dt if prepared else 1.0
    length, step = round(seconds / dt), round((stride or seconds) / dt)
    us, starts, first, dts, x0, measured, offset = [], [], [], [], [], [], 0
    for p, (lo, hi) in zip(prepared, spans):
        for s in range(lo, hi - length + 1, step):
            starts.append(offset + s)
            first.append(offset)
            dts.append(p.run.dt)
            x0.append(np.concatenate([p.theta[s], p.rate[s]]))
            measured.append(p.run.angles[s : s + length])
        us.append(p.run.u)
        offset += len(p.run)
    return _Windows(
        u=np.concatenate(us) if us else np.zeros(0),
        starts=np.array(starts, dtype=np.int64),
        first=np.array(first, dtype=np.int64),
        dt=np.array(dts),
        x0=np.array(x0).reshape(-1, 4),
        measured=np.array(measured).reshape(-1, length, 2),
        length=length,
    )


class SimulationError:
    """Stage 2's least-squares problem: the angle error of windows simulated with free
    initial states, and the prior.

    The unknowns are scaled, z = ((β − prior)/size, then, given a start `actuator` (delay,
    lag in s), the actuator's (delay, lag)/ACTUATOR_SCALE, then (x0 − x0_data)/STATE_SCALE
    of each window); the residual is the angle error over ANGLE_NOISE, then the prior's
    z_β (the actuator has none). ``z0`` starts from the stage-1 estimate `beta0`,
    ``lower`` bounds z. Only the first `windows` windows are fitted, if given.
    """

    def __init__(
        self,
        prepared: Sequence[_Prepared],
        beta0: np.ndarray,
        prior: np.ndarray,
        size: np.ndarray,
        window: float,
        substeps: int,
        windows: int | None = None,
        actuator: tuple[float, float] | None = None,
    ) -> None:
        self.win = _windows_over(prepared, [(0, p.fit_stop) for p in prepared], window).subset(slice(windows))
        if len(self.win.starts) == 0:
            raise ValueError(f"runs are too short for a single stage-2 window of {window:g} s")
        self.prior, self.size, self.substeps, self.nb = prior, size, substeps, len(BASE)
        self.na = 0 if actuator is None else 2
        self.lower = np.concatenate(
            [(_LOWER * size - prior) / size, np.zeros(self.na), np.full(4 * len(self.win.starts), -np.inf)]
        )
        start = np.maximum((beta0 - prior) / size, self.lower[: self.nb] + 1e-9)
        self.z0 = np.concatenate([start, np.array(actuator or ()) / actuated.ACTUATOR_SCALE,
                                  np.zeros(4 * len(self.win.starts))])  # fmt: skip

    def unpack(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, tuple[float, float] | None, _Windows]:
        """Packed coefficients, initial states (windows, 4), actuator (delay, lag in s, or None)
        and the windows under the arm's constant torque τ1 of the unknowns z."""
        nb, free = self.nb, self.nb + self.na
        beta = self.prior + z[:nb] * self.size
        actuator = tuple(np.maximum(z[nb:free], 0.0) * actuated.ACTUATOR_SCALE) if self.na else None
        win = self.win.biased(beta[BASE.index("tau1")])
        return packed_of(beta), self.win.x0 + z[free:].reshape(-1, 4) * STATE_SCALE, actuator, win

    def simulate(self, z: np.ndarray) -> np.ndarray:
        """The windows' angles under the unknowns z."""
        k, x0, actuator, win = self.unpack(z)
        return win.simulate(k, x0, self.substeps, actuator)

    def residuals(self, z: np.ndarray) -> np.ndarray:
        error = (self.simulate(z) - self.win.measured) / ANGLE_NOISE
        return np.concatenate([error.ravel(), z[: self.nb]])

    def jacobian(self, z: np.ndarray) -> scipy.sparse.csr_matrix:
        """By forward differences: one simulation per parameter (and actuator unknown), one
        per state component (all windows at once)."""
        k, x0, actuator, win = self.unpack(z)
        base = win.simulate(k, x0, self.substeps, actuator)
        params, states = [], []
        for j in range(self.nb + self.na):
            moved = z.copy()
            moved[j] += FD_STEP if j < self.nb else ACTUATOR_FD_STEP
            # An actuator's step is larger (see ACTUATOR_FD_STEP); scaled to FD_STEP's.
            params.append((self.simulate(moved) - base) * (1.0 if j < self.nb else FD_STEP / ACTUATOR_FD_STEP))
        for c in range(4):
            moved = x0.copy()
            moved[:, c] += FD_STEP * STATE_SCALE[c]
            states.append(win.simulate(k, moved, self.substeps, actuator) - base)
        return _sparse_jacobian(np.stack(params, -1), np.stack(states, -1), FD_STEP * ANGLE_NOISE, self.nb)


def _refine(*problems: SimulationError) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Stage 2: minimize the simulation error (from each start of `problems`, keeping the least).

    Returns the base parameters, then the actuator's (delay, lag in s) if the problem fits
    it; their covariance (the initial states marginalized out); and the rms residual per
    angle (rad).
    """
    problem, result = min(((p, _solve(p, START_EVALUATIONS if len(problems) > 1 else None)) for p in problems),
                          key=lambda pair: pair[1].cost)  # fmt: skip
    if len(problems) > 1:
        problem.z0 = result.x
        result = _solve(problem)
    nb, free = problem.nb, problem.nb + problem.na
    if result.status <= 0:
        warnings.warn(f"stage 2 did not converge: {result.message}", RuntimeWarning, stacklevel=_CALLER + 1)
    error = result.fun[:-nb].reshape(-1, problem.win.length, 2) * ANGLE_NOISE
    # Fisher information with the noise level estimated from the residual (the prior keeps unit weight).
    data_jac = result.jac[:-nb] * (ANGLE_NOISE / np.sqrt(np.mean(error**2)))
    information = (data_jac.T @ data_jac).toarray()
    information[:nb, :nb] += np.eye(nb)
    cov_z = np.linalg.inv(information)[:free, :free]
    scale = np.concatenate([problem.size, np.full(problem.na, actuated.ACTUATOR_SCALE)])
    estimate = np.concatenate([problem.prior + result.x[:nb] * problem.size,
                               result.x[nb:free] * actuated.ACTUATOR_SCALE])  # fmt: skip
    return estimate, cov_z * np.outer(scale, scale), np.sqrt(np.mean(error**2, axis=(0, 1)))


def _solve(problem: SimulationError, evaluations: int | None = None) -> scipy.optimize.OptimizeResult:
    # lsmr on the sparse Jacobian (each window's states touch only its rows), solved to
    # full accuracy: the dense SVD of 'exact' is slow when another process holds a core,
    # and lsmr's default loose tolerances cost hundreds of iterations.
    return scipy.optimize.least_squares(
        problem.residuals, problem.z0, jac=problem.jacobian, bounds=(problem.lower, np.inf), method="trf",
        x_scale=1.0, ftol=FTOL, tr_solver="lsmr", tr_options={"atol": 1e-12, "btol": 1e-12, "regularize": False},
        max_nfev=evaluations,
    )  # fmt: skip


def _sparse_jacobian(params: np.ndarray, states: np.ndarray, step: float, priors: int) -> scipy.sparse.csr_matrix:
    """The Jacobian of the residual from the simulated changes (windows, L, 2, ·) of a
    step in each parameter and in one state component of all windows at once: a dense
    block for the parameters, one diagonal block per window for its states, and the
    prior's identity below, on the first `priors` parameters."""
    nw, nb = params.shape[0], params.shape[-1]
    rows_per_window = params.shape[1] * params.shape[2]
    rows = nw * rows_per_window
    state_rows = np.repeat(np.arange(rows).reshape(nw, rows_per_window, 1), 4, axis=2)
    state_cols = np.broadcast_to(nb + 4 * np.arange(nw)[:, None, None] + np.arange(4), state_rows.shape)
    values = np.concatenate([params.ravel() / step, states.ravel() / step, np.ones(priors)])
    row = np.concatenate([np.repeat(np.arange(rows), nb), state_rows.ravel(), rows + np.arange(priors)])
    col = np.concatenate([np.tile(np.arange(nb), rows), state_cols.ravel(), np.arange(priors)])
    return scipy.sparse.csr_matrix((values, (row, col)), shape=(rows + priors, nb + 4 * nw))


def _validate(
    prepared: Sequence[_Prepared], k: np.ndarray, substeps: int, actuator: tuple[float, float] | None = None,
    torque: float = 0.0,
) -> list[ValidationWindow]:
    """Free simulations of the held-out windows (through the `actuator`, if given, with the arm's
    constant torque `torque`), each from the state at its start as estimated from the
    STATE_ESTIMATE seconds before it."""
    out = []
    for p in prepared:
        lead, length = round(STATE_ESTIMATE / p.run.dt), round(VALIDATION_WINDOW / p.run.dt)
        win = _windows_over([p], [(p.val_start - lead, len(p.run))], STATE_ESTIMATE + VALIDATION_WINDOW,
                            stride=VALIDATION_WINDOW).biased(torque)  # fmt: skip
        simulated = win.simulate(k, _past_states(win, lead, k, substeps, actuator), substeps, actuator)
        for i, s in enumerate(win.starts + lead):
            sl = slice(s, s + length)
            out.append(
                ValidationWindow(
                    p.run.name, p.run.t[sl], p.run.u[sl], win.measured[i, lead:], simulated[i, lead:]
                )
            )
    return out


def _past_states(
    win: _Windows, lead: int, k: np.ndarray, substeps: int, actuator: tuple[float, float] | None
) -> np.ndarray:
    """Each window's initial state, fitted so that its first `lead` steps match the
    measured angles (from the filtered state as a start)."""
    states = win.x0.copy()
    for i in range(len(states)):
        head = win.subset(slice(i, i + 1), lead + 1)

        def error(z: np.ndarray, head: _Windows = head, i: int = i) -> np.ndarray:
            x0 = (win.x0[i] + z * STATE_SCALE)[None]
            return (head.simulate(k, x0, substeps, actuator) - head.measured).ravel()

        states[i] += scipy.optimize.least_squares(error, np.zeros(4), method="lm").x * STATE_SCALE
    return states


def _fit_percent(windows: Sequence[ValidationWindow]) -> dict[str, float | None]:
    """Fit (%) per angle over all windows; None if there are none or the angle does not
    move (an rms spread below `STILL`)."""
    if not windows:
        return {"theta1": None, "theta2": None}
    error = sum(np.sum((w.measured - w.simulated) ** 2, axis=0) for w in windows)
    spread = sum(np.sum((w.measured - w.measured.mean(axis=0)) ** 2, axis=0) for w in windows)
    samples = sum(len(w.t) for w in windows)
    return {
        name: (float(100.0 * (1.0 - np.sqrt(e / s))) if s > samples * STILL**2 else None)
        for name, e, s in zip(("theta1", "theta2"), error, spread)
    }


def _field_std(beta: np.ndarray, cov: np.ndarray, reference: PendulumParams) -> dict[str, float | None]:
    """Standard errors of the parameter set's fields, by the delta method through the convention."""
    names = PendulumParams.field_names()
    center = np.array([getattr(params_from_base(beta, reference), n) for n in names])
    jac = np.empty((len(names), len(BASE)))
    for j in range(len(BASE)):
        step = 1e-6 * max(abs(beta[j]), np.sqrt(cov[j, j]), 1e-12)
        moved = beta.copy()
        moved[j] += step
        jac[:, j] = (
            np.array([getattr(params_from_base(moved, reference), n) for n in names]) - center
        ) / step
    std = np.sqrt(np.maximum(np.einsum("ij,jk,ik->i", jac, cov, jac), 0.0))
    # A field that no base parameter moves (those the convention keeps) has no standard error.
    return {n: float(s) if np.any(row) else None for n, s, row in zip(names, std, jac)}
