"""Layer 1: sin, cos, atan2, exp and log from IEEE-754 arithmetic alone: the same bits on every CPU.

The C library picks a variant of each function for the CPU it runs on (glibc has one
with FMA and one without: they round differently in about one call of 1 500), other C
libraries round differently again, and NumPy evaluates them on arrays with SIMD code of
its own where the CPU has AVX-512. A swing-up is chaotic, so one last bit of one sine
changes the episode. These kernels are fdlibm's algorithms (Sun Microsystems, 1993:
the argument reductions and minimax polynomials of ``k_sin.c``, ``k_cos.c``,
``e_rem_pio2.c``, ``s_atan.c``, ``e_atan2.c``, ``e_exp.c``, ``e_log.c``), written with
``+ − × ÷``, comparisons and exact scalings by powers of two only. numba compiles them
without fast-math, so no operation is fused or reordered, and each rounds as IEEE-754
prescribes on any machine. Their error is below one unit in the last place
(``tests/test_elementary.py`` measures it against the C library's).

Every function of the model, the sensors, the env and the built-in controllers uses
these; ``tests/test_portability.py`` checks that no module on an episode's path calls
NumPy's, the ``math`` module's or SciPy's transcendental functions.

Limits: sin and cos reduce arguments up to 2¹⁹·π/2 ≈ 8.2·10⁵ rad in magnitude themselves
(an arm would have to wind 130 000 turns to pass it); beyond, they call the C library's,
the one place where the last bit may depend on the machine. atan2 and exp take finite
numbers; NaN gives NaN.
"""

from __future__ import annotations

import math

import numba
import numpy as np
import numpy.typing as npt

__all__ = [
    "atan2", "atan2_array", "cos", "cos_array", "exp", "exp_array", "log", "sin", "sin_array", "sincos",
]  # fmt: skip

# e_rem_pio2.c: π/2 in three pieces of 33 bits, each with its tail
_INVPIO2 = 6.36619772367581382433e-01
_PIO2_1 = 1.57079632673412561417e00
_PIO2_1T = 6.07710050650619224932e-11
_PIO2_2 = 6.07710050630396597660e-11
_PIO2_2T = 2.02226624879595063154e-21
_PIO2_3 = 2.02226624871116645580e-21
_PIO2_3T = 8.47842766036889956997e-32
_REDUCIBLE = 823549.6653753809  # 2¹⁹·π/2

# k_sin.c, k_cos.c
_S1, _S2, _S3 = -1.66666666666666324348e-01, 8.33333333332248946124e-03, -1.98412698298579493134e-04
_S4, _S5, _S6 = 2.75573137070700676789e-06, -2.50507602534068634195e-08, 1.58969099521155010221e-10
_C1, _C2, _C3 = 4.16666666666666019037e-02, -1.38888888888741095749e-03, 2.48015872894767294178e-05
_C4, _C5, _C6 = -2.75573143513906633035e-07, 2.08757232129817482790e-09, -1.13596475577881948265e-11

# s_atan.c, e_atan2.c
_ATAN_HI = (4.63647609000806093515e-01, 7.85398163397448278999e-01, 9.82793723247329054082e-01,
            1.57079632679489655800e00)  # fmt: skip
_ATAN_LO = (2.26987774529616870924e-17, 3.06161699786838301793e-17, 1.39033110312309984516e-17,
            6.12323399573676603587e-17)  # fmt: skip
_AT = (3.33333333333329318027e-01, -1.99999999998764832476e-01, 1.42857142725034663711e-01,
       -1.11111104054623557880e-01, 9.09088713343650656196e-02, -7.69187620504482999495e-02,
       6.66107313738753120669e-02, -5.83357013379057348645e-02, 4.97687799461593236017e-02,
       -3.65315727442169155270e-02, 1.62858201153657823623e-02)  # fmt: skip
_PI, _PI_LO = 3.1415926535897931160e00, 1.2246467991473531772e-16
_PI_O_2 = 1.5707963267948965580e00

# e_exp.c, e_log.c
_LN2_HI, _LN2_LO, _INVLN2 = 6.93147180369123816490e-01, 1.90821492927058770002e-10, 1.44269504088896338700e00
_P1, _P2, _P3 = 1.66666666666666019037e-01, -2.77777777770155933842e-03, 6.61375632143793436117e-05
_P4, _P5 = -1.65339022054652515390e-06, 4.13813679705723846039e-08
_EXP_MAX, _EXP_MIN = 7.09782712893383973096e02, -7.45133219101941108420e02
_LG1, _LG2, _LG3 = 6.666666666666735130e-01, 3.999999999940941908e-01, 2.857142874366239149e-01
_LG4, _LG5, _LG6 = 2.222219843214978396e-01, 1.818357216161805012e-01, 1.531383769920937332e-01
_LG7 = 1.479819860511658591e-01
_SQRT_HALF = 0.7071067811865476


