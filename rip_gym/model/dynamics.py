"""Layer 1: continuous dynamics of the Furuta pendulum in Hamiltonian form (Jung & Wen, App. B).

State ``x = (θ1, θ2, p1, p2)`` with generalized momentum ``p = M(θ2) θ̇``:

    θ̇  = M(θ2)⁻¹ p
    ṗ1 = u − Fv1 θ̇1 − Fc1 sgn θ̇1 − Ks1 θ1
    ṗ2 = ½ m11'(θ2) θ̇1² + m12'(θ2) θ̇1 θ̇2 − m2 g lc2 cos θ2 − Fv2 θ̇2 − Fc2 sgn θ̇2

Because M depends on θ2 only, this is the paper's ``M θ̈ + C θ̇ + F + G = B u`` with
the printed C of eq. (23) (``tests/test_dynamics.py`` checks the two agree). θ2 = −π/2
hangs down, θ2 = +π/2 is upright. The arm's spring Ks1 (0 on the paper's rig) is the one
term in θ1.

The ``*_k`` kernels are compiled with numba and take the packed coefficient vector
``k = params.packed()``; the plain functions wrap them for arrays and parameter sets.
"""

from __future__ import annotations

import numba
import numpy as np

from rip_gym.model import linalg
from rip_gym.model.elementary import sin, sincos
from rip_gym.model.params import PendulumParams

__all__ = [
    "COULOMB_WIDTH",
    "SPRING",
    "UPRIGHT",
    "mass_matrix",
    "velocities",
    "momenta",
    "rhs",
    "energy",
    "pendulum_energy",
    "pumping_direction",
    "linearize",
    "discretize",
    "with_coulomb",
]

#: Index in packed parameters of the smoothed Coulomb friction's width ([`with_coulomb`][rip_gym.model.dynamics.with_coulomb]).
COULOMB_WIDTH = 13
#: Index in packed parameters of the arm's spring Ks1.
SPRING = 12
#: The upright equilibrium (θ1, θ2, θ̇1, θ̇2); θ1 is arbitrary, taken as 0.
UPRIGHT = np.array([0.0, np.pi / 2, 0.0, 0.0])

jit = numba.njit(cache=True, inline="always")


@jit
def mass_k(k, th2):
    """(m11, m12, m22, ∂m11/∂θ2, ∂m12/∂θ2, ∂²m11/∂θ2², ∂²m12/∂θ2²) at θ2."""
    s, c = sincos(th2)
    return mass_sc_k(k, s, c)


@jit
def mass_sc_k(k, s, c):
    """`mass_k` from s = sin θ2 and c = cos θ2, for callers that need them too."""
    s2, c2 = 2.0 * s * c, c * c - s * s
    m11 = k[0] + k[1] * c * c + k[2] * s * s + k[3] * s2
    m12 = k[4] * s + k[5] * c
    dm11 = (k[2] - k[1]) * s2 + 2.0 * k[3] * c2
    dm12 = k[4] * c - k[5] * s
    ddm11 = 2.0 * (k[2] - k[1]) * c2 - 4.0 * k[3] * s2
    ddm12 = -k[4] * s - k[5] * c
    return m11, m12, k[6], dm11, dm12, ddm11, ddm12


@jit
def velocity_k(k, th2, p1, p2):
    """θ̇ = M(θ2)⁻¹ p."""
    m11, m12, m22, _, _, _, _ = mass_k(k, th2)
    det = m11 * m22 - m12 * m12
    return (m22 * p1 - m12 * p2) / det, (m11 * p2 - m12 * p1) / det


@jit
def momentum_k(k, th2, w1, w2):
    """p = M(θ2) θ̇."""
    m11, m12, m22, _, _, _, _ = mass_k(k, th2)
    return m11 * w1 + m12 * w2, m12 * w1 + m22 * w2


@jit
def smooth_sign_k(w, width):
    """w / √(w² + width²): sgn w smoothed over ±width, and its derivative in w."""
    r2 = w * w + width * width
    r = np.sqrt(r2)
    return w / r, width * width / (r2 * r)


