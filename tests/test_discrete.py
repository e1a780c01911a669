"""Tests of rip_gym.model.discrete: the one-step maps, their analytic Jacobians, the horizon
sensitivity and the integrators' order of accuracy, all against finite differences
or the definition of the method."""

from __future__ import annotations

import numpy as np
import pytest

from rip_gym.model.discrete import METHODS, rollout, step, terminal_sensitivity
from rip_gym.model.dynamics import momenta, rhs, rhs_jacobian_k, with_coulomb
from rip_gym.model.params import PRESETS

# Nonzero I12_2, I13_2 and an arm spring so every term of the model is in the Jacobians.
PARAMS = PRESETS["default"].replace(I12_2=3.1e-6, I13_2=-2.3e-6, Fv2=0.0004, Ks1=0.02)
K = PARAMS.packed()
DT = 0.005
# Perturbation per state component: angles in rad, momenta (~1e-3 N·m·s) scaled down.
EPS = np.array([1e-4, 1e-4, 1e-7, 1e-7])


def random_x(rng, n, arm=3.0, speed=15.0, params=PARAMS):
    s = np.column_stack(
        [
            rng.uniform(-arm, arm, n),
            rng.uniform(-np.pi, np.pi, n),
            rng.uniform(-speed * 2 / 3, speed * 2 / 3, n),
            rng.uniform(-speed, speed, n),
        ]
    )
    return momenta(s, params)


def central(fun, x, eps):
    return np.column_stack([(fun(x + e) - fun(x - e)) / (2 * e.max()) for e in np.diag(eps)])


def richardson(fun, x, eps):
    """Central differences at eps and eps/2, extrapolated: error O(eps⁴)."""
    return (4 * central(fun, x, eps / 2) - central(fun, x, eps)) / 3


def fd_step_jacobians(x, u, method):
    A = richardson(lambda y: step(y, u, K, DT, method)[0], x, EPS)
    B = richardson(lambda v: step(x, v[0], K, DT, method)[0], np.array([u]), np.array([1e-4]))[:, 0]
    return A, B


def rel_err(a, b):
    return np.linalg.norm(a - b) / np.linalg.norm(b)


# State scaling: momenta are ~1e-3 of the angles, so compare S⁻¹ A S, in which every
# state is O(1), entry by entry.
SCALE = np.array([1.0, 1.0, 1e-3, 1e-3])


def entrywise_err(a, b):
    """Relative error per entry, floored at 1e-6 of the largest entry."""
    return (np.abs(a - b) / (np.abs(b) + 1e-6 * np.abs(b).max())).max()


@pytest.mark.parametrize("method", ["euler", "rk4"])
def test_step_jacobians_match_finite_differences(method):
    rng = np.random.default_rng(10)
    # θ1 enters only through the spring; a small θ1 keeps the differences' round-off down.
    for x, u in zip(random_x(rng, 40, arm=0.1), rng.uniform(-0.45, 0.45, 40)):
        x_next, A, B = step(x, u, K, DT, method)
        A_fd, B_fd = fd_step_jacobians(x, u, method)
        scaled = lambda M: M / SCALE[:, None] * SCALE[None, :]  # noqa: E731
        assert rel_err(scaled(A), scaled(A_fd)) < 1e-6
        assert rel_err(B / SCALE, B_fd / SCALE) < 1e-6
        # A = I + O(dt): compare the increment A − I entry by entry, where a wrong
        # Jacobian term is not drowned by the identity
        assert entrywise_err(scaled(A - np.eye(4)), scaled(A_fd - np.eye(4))) < 1e-5
        assert entrywise_err(B / SCALE, B_fd / SCALE) < 1e-5
        assert x_next.shape == (4,) and A.shape == (4, 4) and B.shape == (4,)


