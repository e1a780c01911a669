"""Layer 5, identification: the base parameters that data determine, and the convention that maps them back to a parameter set.

The model of Appendix B (``rip_gym.model.dynamics``) reaches the motion only through
the inertia matrix, the gravity torque and the friction laws:

    m11(θ2) = m11_0 cos²θ2 + m11_90 sin²θ2 + 2 m11_sc sinθ2 cosθ2
    m12(θ2) = m12_s sinθ2 + m12_c cosθ2,      m22,      gravity torque mgl cosθ2
    friction Fv1 θ̇1 + Fc1 sgn θ̇1 on the arm, Fv2 θ̇2 + Fc2 sgn θ̇2 on the pendulum
    the arm's spring Ks1 θ1 (0 on the paper's rig)

so these twelve numbers, and a constant torque τ1 on the arm besides the command (an
amplifier's offset, or a spring whose zero is not the encoder's: −Ks1 (θ1 − θ0) is
−Ks1 θ1 + τ1), the **base parameters** (`BASE`), are all that any record of torques and
angles can determine. τ1 is the record's, not the rig's (a cable's θ0 moves with each
zeroing of the encoders): no parameter set holds it (`RECORD`), and a fit without it takes a
bias of a few mN·m for 8–10 % less arm inertia. Why no more: the paper's m11 is
K0 + KC cos²θ2 + KS sin²θ2 + …, and cos² + sin² = 1 folds K0 into the two sums
m11_0 = K0 + KC and m11_90 = K0 + KS; the thirteen inertial fields enter nowhere else
than through the seven inertial sums below. Why each of them: in the equations of
motion (``rip_gym.identification.regressor``) each multiplies its own function of the
motion (cos²θ2 θ̈1, sin²θ2 θ̈1, sin 2θ2 θ̈1, …, cos θ2, θ̇, sgn θ̇), and these are
independent along a motion that swings the pendulum, turns the arm both ways and
stops it now and then; the torque, known in N·m, fixes the scale that the homogeneous
pendulum equation alone would leave free. What excites them: m11_0, m11_sc and m12_c
need the pendulum to swing away from vertical (their functions of θ2 vanish at
θ2 = ±π/2), the Coulomb terms reversals of each joint, the pendulum's friction its
swinging, the spring the arm's travel both ways from its zero; `rip_gym.identification.identify` warns of any the
data leave undetermined.

============  ==========================================  ==========================
name          in the paper's parameters                   seen through
============  ==========================================  ==========================
``m11_0``     m1 lc1² + I33,1 + m2 l1² + m2 lc2² + I33,2  arm inertia, pendulum level
``m11_90``    m1 lc1² + I33,1 + m2 l1² + I22,2            arm inertia, pendulum vertical
``m11_sc``    I23,2                                       m11 between those
``m12_s``     I12,2 − m2 l1 lc2                           the arm–pendulum coupling
``m12_c``     I13,2                                       the coupling's cosine part
``m22``       m2 lc2² + I11,2                             the pendulum's inertia
``mgl``       m2 g lc2                                    the pendulum's gravity torque
``Fv1`` …     as they are                                 the friction laws
``Ks1``       as it is                                    the arm's travel
``tau1``      none: the record's constant arm torque      the arm's mean torque
============  ==========================================  ==========================

The thirteen inertial fields of [`PendulumParams`][rip_gym.model.params.PendulumParams] are
more than the seven inertial base parameters, so no data tell, e.g., m1 from lc1 or
I22,2 from the rest of m11. [`params_from_base`][rip_gym.identification.base.params_from_base] resolves them by one convention,
chosen so that the set stays physical (masses, lengths and moments positive, each
centre of mass on its link, each moment at most m l²) and the ``"default"`` preset
maps to itself: keep ``l2``, ``g`` and ``I12_2`` of a reference set (``"default"``),
and its shapes ``lc1 / l1``, ``I33_1 / (m1 lc1²)`` and ``I11_2 / (m2 lc2²)``; then:

    I13_2 = m12_c,  I23_2 = m11_sc
    m2 lc2 = mgl / g,  m2 lc2² = m22 / (1 + I11_2/(m2 lc2²))  →  m2, lc2, I11_2
    l1 = (I12_2 − m12_s) / (m2 lc2),  lc1 = l1 · (lc1/l1)
    I33_2 − I22_2 = m11_0 − m11_90 − m2 lc2²: the reference I22_2, raised if need be
                    so that I33_2 > 0
    m1 lc1² (1 + I33_1/(m1 lc1²)) = m11_90 − I22_2 − m2 l1²  →  m1, I33_1

The controllers read only the packed coefficients (``PendulumParams.packed``), which
depend on the base parameters alone, so any convention controls alike.
"""

from __future__ import annotations

import numpy as np

from rip_gym.model.params import PRESETS, PendulumParams

__all__ = ["BASE", "CONVENTION_FIELDS", "RECORD", "base_of", "packed_of", "params_from_base", "scales"]