@numba.njit(cache=True)
def _reduce(x):
    """(n, y0, y1): x = n π/2 + y0 + y1 with |y0 + y1| ≤ π/4 (fdlibm's medium-size case)."""
    t = abs(x)
    n = int(t * _INVPIO2 + 0.5)
    fn = float(n)
    r = t - fn * _PIO2_1  # exact: fn·_PIO2_1 has at most 53 bits
    w = fn * _PIO2_1T
    y0 = r - w
    if abs(y0) * 65536.0 < t:  # cancellation of more than 16 bits: a second piece of π/2
        u = r
        w = fn * _PIO2_2
        r = u - w
        w = fn * _PIO2_2T - ((u - r) - w)
        y0 = r - w
        if abs(y0) * 562949953421312.0 < t:  # of more than 49 bits: a third
            u = r
            w = fn * _PIO2_3
            r = u - w
            w = fn * _PIO2_3T - ((u - r) - w)
            y0 = r - w
    y1 = (r - y0) - w
    if x < 0.0:
        return -n, -y0, -y1
    return n, y0, y1


@numba.njit(cache=True)
def _sin_kernel(x, y):
    """sin(x + y) for |x + y| ≤ π/4, y the tail of x."""
    z = x * x
    v = z * x
    r = _S2 + z * (_S3 + z * (_S4 + z * (_S5 + z * _S6)))
    return x - ((z * (0.5 * y - v * r) - y) - v * _S1)


@numba.njit(cache=True)
def _cos_kernel(x, y):
    """cos(x + y) for |x + y| ≤ π/4, y the tail of x."""
    z = x * x
    r = z * (_C1 + z * (_C2 + z * (_C3 + z * (_C4 + z * (_C5 + z * _C6)))))
    ax = abs(x)
    if ax < 0.3:
        return 1.0 - (0.5 * z - (z * r - x * y))
    if ax > 0.78125:
        qx = 0.28125
    else:  # x/4 cut to 24 binary places, so that 1 − qx is exact
        qx = math.floor(ax * 4194304.0) * 5.9604644775390625e-08
    return (1.0 - qx) - ((0.5 * z - qx) - (z * r - x * y))


@numba.njit(cache=True)
def _quadrant(q, y0, y1):
    """sin(q π/2 + y) for y = y0 + y1 reduced to |y| ≤ π/4."""
    if q == 0:
        return _sin_kernel(y0, y1)
    if q == 1:
        return _cos_kernel(y0, y1)
    if q == 2:
        return -_sin_kernel(y0, y1)
    return -_cos_kernel(y0, y1)


@numba.njit(cache=True)
def sin(x):
    """sin x (x in rad, float), within one unit in the last place."""
    if abs(x) <= 0.7853981633974483:
        return _sin_kernel(x, 0.0)
    if not abs(x) <= _REDUCIBLE:
        return math.sin(x)
    n, y0, y1 = _reduce(x)
    return _quadrant(n & 3, y0, y1)


@numba.njit(cache=True)
def cos(x):
    """cos x (x in rad, float), within one unit in the last place: sin(x + π/2)."""
    if abs(x) <= 0.7853981633974483:
        return _cos_kernel(x, 0.0)
    if not abs(x) <= _REDUCIBLE:
        return math.cos(x)
    n, y0, y1 = _reduce(x)
    return _quadrant((n + 1) & 3, y0, y1)


@numba.njit(cache=True)
def sincos(x):
    """(sin x, cos x) with one argument reduction: the bits of [`sin`][rip_gym.model.elementary.sin] and [`cos`][rip_gym.model.elementary.cos]."""
    if abs(x) <= 0.7853981633974483:
        return _sin_kernel(x, 0.0), _cos_kernel(x, 0.0)
    if not abs(x) <= _REDUCIBLE:
        return math.sin(x), math.cos(x)
    n, y0, y1 = _reduce(x)
    return _quadrant(n & 3, y0, y1), _quadrant((n + 1) & 3, y0, y1)


@numba.njit(cache=True)
def _atan_abs(x):
    """atan x for x ≥ 0 (s_atan.c)."""
    if x < 0.4375:
        i = -1
    elif x < 0.6875:
        i, x = 0, (2.0 * x - 1.0) / (2.0 + x)
    elif x < 1.1875:
        i, x = 1, (x - 1.0) / (x + 1.0)
    elif x < 2.4375:
        i, x = 2, (x - 1.5) / (1.0 + 1.5 * x)
    elif x < 7.378697629483821e19:  # 2⁶⁶
        i, x = 3, -1.0 / x
    else:
        return _ATAN_HI[3] + _ATAN_LO[3]
    z = x * x
    w = z * z
    s1 = z * (_AT[0] + w * (_AT[2] + w * (_AT[4] + w * (_AT[6] + w * (_AT[8] + w * _AT[10])))))
    s2 = w * (_AT[1] + w * (_AT[3] + w * (_AT[5] + w * (_AT[7] + w * _AT[9]))))
    if i < 0:
        return x - x * (s1 + s2)
    return _ATAN_HI[i] - ((x * (s1 + s2) - _ATAN_LO[i]) - x)