@pytest.mark.parametrize("params", [PARAMS, PRESETS["jung_wen_2003_printed"]], ids=["all-terms", "printed"])
@pytest.mark.parametrize("speed", [15.0, 100.0])  # 100 rad/s: the env's whole speed range
def test_continuous_jacobian_matches_finite_differences(params, speed):
    # The Jacobian of ẋ = f(x, u) that both step Jacobians and the RK4 bound are built
    # from: rhs_jacobian_k writes f a second time, held here against rhs (rhs_k), and
    # ∂f/∂x against rhs's central differences (each of 16 sign flips planted in
    # rhs_jacobian_k and mass_k's second derivatives fails it, issue 16); ∂f/∂u is e3.
    rng = np.random.default_rng(17)
    k = params.packed()
    f, J = np.empty(4), np.empty((4, 4))
    scaled = lambda M: M / SCALE[:, None] * SCALE[None, :]  # noqa: E731
    for x, u in zip(random_x(rng, 40, speed=speed, params=params), rng.uniform(-0.45, 0.45, 40)):
        rhs_jacobian_k(k, x[0], x[1], x[2], x[3], u, f, J)
        J_fd = richardson(lambda y: rhs(y, u, params, coulomb=False), x, EPS)
        np.testing.assert_allclose(f, rhs(x, u, params, coulomb=False), rtol=1e-12, atol=1e-15)
        assert entrywise_err(scaled(J), scaled(J_fd)) < 1e-7
        dfdu = richardson(lambda v: rhs(x, v[0], params, coulomb=False), np.array([u]), np.array([1e-3]))
        np.testing.assert_allclose(dfdu[:, 0], [0.0, 0.0, 1.0, 0.0], atol=1e-9)


@pytest.mark.parametrize("method", ["euler", "rk4"])
def test_step_does_not_depend_on_the_arm_angle_without_a_spring(method):
    rng = np.random.default_rng(16)
    k = PARAMS.replace(Ks1=0.0).packed()
    for x, u in zip(random_x(rng, 10), rng.uniform(-0.45, 0.45, 10)):
        x_next, A, B = step(x, u, k, DT, method)
        np.testing.assert_array_equal(A[:, 0], [1.0, 0.0, 0.0, 0.0])
        shifted = x + np.array([2.0, 0, 0, 0])
        np.testing.assert_allclose(step(shifted, u, k, DT, method)[0] - x_next, [2.0, 0, 0, 0], atol=1e-14)


def test_jacobian_is_not_trivially_identity():
    # Guard against a comparison that passes because both sides are ~identity.
    x = random_x(np.random.default_rng(11), 1)[0]
    _, A, _ = step(x, 0.1, K, DT, "rk4")
    assert np.abs(A - np.eye(4)).max() > 1e-2


@pytest.mark.parametrize("method", ["euler", "rk4"])
def test_terminal_sensitivity_matches_finite_differences(method):
    rng = np.random.default_rng(12)
    M = 80
    x0 = momenta(np.array([0.2, -np.pi / 2 + 0.3, 1.0, -2.0]), PARAMS)
    u = rng.uniform(-0.3, 0.3, M)
    X, A, B = rollout(x0, u, K, DT, method)
    S = terminal_sensitivity(A, B)
    assert S.shape == (4, M)
    du = 1e-6
    S_fd = np.empty((4, M))
    for t in range(M):
        up, um = u.copy(), u.copy()
        up[t] += du
        um[t] -= du
        end_p = rollout(x0, up, K, DT, method, jacobians=False)[0][-1]
        end_m = rollout(x0, um, K, DT, method, jacobians=False)[0][-1]
        S_fd[:, t] = (end_p - end_m) / (2 * du)
    for i in range(4):
        assert rel_err(S[i], S_fd[i]) < 1e-6, i
    # the last column is B_{M-1}, the first reaches across the whole horizon
    np.testing.assert_array_equal(S[:, -1], B[-1])
    assert np.abs(S[:, 0]).max() > 0


@pytest.mark.parametrize("method", ["euler", "rk4"])
def test_rollout_states_do_not_depend_on_jacobians_flag(method):
    rng = np.random.default_rng(13)
    x0 = random_x(rng, 1)[0]
    u = rng.uniform(-0.45, 0.45, 30)
    X1, A1, B1 = rollout(x0, u, K, DT, method, jacobians=True)
    X0, A0, B0 = rollout(x0, u, K, DT, method, jacobians=False)
    np.testing.assert_allclose(X1, X0, rtol=1e-14, atol=1e-15)
    assert A1.shape == (30, 4, 4) and B1.shape == (30, 4)
    assert A0.shape[0] == 0 and B0.shape[0] == 0
    np.testing.assert_array_equal(X1[0], x0)
    # each row is one step of the previous one
    for t in (0, 7, 29):
        np.testing.assert_allclose(step(X1[t], u[t], K, DT, method)[0], X1[t + 1], rtol=1e-14, atol=1e-15)


