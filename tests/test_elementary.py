"""rip_gym.model.elementary against the truth (mpmath at 120 bits) and against C's special values.

The functions are the same bits on every machine because they use IEEE arithmetic
alone; the pinned digest at the end holds them to that (``.ci/run`` runs it again with
the CPU's features switched off).
"""

import hashlib
import math

import mpmath
import numpy as np
import pytest

from rip_gym.model import elementary as E

mpmath.mp.prec = 120
RNG = np.random.default_rng(20261217)
ANGLES = np.concatenate(
    [RNG.uniform(-7.0, 7.0, 1500), RNG.uniform(-8e5, 8e5, 300), RNG.uniform(-1e-4, 1e-4, 200)]
)


def ulps(value: float, exact: mpmath.mpf) -> float:
    """|value − exact| in units of the last place of the exact value rounded to a double."""
    nearest = float(exact)
    return float(abs(mpmath.mpf(value) - exact)) / math.ulp(nearest) if nearest else abs(value)


@pytest.mark.parametrize(
    "name, exact, inputs, bound",
    [
        ("sin", mpmath.sin, ANGLES, 1.0),
        ("cos", mpmath.cos, ANGLES, 1.0),
        ("exp", mpmath.exp, RNG.uniform(-700.0, 700.0, 1000), 1.0),
        ("log", mpmath.log, np.exp(RNG.uniform(-700.0, 700.0, 1000)), 1.0),
    ],
)
def test_one_argument_functions_are_within_one_ulp_of_the_exact_value(name, exact, inputs, bound):
    f = getattr(E, name)
    worst = max(ulps(f(float(x)), exact(mpmath.mpf(float(x)))) for x in inputs)
    assert worst <= bound


def test_atan2_is_within_one_and_a_half_ulps_of_the_exact_value():
    # Measured 1.19 ulp at worst over 200 000 pairs (fdlibm's documented bound is 2).
    pairs = RNG.uniform(-3.0, 3.0, (2000, 2))
    worst = max(ulps(E.atan2(y, x), mpmath.atan2(mpmath.mpf(y), mpmath.mpf(x))) for y, x in pairs)
    assert worst <= 1.5


@pytest.mark.parametrize(
    "y, x",
    [(0.0, 1.0), (-0.0, 1.0), (0.0, -1.0), (-0.0, -1.0), (1.0, 0.0), (-1.0, 0.0), (1.0, -0.0), (2.0, 1.0),
     (-2.0, 1.0), (1e-300, 1e300), (-1e-300, -1e300), (1e300, 1e-300), (3.0, -4.0), (-3.0, -4.0)],
)  # fmt: skip
def test_atan2_gives_c_s_quadrants_and_signed_zeros(y, x):
    ours, c = E.atan2(y, x), math.atan2(y, x)
    assert ours == pytest.approx(c, rel=4e-16, abs=0.0) and math.copysign(1.0, ours) == math.copysign(1.0, c)


def test_special_values():
    assert E.sin(0.0) == 0.0 and math.copysign(1.0, E.sin(-0.0)) == -1.0 and E.cos(0.0) == 1.0
    assert E.exp(0.0) == 1.0 and E.exp(710.0) == math.inf and E.exp(-746.0) == 0.0
    assert E.log(1.0) == 0.0 and E.log(0.0) == -math.inf and E.log(math.inf) == math.inf
    assert math.isnan(E.log(-1.0))
    # beyond the reduction's range the C library answers
    assert E.sin(1e7) == math.sin(1e7) and E.cos(-1e7) == math.cos(-1e7)


def test_sincos_and_the_array_forms_give_the_scalar_bits():
    pairs = [E.sincos(float(x)) for x in ANGLES]
    assert all(s == E.sin(float(x)) and c == E.cos(float(x)) for (s, c), x in zip(pairs, ANGLES))
    grid = ANGLES.reshape(50, 40)
    assert E.sin_array(grid).shape == (50, 40)
    assert np.array_equal(E.sin_array(grid), np.vectorize(E.sin)(grid))
    assert np.array_equal(E.cos_array(grid), np.vectorize(E.cos)(grid))
    assert np.array_equal(E.exp_array(-np.abs(grid)), np.vectorize(E.exp)(-np.abs(grid)))
    assert np.array_equal(E.atan2_array(grid, grid[::-1]), np.vectorize(E.atan2)(grid, grid[::-1]))
    assert E.sin_array([]).shape == (0,) and E.atan2_array(1.0, [[-1.0]]).shape == (1, 1)


@pytest.mark.pins
def test_the_bits_are_pinned():
    # The digest of every function on 40 000 seeded arguments; it must not move with the
    # machine (see .ci/run's second leg), only with a deliberate change of the algorithms.
    x = np.random.default_rng(0).uniform(-10.0, 10.0, 10_000)
    h = hashlib.sha256()
    for values in (E.sin_array(x), E.cos_array(x), E.atan2_array(x, x[::-1]), E.exp_array(x),
                   np.array([E.log(abs(v) + 1e-3) for v in x])):  # fmt: skip
        h.update(values.tobytes())
    assert h.hexdigest()[:16] == "9fe50fbc26e6e989"