@jit
def rhs_k(k, th1, th2, p1, p2, u):
    """Time derivative of (θ1, θ2, p1, p2) with viscous friction; with the Coulomb friction
    smoothed over ±k[12] rad/s if k has that entry ([`with_coulomb`][rip_gym.model.dynamics.with_coulomb]), else none."""
    s, c = sincos(th2)
    m11, m12, m22, dm11, dm12, _, _ = mass_sc_k(k, s, c)
    det = m11 * m22 - m12 * m12
    w1 = (m22 * p1 - m12 * p2) / det
    w2 = (m11 * p2 - m12 * p1) / det
    dp1 = u - k[8] * w1 - k[SPRING] * th1
    dp2 = 0.5 * dm11 * w1 * w1 + dm12 * w1 * w2 - k[7] * c - k[10] * w2
    if k.shape[0] > COULOMB_WIDTH:
        dp1 -= k[9] * smooth_sign_k(w1, k[COULOMB_WIDTH])[0]
        dp2 -= k[11] * smooth_sign_k(w2, k[COULOMB_WIDTH])[0]
    return w1, w2, dp1, dp2


@jit
def rhs_jacobian_k(k, th1, th2, p1, p2, u, f, J):
    """Write f = ẋ into f (4,) and ∂f/∂x into J (4, 4) (`rhs_k`'s); ∂f/∂u is the constant e3."""
    s, c = sincos(th2)
    m11, m12, m22, dm11, dm12, ddm11, ddm12 = mass_sc_k(k, s, c)
    det = m11 * m22 - m12 * m12
    i11, i12, i22 = m22 / det, -m12 / det, m11 / det
    w1 = i11 * p1 + i12 * p2
    w2 = i12 * p1 + i22 * p2
    # ∂θ̇/∂θ2 = −M⁻¹ (∂M/∂θ2) θ̇, with ∂M/∂θ2 = [[dm11, dm12], [dm12, 0]].
    q1 = dm11 * w1 + dm12 * w2
    q2 = dm12 * w1
    dw1 = -(i11 * q1 + i12 * q2)
    dw2 = -(i12 * q1 + i22 * q2)
    g1 = dm11 * w1 + dm12 * w2  # ∂ṗ2/∂θ̇1
    g2 = dm12 * w1 - k[10]  # ∂ṗ2/∂θ̇2
    f[0] = w1
    f[1] = w2
    f[2] = u - k[8] * w1 - k[SPRING] * th1
    f[3] = 0.5 * dm11 * w1 * w1 + dm12 * w1 * w2 - k[7] * c - k[10] * w2
    for r in range(4):
        J[r, 0] = 0.0
    J[2, 0] = -k[SPRING]
    J[0, 1], J[0, 2], J[0, 3] = dw1, i11, i12
    J[1, 1], J[1, 2], J[1, 3] = dw2, i12, i22
    J[2, 1], J[2, 2], J[2, 3] = -k[8] * dw1, -k[8] * i11, -k[8] * i12
    explicit = 0.5 * ddm11 * w1 * w1 + ddm12 * w1 * w2 + k[7] * s
    J[3, 1] = explicit + g1 * dw1 + g2 * dw2
    J[3, 2] = g1 * i11 + g2 * i12
    J[3, 3] = g1 * i12 + g2 * i22
    if k.shape[0] > COULOMB_WIDTH:  # −Fc σ(θ̇) on each joint, σ' through θ̇'s derivatives
        sg1, ds1 = smooth_sign_k(w1, k[COULOMB_WIDTH])
        sg2, ds2 = smooth_sign_k(w2, k[COULOMB_WIDTH])
        f[2] -= k[9] * sg1
        f[3] -= k[11] * sg2
        a1, a2 = k[9] * ds1, k[11] * ds2
        J[2, 1] -= a1 * dw1
        J[2, 2] -= a1 * i11
        J[2, 3] -= a1 * i12
        J[3, 1] -= a2 * dw2
        J[3, 2] -= a2 * i12
        J[3, 3] -= a2 * i22