@numba.njit(cache=True)
def atan2(y, x):
    """The angle (rad, in [−π, π]) of the point (x, y), as C's ``atan2(y, x)`` for finite input."""
    y_negative = math.copysign(1.0, y) < 0.0
    x_negative = math.copysign(1.0, x) < 0.0
    if y == 0.0:
        if not x_negative:
            return y
        return -_PI if y_negative else _PI
    if x == 0.0:
        return -_PI_O_2 if y_negative else _PI_O_2
    if x == 1.0:
        return -_atan_abs(-y) if y_negative else _atan_abs(y)
    k = math.frexp(y)[1] - math.frexp(x)[1]
    if k > 60:
        z = _PI_O_2 + 0.5 * _PI_LO
    elif x_negative and k < -60:
        z = 0.0
    else:
        z = _atan_abs(abs(y / x))
    if not x_negative:
        return -z if y_negative else z
    if y_negative:
        return (z - _PI_LO) - _PI
    return _PI - (z - _PI_LO)


@numba.njit(cache=True)
def exp(x):
    """e to the power x (float), within one unit in the last place."""
    if x > _EXP_MAX:
        return math.inf
    if x < _EXP_MIN:
        return 0.0
    if abs(x) < 3.725290298461914e-09:  # 2⁻²⁸
        return 1.0 + x
    k = int(_INVLN2 * x + (0.5 if x >= 0.0 else -0.5))
    hi = x - k * _LN2_HI  # exact: _LN2_HI has 32 significant bits and |k| < 2¹¹
    lo = k * _LN2_LO
    r = hi - lo
    t = r * r
    c = r - t * (_P1 + t * (_P2 + t * (_P3 + t * (_P4 + t * _P5))))
    return math.ldexp(1.0 - ((lo - (r * c) / (2.0 - c)) - hi), k)


@numba.njit(cache=True)
def log(x):
    """The natural logarithm of x > 0 (float), within one unit in the last place."""
    if not x > 0.0:
        return math.nan if x != 0.0 else -math.inf
    if x == math.inf:
        return x
    m, k = math.frexp(x)  # x = m 2ᵏ, ½ ≤ m < 1
    if m < _SQRT_HALF:
        m, k = 2.0 * m, k - 1
    f = m - 1.0  # exact, in [√½ − 1, √2 − 1)
    s = f / (2.0 + f)
    z = s * s
    w = z * z
    t1 = w * (_LG2 + w * (_LG4 + w * _LG6))
    t2 = z * (_LG1 + w * (_LG3 + w * (_LG5 + w * _LG7)))
    hfsq = 0.5 * f * f
    dk = float(k)
    return dk * _LN2_HI - ((hfsq - (s * (hfsq + t1 + t2) + dk * _LN2_LO)) - f)


@numba.njit(cache=True)
def _sin_flat(x, out):
    for i in range(x.size):
        out[i] = sin(x[i])


@numba.njit(cache=True)
def _cos_flat(x, out):
    for i in range(x.size):
        out[i] = cos(x[i])


@numba.njit(cache=True)
def _exp_flat(x, out):
    for i in range(x.size):
        out[i] = exp(x[i])


@numba.njit(cache=True)
def _atan2_flat(y, x, out):
    for i in range(x.size):
        out[i] = atan2(y[i], x[i])


def _elementwise(kernel, *arrays: npt.ArrayLike) -> np.ndarray:
    """`kernel` of each element of the arrays (broadcast to one shape), as a float64 array."""
    args = np.broadcast_arrays(*(np.asarray(x, dtype=np.float64) for x in arrays))
    out = np.empty(args[0].shape)
    kernel(*(np.ascontiguousarray(x).ravel() for x in args), out.reshape(-1))
    return out


def sin_array(x: npt.ArrayLike) -> np.ndarray:
    """[`sin`][rip_gym.model.elementary.sin] of each element (a float64 array of x's shape)."""
    return _elementwise(_sin_flat, x)


def cos_array(x: npt.ArrayLike) -> np.ndarray:
    """[`cos`][rip_gym.model.elementary.cos] of each element (a float64 array of x's shape)."""
    return _elementwise(_cos_flat, x)


def exp_array(x: npt.ArrayLike) -> np.ndarray:
    """[`exp`][rip_gym.model.elementary.exp] of each element (a float64 array of x's shape)."""
    return _elementwise(_exp_flat, x)


def atan2_array(y: npt.ArrayLike, x: npt.ArrayLike) -> np.ndarray:
    """[`atan2`][rip_gym.model.elementary.atan2] of each pair of elements (arrays of one shape; float64)."""
    return _elementwise(_atan2_flat, y, x)