BASE = ("m11_0", "m11_90", "m11_sc", "m12_s", "m12_c", "m22", "mgl", "Fv1", "Fc1", "Fv2", "Fc2", "Ks1", "tau1")
#: Base parameters of a record that no parameter set holds: the arm's constant torque τ1 (N·m).
RECORD = ("tau1",)
#: Fields that [`params_from_base`][rip_gym.identification.base.params_from_base] copies from the reference set: no data determine them.
CONVENTION_FIELDS = ("l2", "g", "I12_2")


def base_of(params: PendulumParams) -> np.ndarray:
    """The base parameters (`BASE`, in that order) of a parameter set; τ1 = 0 (`RECORD`)."""
    k0, kc, ks, ksc, ms, mc, m22, mgl, fv1, fc1, fv2, fc2, ks1 = params.packed()
    return np.array([k0 + kc, k0 + ks, ksc, ms, mc, m22, mgl, fv1, fc1, fv2, fc2, ks1, 0.0])


def packed_of(base: np.ndarray) -> np.ndarray:
    """The kernels' packed coefficients (``PendulumParams.packed``) of base parameters.

    m11 = K0 + KC cos² + KS sin² + …, so K0 = 0, KC = m11_0 and KS = m11_90 give the same
    m11 as any set with these base parameters.
    """
    b = np.asarray(base, dtype=float)[: len(BASE) - len(RECORD)]
    return np.array([0.0, b[0], b[1], *b[2:]])


def scales(reference: PendulumParams) -> np.ndarray:
    """A typical size of each base parameter: that of `reference`, or where it is zero
    or incidental a related one.

    The products of inertia m11_sc and m12_c take the coupling |m12_s| (they are
    parts of the same m11 and m12, and zero or nearly so on the paper's rig), and the
    pendulum's Coulomb friction Fc2 (zero on the paper's rig) the torque of its
    viscous friction at 1 rad/s, the arm's spring Ks1 (zero there too) the arm's Coulomb
    friction over 1 rad, and the arm's constant torque τ1 that Coulomb friction. They size
    the prior of the fit and its excitation test.
    """
    s = np.abs(base_of(reference))
    coupling = s[BASE.index("m12_s")]
    s[BASE.index("m11_sc")] = s[BASE.index("m12_c")] = coupling
    s[BASE.index("Fc2")] = max(s[BASE.index("Fc2")], s[BASE.index("Fv2")] * 1.0)
    s[BASE.index("Ks1")] = max(s[BASE.index("Ks1")], s[BASE.index("Fc1")] / 1.0)
    s[BASE.index("tau1")] = s[BASE.index("Fc1")]
    if not np.all(s > 0):
        raise ValueError(f"the reference set gives a base parameter of size zero: {dict(zip(BASE, s))}")
    return s


def params_from_base(base: np.ndarray, reference: PendulumParams = PRESETS["default"]) -> PendulumParams:
    """The parameter set with these base parameters, by the module's convention.

    Raises
    ------
    ValueError
        If no physical set has these base parameters under the convention: m22 or
        mgl not positive, a coupling m12_s of the wrong sign (l1 would not be
        positive), an arm inertia too small for the pendulum's share, or a pendulum
        whose centre of mass would lie beyond the reference's l2.
    """
    b = dict(zip(BASE, np.asarray(base, dtype=float)))
    r = reference
    if b["m22"] <= 0 or b["mgl"] <= 0:
        raise ValueError(f"identified m22 = {b['m22']:.4g} and mgl = {b['mgl']:.4g} must be positive")
    m2_lc2 = b["mgl"] / r.g
    m2_lc2_sq = b["m22"] / (1.0 + r.I11_2 / (r.m2 * r.lc2 * r.lc2))
    lc2 = m2_lc2_sq / m2_lc2
    m2 = m2_lc2 / lc2
    l1 = (r.I12_2 - b["m12_s"]) / m2_lc2
    if l1 <= 0:
        raise ValueError(
            f"identified coupling m12_s = {b['m12_s']:.4g} gives l1 = {l1:.4g} <= 0; "
            "is θ2 measured in the model's direction (θ2 = -π/2 hanging, +π/2 upright)?"
        )
    excess = b["m11_0"] - b["m11_90"] - m2_lc2_sq  # = I33_2 - I22_2
    i22 = r.I22_2 + max(0.0, -excess)
    arm = b["m11_90"] - i22 - m2 * l1 * l1  # = m1 lc1² + I33_1
    if arm <= 0:
        raise ValueError(
            f"identified arm inertia m11_90 = {b['m11_90']:.4g} leaves no inertia for the arm itself "
            f"(the pendulum's m2 l1² + I22_2 is {m2 * l1 * l1 + i22:.4g})"
        )
    lc1 = l1 * r.lc1 / r.l1
    m1_lc1_sq = arm / (1.0 + r.I33_1 / (r.m1 * r.lc1 * r.lc1))
    return r.replace(
        m2=m2,
        lc2=lc2,
        I11_2=b["m22"] - m2_lc2_sq,
        l1=l1,
        I22_2=i22,
        I33_2=i22 + excess,
        I13_2=b["m12_c"],
        I23_2=b["m11_sc"],
        m1=m1_lc1_sq / (lc1 * lc1),
        lc1=lc1,
        I33_1=arm - m1_lc1_sq,
        **{name: b[name] for name in ("Fv1", "Fc1", "Fv2", "Fc2", "Ks1")},
    )