def with_coulomb(k: np.ndarray, width: float) -> np.ndarray:
    """Packed parameters `k` (13,) whose model has the Coulomb friction Fc1, Fc2, smoothed.

    A controller's model has viscous friction only; with the returned vector (14,) the
    kernels of this module (and the discrete maps on them) add ``−Fc σ(θ̇)`` on each joint,
    ``σ(w) = w / √(w² + width²)``, a sign smoothed over ±`width` rad/s, differentiable for
    the Newton step's Jacobians.

    Raises
    ------
    ValueError
        If `width` is not a finite number > 0, or `k` is not a packed vector (13,).
    """
    k = np.asarray(k, dtype=float)
    if k.shape != (COULOMB_WIDTH,):
        raise ValueError(f"k must be packed parameters of shape ({COULOMB_WIDTH},), got {k.shape}")
    if not (np.isfinite(width) and width > 0):
        raise ValueError(f"the Coulomb friction's width must be a finite number > 0 (rad/s), got {width!r}")
    return np.append(k, float(width))


def _k(params: PendulumParams | np.ndarray) -> np.ndarray:
    return params.packed() if isinstance(params, PendulumParams) else np.asarray(params, float)


def mass_matrix(theta2: float, params: PendulumParams) -> np.ndarray:
    """Inertia matrix M(θ2), shape (2, 2), in kg·m²."""
    m11, m12, m22, *_ = mass_k(_k(params), float(theta2))
    return np.array([[m11, m12], [m12, m22]])


@numba.njit(cache=True)
def momenta_k(k, Y, X):
    """X[t] = (θ1, θ2, M(θ2) θ̇) of the rows Y[t] = (θ1, θ2, θ̇1, θ̇2)."""
    for t in range(Y.shape[0]):
        X[t, 0], X[t, 1] = Y[t, 0], Y[t, 1]
        X[t, 2], X[t, 3] = momentum_k(k, Y[t, 1], Y[t, 2], Y[t, 3])


@numba.njit(cache=True)
def velocities_k(k, X, Y):
    """Y[t] = (θ1, θ2, M(θ2)⁻¹ p) of the rows X[t] = (θ1, θ2, p1, p2)."""
    for t in range(X.shape[0]):
        Y[t, 0], Y[t, 1] = X[t, 0], X[t, 1]
        Y[t, 2], Y[t, 3] = velocity_k(k, X[t, 1], X[t, 2], X[t, 3])


def _rows(kernel, x: np.ndarray, params: PendulumParams | np.ndarray) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    rows = np.ascontiguousarray(np.atleast_2d(x))
    out = np.empty_like(rows)
    kernel(_k(params), rows, out)
    return out.reshape(x.shape)


def velocities(x: np.ndarray, params: PendulumParams | np.ndarray) -> np.ndarray:
    """(θ1, θ2, p1, p2) → (θ1, θ2, θ̇1, θ̇2); works on (4,) or (n, 4); `params` may
    be packed."""
    return _rows(velocities_k, x, params)


def momenta(state: np.ndarray, params: PendulumParams | np.ndarray) -> np.ndarray:
    """(θ1, θ2, θ̇1, θ̇2) → (θ1, θ2, p1, p2); works on (4,) or (n, 4); `params` may
    be packed."""
    return _rows(momenta_k, state, params)


def rhs(x: np.ndarray, u: float, params: PendulumParams, coulomb: bool = True) -> np.ndarray:
    """ẋ for x = (θ1, θ2, p1, p2) under torque u (N·m).

    With ``coulomb=True`` the Coulomb terms ``Fc sgn θ̇`` are included as the ideal,
    discontinuous law (sgn 0 = 0); the simulated plant (plant.py) integrates them
    with a stick-slip scheme instead.
    """
    k = _k(params)
    th1, th2, p1, p2 = float(x[0]), float(x[1]), float(x[2]), float(x[3])
    f = np.array(rhs_k(k, th1, th2, p1, p2, float(u)))
    if coulomb:
        f[2] -= k[9] * np.sign(f[0])
        f[3] -= k[11] * np.sign(f[1])
    return f


