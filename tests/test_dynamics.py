"""Tests of rip_gym.model.dynamics against the paper's model written out independently.

The reference model below is typed in from Appendix B of Jung & Wen (eqs. 21-23 and
the inertia matrix, with the printed C matrix in its expanded form) in the paper's
form M θ̈ + C θ̇ + F + G = B u, from the physical parameters, without the packed
coefficients or any function of the package.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
import scipy.signal

from rip_gym.model.discrete import rollout
from rip_gym.model.dynamics import (
    UPRIGHT,
    discretize,
    energy,
    linearize,
    mass_matrix,
    momenta,
    rhs,
    velocities,
)
from rip_gym.model.params import PRESETS, PendulumParams

DEFAULT = PRESETS["default"]
# Nonzero I12_2, I13_2 and Coulomb friction on both joints, so every term is exercised.
FULL = DEFAULT.replace(I12_2=3.1e-6, I13_2=-2.3e-6, Fc2=0.0007, Fv2=0.0004)
NO_FRICTION = FULL.replace(Fv1=0.0, Fc1=0.0, Fv2=0.0, Fc2=0.0)


# ---------------------------------------------------------------- independent model


def paper_M(p: PendulumParams, th2: float) -> np.ndarray:
    s, c = np.sin(th2), np.cos(th2)
    m11 = (
        p.m1 * p.lc1**2
        + p.I33_1
        + p.m2 * (p.l1**2 + p.lc2**2 * c**2)
        + p.I22_2 * s**2
        + p.I33_2 * c**2
        + 2 * s * c * p.I23_2
    )
    m12 = -p.m2 * p.l1 * p.lc2 * s + p.I12_2 * s + p.I13_2 * c
    m22 = p.m2 * p.lc2**2 + p.I11_2
    return np.array([[m11, m12], [m12, m22]])


def paper_dM(p: PendulumParams, th2: float) -> np.ndarray:
    """∂M/∂θ2, differentiated by hand from the printed M."""
    s, c = np.sin(th2), np.cos(th2)
    dm11 = (
        -2 * p.m2 * p.lc2**2 * s * c
        + 2 * p.I22_2 * s * c
        - 2 * p.I33_2 * s * c
        + 2 * (c**2 - s**2) * p.I23_2
    )
    dm12 = -p.m2 * p.l1 * p.lc2 * c + p.I12_2 * c - p.I13_2 * s
    return np.array([[dm11, dm12], [dm12, 0.0]])


def paper_C(p: PendulumParams, th2: float, w1: float, w2: float) -> np.ndarray:
    """The printed C(θ, θ̇) of eq. (23), expanded form."""
    s, c = np.sin(th2), np.cos(th2)
    c11 = (
        -2 * p.m2 * p.lc2**2 * s * c * w2
        + 2 * s * c * (p.I22_2 - p.I33_2) * w2
        + p.I23_2 * (4 * c**2 - 2) * w2
    )
    c12 = -p.m2 * p.l1 * p.lc2 * c * w2 + p.I12_2 * c * w2 - p.I13_2 * s * w2
    c21 = (
        p.m2 * p.lc2**2 * s * c * w1
        - p.I22_2 * s * c * w1
        + p.I33_2 * s * c * w1
        + p.I23_2 * (1 - 2 * c**2) * w1
    )
    return np.array([[c11, c12], [c21, 0.0]])


def paper_F(p: PendulumParams, w: np.ndarray) -> np.ndarray:
    # Printed Fv|θ̇| read as Fv θ̇ (NOTES: the printed form is not dissipative).
    return np.array([p.Fv1 * w[0] + p.Fc1 * np.sign(w[0]), p.Fv2 * w[1] + p.Fc2 * np.sign(w[1])])


def paper_G(p: PendulumParams, th2: float) -> np.ndarray:
    return np.array([0.0, p.m2 * p.g * p.lc2 * np.cos(th2)])


def paper_accel(p: PendulumParams, state: np.ndarray, u: float, coulomb: bool = True) -> np.ndarray:
    """θ̈ from M θ̈ + C θ̇ + F + G = B u."""
    th2, w = state[1], np.asarray(state[2:], float)
    F = paper_F(p, w) if coulomb else np.array([p.Fv1 * w[0], p.Fv2 * w[1]])
    rhs_ = np.array([u, 0.0]) - paper_C(p, th2, *w) @ w - F - paper_G(p, th2)
    return np.linalg.solve(paper_M(p, th2), rhs_)


def paper_velocity_form(p: PendulumParams, state: np.ndarray, u: float) -> np.ndarray:
    """d/dt (θ1, θ2, θ̇1, θ̇2), no Coulomb friction (the controllers' model)."""
    return np.r_[state[2:], paper_accel(p, state, u, coulomb=False)]


def paper_energy(p: PendulumParams, state: np.ndarray) -> float:
    w = np.asarray(state[2:], float)
    return 0.5 * w @ paper_M(p, state[1]) @ w + p.m2 * p.g * p.lc2 * np.sin(state[1])


def random_states(rng, n):
    return np.column_stack(
        [
            rng.uniform(-5, 5, n),
            rng.uniform(-np.pi, np.pi, n),
            rng.uniform(-15, 15, n),
            rng.uniform(-25, 25, n),
        ]
    )


# ---------------------------------------------------------------- inertia matrix


@pytest.mark.parametrize("params", [DEFAULT, FULL, PRESETS["jung_wen_2003_printed"]])
def test_mass_matrix_matches_printed_formulas(params):
    for th2 in np.linspace(-np.pi, np.pi, 37):
        np.testing.assert_allclose(mass_matrix(th2, params), paper_M(params, th2), rtol=1e-13, atol=0)


def test_mass_matrix_symmetric_positive_definite():
    for th2 in np.linspace(-np.pi, np.pi, 73):
        M = mass_matrix(th2, FULL)
        assert M[0, 1] == M[1, 0]
        assert np.all(np.linalg.eigvalsh(M) > 0)


def test_momenta_velocities_round_trip():
    rng = np.random.default_rng(1)
    s = random_states(rng, 50)
    x = momenta(s, FULL)
    for si, xi in zip(s, x):
        np.testing.assert_allclose(xi[2:], paper_M(FULL, si[1]) @ si[2:], rtol=1e-12)
        np.testing.assert_array_equal(xi[:2], si[:2])
    np.testing.assert_allclose(velocities(x, FULL), s, rtol=1e-12, atol=1e-12)
    # and single (4,) states
    np.testing.assert_allclose(velocities(momenta(s[0], FULL), FULL), s[0], rtol=1e-12)
    assert momenta(s[0], FULL).shape == (4,)


# ---------------------------------------------------------------- equations of motion


def test_hamiltonian_rhs_equals_printed_C_form():
    """ṗ = Ṁ θ̇ + M θ̈ with θ̈ from the printed M θ̈ + C θ̇ + F + G = B u, on random states."""
    rng = np.random.default_rng(2)
    for state, u in zip(random_states(rng, 200), rng.uniform(-0.45, 0.45, 200)):
        x = momenta(state, FULL)
        f = rhs(x, u, FULL, coulomb=True)
        th2, w = state[1], state[2:]
        Mdot = paper_dM(FULL, th2) * w[1]
        pdot = Mdot @ w + paper_M(FULL, th2) @ paper_accel(FULL, state, u)
        np.testing.assert_allclose(f[:2], w, rtol=1e-10, atol=1e-12)
        scale = np.abs(pdot).max() + 1e-3
        np.testing.assert_allclose(f[2:], pdot, rtol=0, atol=1e-10 * scale)


def test_rhs_without_coulomb_drops_only_the_coulomb_terms():
    rng = np.random.default_rng(3)
    for state, u in zip(random_states(rng, 20), rng.uniform(-0.45, 0.45, 20)):
        x = momenta(state, FULL)
        diff = rhs(x, u, FULL, coulomb=True) - rhs(x, u, FULL, coulomb=False)
        expected = -np.array([FULL.Fc1 * np.sign(state[2]), FULL.Fc2 * np.sign(state[3])])
        np.testing.assert_allclose(diff[2:], expected, rtol=1e-9, atol=1e-15)
        assert diff[0] == diff[1] == 0


def test_gravity_sign_convention():
    # Hanging (θ2 = -π/2) is an equilibrium with zero torque; a small offset towards
    # upright is pulled back; upright (+π/2) is an equilibrium too.
    for th2 in (-np.pi / 2, np.pi / 2):
        f = rhs(np.array([0.3, th2, 0.0, 0.0]), 0.0, DEFAULT)
        np.testing.assert_allclose(f, 0.0, atol=1e-15)
    f = rhs(np.array([0.0, -np.pi / 2 + 0.1, 0.0, 0.0]), 0.0, DEFAULT)
    assert f[3] < 0  # pulled back down
    f = rhs(np.array([0.0, np.pi / 2 - 0.1, 0.0, 0.0]), 0.0, DEFAULT)
    assert f[3] < 0  # falls away from upright
    # torque accelerates the arm positively
    assert rhs(np.array([0.0, -np.pi / 2, 0.0, 0.0]), 0.1, DEFAULT)[2] == pytest.approx(0.1)


def test_energy_function_matches_formula():
    rng = np.random.default_rng(4)
    s = random_states(rng, 10)
    e = energy(s, FULL)
    assert e.shape == (10,)
    for si, ei in zip(s, e):
        assert ei == pytest.approx(paper_energy(FULL, si), rel=1e-12)
    assert energy(s[0], FULL) == pytest.approx(paper_energy(FULL, s[0]), rel=1e-12)


def test_energy_conserved_without_friction_rk4():
    """½θ̇ᵀMθ̇ + m2 g lc2 sin θ2 conserved by the frictionless, unforced model (RK4, 0.5 ms, 2 s)."""
    state0 = np.array([0.0, -np.pi / 2 + 2.8, 6.0, 4.0])  # swings over the top
    x0 = momenta(state0, NO_FRICTION)
    X, _, _ = rollout(x0, np.zeros(4000), NO_FRICTION.packed(), 5e-4, "rk4", jacobians=False)
    S = velocities(X[::20], NO_FRICTION)
    assert np.ptp(S[:, 1]) > np.pi  # a big swing (goes over the top)
    E = np.array([paper_energy(NO_FRICTION, s) for s in S])
    assert np.abs(E - E[0]).max() / abs(E[0]) < 1e-8


def test_an_arm_spring_stores_its_energy_and_sets_the_hanging_frequencies():
    """With a spring Ks1 on the arm, ½θ̇ᵀMθ̇ + m2 g lc2 sin θ2 + ½ Ks1 θ1² is conserved, energy()
    counts it, and about hanging the linearization's frequencies are those of M ẍ + diag(Ks1, mgl) x
    = 0 (a generalized eigenproblem solved by scipy, not by the model's code)."""
    sprung = NO_FRICTION.replace(Ks1=0.05)
    state0 = np.array([0.4, -np.pi / 2 + 1.5, 3.0, -2.0])
    X, _, _ = rollout(momenta(state0, sprung), np.zeros(4000), sprung.packed(), 5e-4, "rk4", jacobians=False)
    S = velocities(X[::20], sprung)
    E = np.array([paper_energy(sprung, s) + 0.5 * 0.05 * s[0] ** 2 for s in S])
    assert np.ptp(S[:, 0]) > 0.5 and np.abs(E - E[0]).max() / abs(E[0]) < 1e-8
    np.testing.assert_allclose(energy(S, sprung), E, rtol=1e-12)
    A, _ = linearize(sprung, -np.pi / 2)
    M = mass_matrix(-np.pi / 2, sprung)
    stiffness = np.diag([0.05, sprung.m2 * sprung.g * sprung.lc2])
    expected = np.sqrt(scipy.linalg.eigh(stiffness, M, eigvals_only=True))
    np.testing.assert_allclose(np.sort(np.abs(np.linalg.eigvals(A).imag))[::2], expected, rtol=1e-10)


def test_friction_dissipates_energy():
    params = FULL.replace(Fc1=0.0, Fc2=0.0)
    state0 = np.array([0.0, -np.pi / 2 + 2.0, 6.0, 4.0])
    X, _, _ = rollout(momenta(state0, params), np.zeros(2000), params.packed(), 5e-4, "rk4", jacobians=False)
    E = np.array([paper_energy(params, s) for s in velocities(X[::10], params)])
    assert np.all(np.diff(E) < 0)


# ---------------------------------------------------------------- linearization


def fd_jacobian(fun, x0, eps):
    return np.column_stack([(fun(x0 + eps * e) - fun(x0 - eps * e)) / (2 * eps) for e in np.eye(len(x0))])


@pytest.mark.parametrize("params", [DEFAULT, PRESETS["jung_wen_2003_printed"], FULL])
def test_upright_has_exactly_one_unstable_eigenvalue(params):
    A, _ = linearize(params)
    eig = np.linalg.eigvals(A)
    assert np.sum(eig.real > 1e-9) == 1


@pytest.mark.parametrize("theta2", [np.pi / 2, -np.pi / 2])
@pytest.mark.parametrize("params", [DEFAULT, FULL])
def test_linearize_matches_finite_differences_of_velocity_form(params, theta2):
    A, B = linearize(params, theta2)
    x0 = np.array([0.0, theta2, 0.0, 0.0])
    A_fd = fd_jacobian(lambda s: paper_velocity_form(params, s, 0.0), x0, 1e-6)
    B_fd = (paper_velocity_form(params, x0, 1e-6) - paper_velocity_form(params, x0, -1e-6)) / 2e-6
    assert A.shape == (4, 4) and B.shape == (4, 1)
    np.testing.assert_allclose(A, A_fd, rtol=1e-6, atol=1e-6 * np.abs(A_fd).max())
    np.testing.assert_allclose(B[:, 0], B_fd, rtol=1e-6, atol=1e-6 * np.abs(B_fd).max())
    np.testing.assert_allclose(A[:2], [[0, 0, 1, 0], [0, 0, 0, 1]], rtol=0, atol=1e-12)


def test_upright_constant():
    np.testing.assert_array_equal(UPRIGHT, [0.0, np.pi / 2, 0.0, 0.0])


def test_hanging_is_stable():
    A, _ = linearize(DEFAULT, -np.pi / 2)
    assert np.all(np.linalg.eigvals(A).real <= 1e-12)


# ---------------------------------------------------------------- hanging frequency

OMEGA_ARM_HELD = np.sqrt(DEFAULT.m2 * DEFAULT.g * DEFAULT.lc2 / (DEFAULT.m2 * DEFAULT.lc2**2 + DEFAULT.I11_2))


def test_arm_held_frequency_value():
    assert OMEGA_ARM_HELD == pytest.approx(12.9, abs=0.05)


def test_hanging_frequency_arm_held_by_simulation():
    # Arm held by a huge arm mass (a possible link, unlike a huge inertia on a light
    # one); friction off; small oscillation about -π/2.
    held = DEFAULT.replace(m1=1e6, Fv1=0.0, Fc1=0.0, Fv2=0.0, Fc2=0.0)
    dt = 1e-3
    x0 = momenta([0.0, -np.pi / 2 + 1e-3, 0.0, 0.0], held)
    X, _, _ = rollout(x0, np.zeros(3000), held.packed(), dt, "rk4", jacobians=False)
    y = X[:, 1] + np.pi / 2
    i = np.nonzero((y[:-1] > 0) & (y[1:] <= 0))[0]  # downward zero crossings
    t = (i + y[i] / (y[i] - y[i + 1])) * dt
    period = np.diff(t).mean()
    assert len(t) >= 5
    assert 2 * np.pi / period == pytest.approx(OMEGA_ARM_HELD, rel=1e-4)
    # the linearization of the same held set agrees
    eig = np.linalg.eigvals(linearize(held, -np.pi / 2)[0])
    assert np.abs(eig.imag).max() == pytest.approx(OMEGA_ARM_HELD, rel=1e-6)


def test_free_arm_hanging_frequency_is_higher():
    # With the arm free the pendulum's effective inertia is m22 − m12²/m11 < m22.
    p = DEFAULT.replace(Fv1=0.0, Fv2=0.0)
    M = paper_M(p, -np.pi / 2)
    expected = np.sqrt(p.m2 * p.g * p.lc2 / (M[1, 1] - M[0, 1] ** 2 / M[0, 0]))
    eig = np.linalg.eigvals(linearize(p, -np.pi / 2)[0])
    assert expected > OMEGA_ARM_HELD * 1.1
    assert np.abs(eig.imag).max() == pytest.approx(expected, rel=1e-9)


# ---------------------------------------------------------------- discretization


@pytest.mark.parametrize("dt", [0.005, 0.02])
def test_discretize_matches_scipy_zoh(dt):
    A, B = linearize(DEFAULT)
    Ad, Bd = discretize(A, B, dt)
    Ad_ref, Bd_ref, *_ = scipy.signal.cont2discrete((A, B, np.eye(4), np.zeros((4, 1))), dt, method="zoh")
    np.testing.assert_allclose(Ad, Ad_ref, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(Bd, Bd_ref, rtol=1e-12, atol=1e-14)
