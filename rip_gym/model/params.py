"""Layer 1: physical parameter sets of the rotary inverted pendulum (Jung & Wen, Appendix B).

One source of truth for the model: the environment's plant, the NMPC and the ILC all
read their numbers from a [`PendulumParams`][rip_gym.model.params.PendulumParams]. Instances are immutable and
validated on construction; [`PendulumParams.replace`][rip_gym.model.params.PendulumParams.replace] makes a validated copy with
overrides, and [`get_params`][rip_gym.model.params.get_params] resolves what users pass (a preset name, a parameter
set, or a mapping of overrides of ``"default"``).

The packed form ([`PendulumParams.packed`][rip_gym.model.params.PendulumParams.packed]) is the handful of coefficients the
compiled dynamics need, so that the hot loops never touch Python objects.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
from collections.abc import Mapping
from typing import Any

import numpy as np

from rip_gym.checks import REAL, is_real

__all__ = [
    "PendulumParams",
    "PRESETS",
    "get_params",
    "PACKED_FIELDS",
    "pack",
    "geometry_errors",
    "MAX_MAGNITUDE",
    "QUBE_SERVO_2",
    "THIN_ROD_AXIAL",
    "thin_rod_params",
]

# Order of the packed coefficient vector read by the compiled kernels (dynamics.py):
#   m11 = K0 + KC cos²θ2 + KS sin²θ2 + 2 KSC sinθ2 cosθ2
#   m12 = MS sinθ2 + MC cosθ2,   m22 = M22,   gravity torque MGL cosθ2,   arm spring KS1 θ1.
PACKED_FIELDS = ("K0", "KC", "KS", "KSC", "MS", "MC", "M22", "MGL", "FV1", "FC1", "FV2", "FC2", "KS1")


@dataclasses.dataclass(frozen=True)
class PendulumParams:
    """Parameters of the Furuta pendulum, named after the paper's symbols (SI units).

    Link 1 is the driven horizontal arm, link 2 the pendulum. ``Ijk_i`` is the
    (j, k) entry of link i's inertia tensor about its centre of mass (kg·m²). Only
    ``I33_1`` of link 1 enters the inertia matrix, so the other link-1 entries of the
    paper's table are not fields. ``Fv*`` are viscous (N·m·s/rad) and ``Fc*`` Coulomb
    (N·m) friction coefficients; a negative one is a torque along the motion (DFKI's
    model criterion sweeps them). ``Ks1`` is the stiffness (N·m/rad) of a spring on the arm,
    the torque −Ks1 θ1 about the arm's zero: the pull of an encoder cable (gym-brt's
    issue #48), which the paper's rig has not (0); a negative one pushes the arm away.

    Presets (see `PRESETS`):

    ``"jung_wen_2003_printed"``
        The values exactly as printed in the paper, including ``Fv1 = 0.11409``.
    ``"default"``
        The printed values with ``Fv1 = 0.01``. The printed Fv1 equals m1 to five
        digits, a transcription error: with it, the full 0.45 N·m drives the arm to a
        top speed of (0.45 - Fc1)/Fv1 = 3.9 rad/s, whereas the paper's figures show arm
        speeds of 10-15 rad/s, which needs Fv1 <= 0.442/15 = 0.029. We take 0.01, the
        value of the NOTES' NMPC prototype that swung up in about 0.5 s; the arm's time
        constant is then about 0.3 s and its top speed 44 rad/s, so the speeds of the
        swing-up are set by the dynamics and the torque limit, as in the paper's
        figures. ``tests/test_params.py`` checks both top speeds on the simulated plant.
        The calibration study (``experiments.calibrate``, Fv1 from 0.005 to 0.05) kept
        it: NMPC + balancer captures most consistently over the paper's T × ts ranges
        at Fv1 = 0.005-0.01, and the arm's peak speed in the NMPC swing-up (4.7-5.3
        rad/s) hardly depends on Fv1.
    ``"qube-servo-2"``
        Quanser's QUBE-Servo 2 with its rotary pendulum module: two uniform thin rods of
        Quanser's published masses, lengths and viscous damping (`QUBE_SERVO_2`), each
        pivoted at one end ([`thin_rod_params`][rip_gym.model.params.thin_rod_params]).
        Its motor is driven by a voltage: the back-EMF's damping is the drive's
        (``motor=`` of the env, [`rip_gym.sim.actuator`][]), not in Fv1 here.
    """

    m1: float = 0.11409
    l1: float = 0.169
    lc1: float = 0.1137
    I33_1: float = 3.43e-5
    m2: float = 0.04474
    l2: float = 0.162
    lc2: float = 0.0511
    I11_2: float = 1.87e-5
    I22_2: float = 4.82e-6
    I33_2: float = 1.86e-5
    I12_2: float = 0.0
    I13_2: float = 0.0
    I23_2: float = 5.24e-6
    Fv1: float = 0.01
    Fc1: float = 0.008
    Fv2: float = 0.0001
    Fc2: float = 0.0
    g: float = 9.81
    Ks1: float = 0.0

    def __post_init__(self) -> None:
        errors = _validation_errors(self.as_dict())
        if errors:
            raise ValueError("invalid pendulum parameters: " + "; ".join(errors))
        for name, value in self.as_dict().items():  # NumPy scalars and ints stored as float
            object.__setattr__(self, name, float(value))

    def replace(self, **overrides: float) -> PendulumParams:
        """Return a validated copy with the given fields replaced.

        Raises
        ------
        ValueError
            If a name is not a field, or the new set is not physical.
        """
        _check_names(overrides)
        return dataclasses.replace(self, **overrides)

    def packed(self) -> np.ndarray:
        """Coefficient vector of `PACKED_FIELDS` for the compiled kernels."""
        return pack(self.as_dict())

    def as_dict(self) -> dict[str, float]:
        """The fields as a plain ``{name: value}`` mapping."""
        return dataclasses.asdict(self)

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        """Names of all fields, in declaration order."""
        return tuple(f.name for f in dataclasses.fields(cls))


def pack(p: Mapping[str, Any]) -> np.ndarray:
    """Pack physical parameters into the kernels' coefficient vector.

    Parameters
    ----------
    p : mapping
        Field values of [`PendulumParams`][rip_gym.model.params.PendulumParams]; each may be a float or an array of
        shape (n,), for a batch of parameter sets.

    Returns
    -------
    np.ndarray
        Shape (13,) for scalars, or (n, 13) for arrays, ordered as
        `PACKED_FIELDS`.
    """
    cols = [
        p["m1"] * p["lc1"] * p["lc1"] + p["I33_1"] + p["m2"] * p["l1"] * p["l1"],
        p["m2"] * p["lc2"] * p["lc2"] + p["I33_2"],
        p["I22_2"],
        p["I23_2"],
        p["I12_2"] - p["m2"] * p["l1"] * p["lc2"],
        p["I13_2"],
        p["m2"] * p["lc2"] * p["lc2"] + p["I11_2"],
        p["m2"] * p["g"] * p["lc2"],
        p["Fv1"],
        p["Fc1"],
        p["Fv2"],
        p["Fc2"],
        p["Ks1"],
    ]
    return np.stack(np.broadcast_arrays(*cols), axis=-1).astype(np.float64)


def min_inertia_determinant(packed: np.ndarray) -> np.ndarray:
    """Smallest det M(θ2) over all θ2, for one (13,) or a batch (n, 13) of packed sets.

    det M = m11 m22 − m12² is exactly a0 + a1 cos 2θ2 + a2 sin 2θ2, whose minimum is
    a0 − hypot(a1, a2) (a grid over θ2 would miss a minimum between its points).
    """
    k = np.atleast_2d(packed).T
    k0, kc, ks, ksc, ms, mc, m22 = k[:7]
    a0 = m22 * (k0 + 0.5 * (kc + ks)) - 0.5 * (ms * ms + mc * mc)
    a1 = 0.5 * m22 * (kc - ks) - 0.5 * (mc * mc - ms * ms)
    a2 = m22 * ksc - ms * mc
    out = a0 - np.hypot(a1, a2)  # portable: a check of the set, not on an episode's path
    return out if packed.ndim == 2 else out[0]


#: Largest magnitude of a parameter (SI units), twelve orders beyond the rig's: products
#: of a few parameters (the inertia matrix, its determinant, the linearization) stay far
#: inside float64's range, so no check and no step overflows.
MAX_MAGNITUDE = 1e12
_POSITIVE = ("m1", "l1", "lc1", "I33_1", "m2", "l2", "lc2", "I11_2", "I22_2", "I33_2", "g")
#: Per link: mass, length, centre of mass, moments of inertia about the centre of mass.
_LINKS = (("m1", "l1", "lc1", ("I33_1",)), ("m2", "l2", "lc2", ("I11_2", "I22_2", "I33_2")))


def _validation_errors(p: Mapping[str, Any]) -> list[str]:
    errors = [f"{n}={v!r} must be {REAL}, finite" for n, v in p.items() if not (is_real(v) and _finite(v))]
    if errors:
        return errors
    errors += [f"{n}={p[n]} must be > 0" for n in _POSITIVE if p[n] <= 0]
    if errors:
        return errors
    errors += geometry_errors(p, p)
    if errors:  # out of range, the determinant could overflow
        return errors
    if not min_inertia_determinant(pack(p)) > 0:  # NaN is not
        errors.append("the inertia matrix M(theta2) must be positive definite for every theta2, and is not")
    return errors


def geometry_errors(low: Mapping[str, float], high: Mapping[str, float]) -> list[str]:
    """What makes a link impossible, or a parameter larger in magnitude than
    `MAX_MAGNITUDE`, for every parameter set between `low` and `high`.

    A link of length l reaches from its joint to its end, so its centre of mass lies
    on it: 0 < lc <= l; and no part of it is farther than l from its centre of mass,
    so each moment of inertia about the centre of mass is at most m l². These bounds
    hold whatever the link's shape; the paper's values meet them with room (I33_1 is
    1% of m1 l1²). The products of inertia are left to the check that M(θ2) is
    positive definite (the paper's frame for them is not stated). Each bound is
    monotone in every parameter, so checking the worst corner of the box [`low`,
    `high`] checks every set in it; pass the same set twice for one set.
    """
    worst = {n: max(low[n], high[n], key=abs) for n in low}
    big = {n: v for n, v in worst.items() if abs(v) > MAX_MAGNITUDE}
    errors = [f"{n}={v:g} must be within ±{MAX_MAGNITUDE:g}" for n, v in big.items()]
    if errors:  # the products below could overflow
        return errors
    for m, l, lc, moments in _LINKS:
        reach = low[m] * low[l] * low[l]
        if high[lc] > low[l]:
            errors.append(
                f"{lc}={high[lc]:g} must be <= {l}={low[l]:g} (the centre of mass lies on the link)"
            )
        errors += [f"{i}={high[i]:g} must be <= {m}*{l}**2 = {reach:g}" for i in moments if high[i] > reach]
    return errors


def _finite(value: Any) -> bool:
    try:
        return bool(np.isfinite(float(value)))
    except OverflowError:  # an int beyond float's range
        return False


def _check_names(names: Mapping[str, Any]) -> None:
    unknown = [n for n in names if n not in PendulumParams.field_names()]
    if unknown:
        raise ValueError(
            f"unknown parameter name(s) {unknown}; allowed: {list(PendulumParams.field_names())}"
        )


#: A thin rod's moment of inertia about its own axis is 0, which a parameter set may not
#: have (every moment of inertia is > 0): the rod's is taken as this share of the one about
#: a transverse axis. It enters m11 only, as THIN_ROD_AXIAL · m l²/12 sin²θ2, 3e-14 kg·m² for
#: the QUBE's pendulum, 1e-10 of m11: below any measurement and any tolerance here.
THIN_ROD_AXIAL = 1e-9

#: Quanser's published values of the QUBE-Servo 2's rotary pendulum module: arm and pendulum
#: masses (kg) and lengths (m, joint to end) of the QUBE-Servo 2 User Manual, and the
#: equivalent viscous damping of each joint (N·m·s/rad) of Quanser's model, which
#: quanser_robots keeps as its "original". No Coulomb friction is published.
QUBE_SERVO_2 = {"m1": 0.095, "l1": 0.085, "m2": 0.024, "l2": 0.129, "Fv1": 0.0015, "Fv2": 0.0005}


def thin_rod_params(m1: float, l1: float, m2: float, l2: float, Fv1: float, Fv2: float) -> PendulumParams:
    """A Furuta pendulum of two uniform thin rods, each pivoted at one end, without Coulomb friction.

    A rod of mass m and length l has its centre of mass at l/2 and the moment of inertia
    m l²/12 about any axis normal to it through that centre, 0 about its own axis. The arm
    (link 1) turns about the vertical axis, normal to it: lc1 = l1/2, I33_1 = m1 l1²/12,
    so that it has m1 l1²/3 about the motor's axis. The pendulum (link 2) swings about the
    arm's axis, normal to it (I11_2 = m2 l2²/12, in m22); hanging (θ2 = −π/2) it lies along
    the vertical axis, about which the arm turns it, so I22_2 (the sin²θ2 term of m11) is its
    axial one, `THIN_ROD_AXIAL` of m2 l2²/12, and I33_2 (the cos²θ2 term, the pendulum
    horizontal) is m2 l2²/12. A rod is symmetric about its axis: no products of inertia.

    Parameters
    ----------
    m1, l1, m2, l2 : float
        The arm's and the pendulum's masses (kg) and lengths (m, joint to end).
    Fv1, Fv2 : float
        Viscous damping of the arm's and the pendulum's joints (N·m·s/rad).
    """
    transverse = m2 * l2 * l2 / 12.0
    return PendulumParams(
        m1=m1, l1=l1, lc1=l1 / 2.0, I33_1=m1 * l1 * l1 / 12.0,
        m2=m2, l2=l2, lc2=l2 / 2.0, I11_2=transverse, I22_2=THIN_ROD_AXIAL * transverse, I33_2=transverse,
        I12_2=0.0, I13_2=0.0, I23_2=0.0, Fv1=Fv1, Fc1=0.0, Fv2=Fv2, Fc2=0.0,
    )  # fmt: skip


PRESETS: dict[str, PendulumParams] = {
    "default": PendulumParams(),
    "jung_wen_2003_printed": PendulumParams(Fv1=0.11409),
    "qube-servo-2": thin_rod_params(**QUBE_SERVO_2),
}


def get_params(spec: str | PendulumParams | Mapping[str, float] | None = None) -> PendulumParams:
    """Resolve a parameter specification.

    Parameters
    ----------
    spec : str, PendulumParams, mapping or None
        A preset name of `PRESETS`, a path ending in ``.json`` (a params file,
        `load_params_file`), a parameter set (returned as is), a mapping of field
        overrides of ``"default"`` (it may name a base preset under the key
        ``"preset"``), or None for ``"default"``.

    Returns
    -------
    PendulumParams

    Raises
    ------
    ValueError
        For an unknown preset or field name, or parameters that are not physical.
    """
    if spec is None:
        return PRESETS["default"]
    if isinstance(spec, PendulumParams):
        return spec
    if isinstance(spec, str):
        if spec.endswith(".json"):
            return load_params_file(spec)
        if spec not in PRESETS:
            raise ValueError(f"unknown parameter preset {spec!r}; allowed: {sorted(PRESETS)}")
        return PRESETS[spec]
    if isinstance(spec, Mapping):
        overrides = dict(spec)
        base = get_params(overrides.pop("preset", "default"))
        _check_names(overrides)  # before the ** call, which takes only string keys
        return base.replace(**overrides)
    raise TypeError(
        f"params must be a preset name, a PendulumParams or a mapping of overrides, not {type(spec).__name__}"
    )


def load_params_file(path: str | pathlib.Path) -> PendulumParams:
    """Load a JSON params file, as ``rip-gym identify --params-out`` writes it.

    The file holds ``{"params": {field: value, ...}, ...}`` (other top-level keys,
    such as ``"std"`` and ``"fit"``, are ignored) or a flat ``{field: value, ...}``;
    either mapping is resolved by [`get_params`][rip_gym.model.params.get_params], so it may be partial (overrides of
    ``"default"``) and may name a base ``"preset"``.

    Raises
    ------
    ValueError
        If the file is missing or not JSON, holds no mapping, or the parameters are
        unknown or not physical; the message names the file.
    """
    try:
        data = json.loads(pathlib.Path(path).read_text())
    except (OSError, ValueError) as err:
        raise ValueError(f"cannot read the params file {str(path)!r}: {err}") from None
    fields = data.get("params", data) if isinstance(data, dict) else None
    if not isinstance(fields, dict):
        raise ValueError(f"params file {str(path)!r} must hold a JSON object of parameters, or one under 'params'")
    try:
        return get_params(fields)
    except (TypeError, ValueError) as err:
        raise ValueError(f"params file {str(path)!r}: {err}") from None