def test_euler_step_is_x_plus_dt_f():
    rng = np.random.default_rng(14)
    for x, u in zip(random_x(rng, 20), rng.uniform(-0.45, 0.45, 20)):
        f = rhs(x, u, PARAMS, coulomb=False)
        np.testing.assert_allclose(step(x, u, K, DT, "euler")[0], x + DT * f, rtol=1e-15, atol=1e-18)
        X, _, _ = rollout(x, [u], K, DT, "euler", jacobians=False)
        np.testing.assert_allclose(X[1], x + DT * f, rtol=1e-15, atol=1e-18)


def test_euler_step_jacobian_is_identity_plus_dt_j():
    # B of the Euler map is exactly dt e3 (the input enters ṗ1 only).
    x = random_x(np.random.default_rng(15), 1)[0]
    _, _, B = step(x, 0.2, K, DT, "euler")
    np.testing.assert_array_equal(B, [0.0, 0.0, DT, 0.0])


def _end_state(method, dt, T=0.4):
    x0 = momenta(np.array([0.0, -np.pi / 2 + 1.5, 3.0, 2.0]), PARAMS)
    n = int(round(T / dt))
    return rollout(x0, np.full(n, 0.2), K, dt, method, jacobians=False)[0][-1]


def test_rk4_is_fourth_order():
    ref = _end_state("rk4", 0.4 / 12800)
    errs = [np.linalg.norm((_end_state("rk4", dt) - ref) / SCALE) for dt in (0.004, 0.002, 0.001)]
    ratios = errs[0] / errs[1], errs[1] / errs[2]
    assert all(13 < r < 19 for r in ratios), ratios


def test_euler_is_first_order():
    ref = _end_state("rk4", 0.4 / 6400)
    errs = [np.linalg.norm((_end_state("euler", dt) - ref) / SCALE) for dt in (5e-4, 2.5e-4, 1.25e-4)]
    ratios = errs[0] / errs[1], errs[1] / errs[2]
    assert all(1.8 < r < 2.2 for r in ratios), ratios


def test_unknown_method_raises():
    x = np.zeros(4)
    with pytest.raises(ValueError) as err:
        step(x, 0.0, K, DT, "rk45")
    assert "rk45" in str(err.value) and "euler" in str(err.value) and "rk4" in str(err.value)
    with pytest.raises(ValueError):
        rollout(x, np.zeros(3), K, DT, "midpoint")
    assert set(METHODS) == {"euler", "rk4"}


@pytest.mark.parametrize("method", ["euler", "rk4"])
def test_the_smoothed_coulomb_frictions_jacobians_match_finite_differences(method):
    k = with_coulomb(K, 0.5)
    rng = np.random.default_rng(12)
    # speeds within a few widths of 0, where the smoothed sign bends
    for x, u in zip(random_x(rng, 40, arm=0.1, speed=1.5), rng.uniform(-0.45, 0.45, 40)):
        _, A, B = step(x, u, k, DT, method)
        A_fd = richardson(lambda y: step(y, u, k, DT, method)[0], x, EPS)
        B_fd = richardson(lambda v: step(x, v[0], k, DT, method)[0], np.array([u]), np.array([1e-4]))[:, 0]
        scaled = lambda M: M / SCALE[:, None] * SCALE[None, :]  # noqa: E731
        assert entrywise_err(scaled(A - np.eye(4)), scaled(A_fd - np.eye(4))) < 1e-5
        assert rel_err(B / SCALE, B_fd / SCALE) < 1e-6


def test_the_smoothed_coulomb_friction_is_the_sign_far_from_rest_and_off_without_a_width():
    k = with_coulomb(K, 0.01)
    x = momenta(np.array([0.0, 0.3, 4.0, -6.0]), PARAMS)
    f = np.empty(4)
    J = np.empty((4, 4))
    rhs_jacobian_k(k, x[0], x[1], x[2], x[3], 0.1, f, J)
    np.testing.assert_allclose(f, rhs(x, 0.1, PARAMS, coulomb=True), rtol=1e-5)  # sgn θ̇, smoothed
    rhs_jacobian_k(K, x[0], x[1], x[2], x[3], 0.1, f, J)
    np.testing.assert_array_equal(f, rhs(x, 0.1, PARAMS, coulomb=False))
    with pytest.raises(ValueError, match="width must be a finite number > 0"):
        with_coulomb(K, 0.0)
