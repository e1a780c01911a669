"""rip_gym.model.linalg against NumPy, SciPy and python-control, and the Riccati equation itself."""

import control
import numpy as np
import pytest
import scipy.linalg

from rip_gym.model import linalg
from rip_gym.model.dynamics import discretize, linearize
from rip_gym.model.params import get_params
from rip_gym.estimation.kalman import kalman_gain, velocity_noise_input
from rip_gym.model.linalg import lqr_gain
from rip_gym.policies.balancer import bryson_weights

RNG = np.random.default_rng(7)


SHAPES = [((3, 4), (4, 2)), ((4,), (4, 3)), ((3, 4), (4,)), ((5,), (5,)), ((300, 30), (30,))]


@pytest.mark.parametrize("shapes", SHAPES)
def test_matmul_is_numpys_product_up_to_rounding(shapes):
    a, b = RNG.normal(size=shapes[0]), RNG.normal(size=shapes[1])
    ours = linalg.matmul(a, b)
    assert np.shape(ours) == np.shape(a @ b)
    np.testing.assert_allclose(ours, a @ b, rtol=1e-13, atol=1e-13)


def test_norm_and_power_series():
    v = RNG.normal(size=17)
    assert linalg.norm(v) == pytest.approx(np.linalg.norm(v), rel=1e-15)
    np.testing.assert_allclose(linalg.power_series(0.9, 12), 0.9 ** np.arange(12), rtol=1e-14)
    assert linalg.power_series(0.5, 4).tolist() == [1.0, 0.5, 0.25, 0.125]


def test_solve_pivots_and_matches_lapack():
    a = np.array([[1e-18, 1.0, 0.0], [1.0, 1.0, 0.0], [0.0, 2.0, 3.0]])  # fails without pivoting
    b = RNG.normal(size=(3, 2))
    np.testing.assert_allclose(linalg.solve(a, b), np.linalg.solve(a, b), rtol=1e-12)
    a = RNG.normal(size=(5, 5)) + 5 * np.eye(5)
    b = RNG.normal(size=(5, 3))
    np.testing.assert_allclose(linalg.solve(a, b), np.linalg.solve(a, b), rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("n", [1, 4, 6])
def test_cholesky_factors_and_solves_as_lapack_and_refuses_what_is_not_positive_definite(n):
    a = np.random.default_rng(n).normal(size=(n, n))
    spd = a @ a.T + n * np.eye(n)
    L = np.zeros((6, 6))
    assert linalg.cholesky_k(spd, n, L)
    np.testing.assert_allclose(L[:n, :n], np.linalg.cholesky(spd), rtol=1e-12)
    y = np.empty(n)
    linalg.cholesky_solve_k(L, n, np.arange(1.0, n + 1), y)
    np.testing.assert_allclose(y, np.linalg.solve(spd, np.arange(1.0, n + 1)), rtol=1e-10)
    spd[n - 1, n - 1] = -1.0  # indefinite
    assert not linalg.cholesky_k(spd, n, np.zeros((6, 6)))
    spd[0, 0] = np.nan
    assert not linalg.cholesky_k(spd, n, np.zeros((6, 6)))


@pytest.mark.parametrize("scale", [1e-3, 0.3, 1.0, 20.0])
def test_expm_matches_scipy(scale):
    a = scale * RNG.normal(size=(5, 5))
    atol = 1e-14 * np.exp(scale * 5)
    np.testing.assert_allclose(linalg.expm(a), scipy.linalg.expm(a), rtol=1e-12, atol=atol)


def test_discretize_is_the_zero_order_hold_of_scipy():
    A, B = linearize(get_params("default"))
    Ad, Bd = discretize(A, B, 0.005)
    blk = np.zeros((5, 5))
    blk[:4, :4], blk[:4, 4:] = A, B
    E = scipy.linalg.expm(blk * 0.005)
    np.testing.assert_allclose(Ad, E[:4, :4], rtol=1e-13, atol=1e-16)
    np.testing.assert_allclose(Bd, E[:4, 4:], rtol=1e-13, atol=1e-16)


def test_dare_solves_the_riccati_equation_as_scipy_does():
    n, m = 4, 2
    A, B = RNG.normal(size=(n, n)), RNG.normal(size=(n, m))
    Q, R = np.eye(n) + 0.1 * np.ones((n, n)), np.diag([1.0, 2.0])
    X = linalg.dare(A, B, Q, R)
    np.testing.assert_allclose(X, scipy.linalg.solve_discrete_are(A, B, Q, R), rtol=1e-9)
    residual = A.T @ X @ A - A.T @ X @ B @ np.linalg.solve(R + B.T @ X @ B, B.T @ X @ A) + Q - X
    assert np.abs(residual).max() <= 1e-10 * np.abs(X).max()


def test_dare_of_a_system_that_cannot_be_stabilized_is_nan():
    A, B = np.diag([2.0, 0.5]), np.array([[0.0], [1.0]])  # the unstable mode is not reachable
    assert np.isnan(linalg.dare(A, B, np.eye(2), np.eye(1))).all()


def test_the_balancer_s_gains_are_python_control_s():
    Ad, Bd = discretize(*linearize(get_params("default")), 0.005)
    Q, R = bryson_weights([0.5, 0.05, 5.0, 5.0], 0.45)
    K, S, E = lqr_gain(Ad, Bd, Q, R)
    K_ref, S_ref, E_ref = control.dlqr(Ad, Bd, Q, R)
    np.testing.assert_allclose(K, K_ref, rtol=1e-9)
    np.testing.assert_allclose(S, S_ref, rtol=1e-9)
    np.testing.assert_allclose(np.sort_complex(E), np.sort_complex(E_ref), rtol=1e-9)
    C = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0]])
    G, QN, RN = velocity_noise_input(0.005), np.diag([1.0, 4.0]), np.diag([3e-6, 3e-6])
    M, P, E = kalman_gain(Ad, G, C, QN, RN)
    L_ref, P_ref, E_ref = control.dlqe(Ad, G, C, QN, RN)
    np.testing.assert_allclose(P, P_ref, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(Ad @ M, L_ref, rtol=1e-8)
    np.testing.assert_allclose(np.sort_complex(E), np.sort_complex(E_ref), rtol=1e-8)
