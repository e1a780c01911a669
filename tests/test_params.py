"""Tests of rip_gym.model.params: the presets against the paper's printed table, immutability,
validation and packing.

The reference values are typed in from the table of /work/shared/paper/NOTES.md
(Appendix B of Jung & Wen), not read from the code.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import scipy.optimize

from rip_gym.model.params import PACKED_FIELDS, PRESETS, PendulumParams, get_params, pack

# The paper's table, as printed (SI units). Only I33 of link 1 is a field of the model.
PRINTED = {
    "m1": 0.11409,
    "l1": 0.169,
    "lc1": 0.1137,
    "I33_1": 3.43e-5,
    "m2": 0.04474,
    "l2": 0.162,
    "lc2": 0.0511,
    "I11_2": 1.87e-5,
    "I22_2": 4.82e-6,
    "I33_2": 1.86e-5,
    "I12_2": 0.0,
    "I13_2": 0.0,
    "I23_2": 5.24e-6,
    "Fv1": 0.11409,
    "Fc1": 0.008,
    "Fv2": 0.0001,
    "Fc2": 0.0,
    "g": 9.81,
}


def det_m_on_grid(d: dict, n: int = 20001) -> np.ndarray:
    """det M(θ2) from the printed formulas of m11, m12, m22, on a dense θ2 grid."""
    th = np.linspace(-np.pi, np.pi, n)
    s, c = np.sin(th), np.cos(th)
    m11 = (
        d["m1"] * d["lc1"] ** 2
        + d["I33_1"]
        + d["m2"] * (d["l1"] ** 2 + d["lc2"] ** 2 * c**2)
        + d["I22_2"] * s**2
        + d["I33_2"] * c**2
        + 2 * s * c * d["I23_2"]
    )
    m12 = -d["m2"] * d["l1"] * d["lc2"] * s + d["I12_2"] * s + d["I13_2"] * c
    m22 = d["m2"] * d["lc2"] ** 2 + d["I11_2"]
    return m11 * m22 - m12**2


# ---------------------------------------------------------------- presets


def test_presets_exist():
    assert {"default", "jung_wen_2003_printed"} <= set(PRESETS)
    assert all(isinstance(p, PendulumParams) for p in PRESETS.values())


@pytest.mark.parametrize("name", sorted(PRINTED))
def test_printed_preset_matches_the_paper_table(name):
    assert getattr(PRESETS["jung_wen_2003_printed"], name) == PRINTED[name]


def test_printed_fields_cover_the_model():
    # Every field of the model is one of the table's entries (nothing unchecked), but the arm's
    # spring, which the paper's rig has not: 0 in both of its presets.
    assert set(PendulumParams.field_names()) == set(PRINTED) | {"Ks1"}
    assert PRESETS["jung_wen_2003_printed"].Ks1 == PRESETS["default"].Ks1 == 0.0


def test_default_is_the_printed_set_with_fv1_001():
    default = PRESETS["default"].as_dict()
    assert default["Fv1"] == 0.01
    assert {k: v for k, v in default.items() if k not in ("Fv1", "Ks1")} == {
        k: v for k, v in PRINTED.items() if k != "Fv1"
    }
    assert PendulumParams() == PRESETS["default"]


def test_printed_fv1_is_the_suspicious_copy_of_m1():
    p = PRESETS["jung_wen_2003_printed"]
    assert p.Fv1 == p.m1


# ---------------------------------------------------------------- immutability, replace


def test_frozen():
    p = PRESETS["default"]
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.m1 = 1.0  # type: ignore[misc]
    assert p.m1 == PRINTED["m1"]


def test_replace_overrides_and_leaves_the_original():
    p = PRESETS["default"]
    q = p.replace(m2=0.05, Fv1=0.02)
    assert (q.m2, q.Fv1) == (0.05, 0.02)
    assert (p.m2, p.Fv1) == (PRINTED["m2"], 0.01)
    assert {k: v for k, v in q.as_dict().items() if k not in ("m2", "Fv1")} == {
        k: v for k, v in p.as_dict().items() if k not in ("m2", "Fv1")
    }
    assert isinstance(q.m2, float) and p.replace(m2=1).m2 == 1.0


def test_replace_validates():
    with pytest.raises(ValueError, match="m2"):
        PRESETS["default"].replace(m2=-0.1)
    with pytest.raises(ValueError, match="Fc1"):
        PRESETS["default"].replace(Fc1=math.inf)


def test_replace_unknown_name_lists_allowed():
    with pytest.raises(ValueError) as err:
        PRESETS["default"].replace(mass=1.0)
    msg = str(err.value)
    assert "mass" in msg and "allowed" in msg
    assert all(name in msg for name in PendulumParams.field_names())


# ---------------------------------------------------------------- get_params


def test_get_params_none_and_name():
    assert get_params() is PRESETS["default"]
    assert get_params(None) is PRESETS["default"]
    assert get_params("jung_wen_2003_printed").Fv1 == 0.11409
    assert get_params("default").Fv1 == 0.01


def test_get_params_instance_returned_as_is():
    p = PRESETS["default"].replace(m1=0.2)
    assert get_params(p) is p


def test_get_params_mapping_overrides_default():
    p = get_params({"m2": 0.05})
    assert p.m2 == 0.05 and p.Fv1 == 0.01
    assert p == PRESETS["default"].replace(m2=0.05)


def test_get_params_mapping_with_preset():
    p = get_params({"preset": "jung_wen_2003_printed", "Fc1": 0.01})
    assert p.Fv1 == 0.11409 and p.Fc1 == 0.01
    assert get_params({"preset": "jung_wen_2003_printed"}) == PRESETS["jung_wen_2003_printed"]


def test_get_params_unknown_preset_lists_allowed():
    with pytest.raises(ValueError) as err:
        get_params("jung_wen_2004")
    msg = str(err.value)
    assert "jung_wen_2004" in msg and "default" in msg and "jung_wen_2003_printed" in msg
    with pytest.raises(ValueError, match="jung_wen_2003_printed"):
        get_params({"preset": "nope"})


def test_get_params_unknown_field_in_mapping():
    with pytest.raises(ValueError, match="allowed"):
        get_params({"m3": 1.0})


def test_get_params_wrong_type():
    with pytest.raises(TypeError):
        get_params(3)  # type: ignore[arg-type]


# ---------------------------------------------------------------- validation

POSITIVE = ["m1", "l1", "lc1", "I33_1", "m2", "l2", "lc2", "I11_2", "I22_2", "I33_2", "g"]
FRICTION = ["Fv1", "Fc1", "Fv2", "Fc2"]


@pytest.mark.parametrize("value", [0.0, -1e-3])
@pytest.mark.parametrize("name", POSITIVE)
def test_non_positive_mass_length_inertia_rejected(name, value):
    with pytest.raises(ValueError, match=name):
        PendulumParams(**{name: value})
    with pytest.raises(ValueError, match=name):
        PRESETS["default"].replace(**{name: value})


@pytest.mark.parametrize("name", FRICTION)
def test_zero_and_negative_friction_allowed(name):
    # a negative coefficient is a torque along the motion, as DFKI's model criterion sweeps
    # it (tests/test_dfki.py holds the work it does)
    for value in (0.0, -1e-6):
        assert getattr(PRESETS["default"].replace(**{name: value}), name) == value


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("name", ["m1", "I23_2", "Fv2", "g"])
def test_non_finite_rejected(name, bad):
    with pytest.raises(ValueError, match=name):
        PRESETS["default"].replace(**{name: bad})


def test_products_of_inertia_may_be_negative():
    # I12, I13, I23 are off-diagonal entries of the inertia tensor: any sign is physical.
    p = PRESETS["default"].replace(I12_2=-2e-6, I13_2=-3e-6, I23_2=-5e-6)
    assert p.I23_2 == -5e-6


def test_huge_i23_makes_m_indefinite():
    d = dict(PRINTED, I23_2=1e-2)
    assert det_m_on_grid(d).min() < 0  # the printed formulas confirm it is not PD
    with pytest.raises(ValueError, match="positive definite"):
        PRESETS["default"].replace(I23_2=1e-2)


def test_huge_i13_relative_to_m22_makes_m_indefinite():
    d = dict(PRINTED, I13_2=1e-3)
    assert det_m_on_grid(d).min() < 0
    with pytest.raises(ValueError, match="positive definite"):
        PRESETS["default"].replace(I13_2=1e-3)


def _critical(field: str, base: dict) -> float:
    """The value of `field` at which min det M(θ2) reaches zero (printed formulas)."""
    def min_det(v):
        return det_m_on_grid(dict(base, **{field: v})).min()

    return scipy.optimize.brentq(min_det, 0.0, 1e-2, xtol=1e-16)


def test_inertia_check_is_exact_near_the_boundary():
    # A set just past the boundary, whose det M is negative only in a sliver of θ2
    # (about 0.65 rad, not on any coarse grid), must be rejected; one just inside kept.
    base = dict(PRESETS["default"].as_dict(), I13_2=1e-4)
    crit = _critical("I23_2", base)
    bad = dict(base, I23_2=crit * (1 + 1e-6))
    good = dict(base, I23_2=crit * (1 - 1e-6))
    assert det_m_on_grid(bad, 200001).min() < 0 < det_m_on_grid(good, 200001).min()
    with pytest.raises(ValueError, match="positive definite"):
        PendulumParams(**bad)
    assert PendulumParams(**good).I23_2 == good["I23_2"]


def test_presets_have_positive_definite_m():
    for p in PRESETS.values():
        assert det_m_on_grid(p.as_dict()).min() > 0


# ---------------------------------------------------------------- packing


def test_pack_fields_order():
    assert len(PACKED_FIELDS) == 13
    k = PRESETS["default"].packed()
    assert k.shape == (13,) and k.dtype == np.float64
    p = PRESETS["default"]
    named = dict(zip(PACKED_FIELDS, k))
    assert named["M22"] == pytest.approx(p.m2 * p.lc2**2 + p.I11_2, rel=1e-15)
    assert named["MGL"] == pytest.approx(p.m2 * p.g * p.lc2, rel=1e-15)
    assert (named["FV1"], named["FC1"], named["FV2"], named["FC2"]) == (p.Fv1, p.Fc1, p.Fv2, p.Fc2)
    assert PRESETS["default"].replace(Ks1=0.02).packed()[PACKED_FIELDS.index("KS1")] == 0.02


def test_pack_batch_matches_per_set_packing():
    rng = np.random.default_rng(0)
    n = 7
    base = PRESETS["default"].as_dict()
    batch = dict(base)
    for name in ("m1", "m2", "lc2", "I23_2", "Fv1", "g"):
        batch[name] = base[name] * (1 + 0.2 * rng.uniform(-1, 1, n))
    batch["Ks1"] = 0.03 * rng.uniform(0, 1, n)  # 0 on the default set
    k = pack(batch)
    assert k.shape == (n, 13)
    for i in range(n):
        one = {name: (v[i] if np.ndim(v) else v) for name, v in batch.items()}
        np.testing.assert_array_equal(k[i], PendulumParams(**one).packed())
        np.testing.assert_array_equal(k[i], pack(one))