def energy(state: np.ndarray, params: PendulumParams) -> np.ndarray:
    """Total energy ½ θ̇ᵀ M θ̇ + m2 g lc2 sin θ2 + ½ Ks1 θ1² (J) of (θ1, θ2, θ̇1, θ̇2), (4,) or (n, 4)."""
    s = np.atleast_2d(np.asarray(state, dtype=float))
    k = _k(params)
    e = np.empty(len(s))
    for i, (th1, th2, w1, w2) in enumerate(s):
        sin2, cos2 = sincos(th2)
        m11, m12, m22, *_ = mass_sc_k(k, sin2, cos2)
        e[i] = 0.5 * (m11 * w1 * w1 + 2 * m12 * w1 * w2 + m22 * w2 * w2) + k[7] * sin2 + 0.5 * k[SPRING] * th1 * th1
    return e if np.ndim(state) == 2 else e[0]


def pendulum_energy(theta2: float, theta2_dot: float, params: PendulumParams) -> float:
    """The pendulum's own energy in the arm's frame (J), of the energy swing-up and the rig's rest law:
    E = ½ m22 θ̇2² + m2 g lc2 (sin θ2 − 1), m22 = m2 lc2² + I11_2; 0 at upright rest, −2 m2 g lc2 hanging."""
    m22 = params.m2 * params.lc2 * params.lc2 + params.I11_2
    return 0.5 * m22 * theta2_dot * theta2_dot + params.m2 * params.g * params.lc2 * (sin(theta2) - 1.0)


def pumping_direction(theta2: float, theta2_dot: float) -> float:
    """sgn(θ̇2 sin θ2), with sgn 0 = +1: the torque sign that raises `pendulum_energy`."""
    return -1.0 if theta2_dot * sin(theta2) < 0.0 else 1.0


def linearize(params: PendulumParams, theta2: float = np.pi / 2) -> tuple[np.ndarray, np.ndarray]:
    """Linearization about the equilibrium at rest with pendulum angle θ2.

    Parameters
    ----------
    params : PendulumParams
        Model parameters; Coulomb friction is left out, as in the controllers' model.
    theta2 : float
        Equilibrium pendulum angle (rad): π/2 upright (default), −π/2 hanging.

    Returns
    -------
    A : (4, 4) ndarray
    B : (4, 1) ndarray
        ``d/dt δx = A δx + B δu`` in velocity coordinates δx = (θ1, θ2, θ̇1, θ̇2).
    """
    k = _k(params)
    f, Jp = np.empty(4), np.empty((4, 4))
    rhs_jacobian_k(k, 0.0, float(theta2), 0.0, 0.0, 0.0, f, Jp)
    # At rest δp = M δθ̇, i.e. δx_p = T δx_v with T = diag(I, M), so A = T⁻¹ Jp T.
    T = np.eye(4)
    T[2:, 2:] = mass_matrix(theta2, params)
    A = linalg.solve(T, linalg.matmul(Jp, T))
    B = linalg.solve(T, np.array([[0.0], [0.0], [1.0], [0.0]]))
    return A, B


def discretize(A: np.ndarray, B: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretization: ``Ad, Bd = discretize(A, B, dt)``.

    Returns
    -------
    Ad : (n, n) ndarray
        ``expm(A dt)``.
    Bd : (n, m) ndarray
        ``∫₀^dt expm(A s) ds B``.
    """
    n, m = B.shape
    blk = np.zeros((n + m, n + m))
    blk[:n, :n], blk[:n, n:] = A, B
    E = linalg.expm(blk * dt)
    return E[:n, :n], E[:n, n:]
