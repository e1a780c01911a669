"""Tests of rip_gym.sim.plant: the simulated hardware with viscous and Coulomb friction.

The references are physics: the steady arm speed (u − Fc1)/Fv1 where the friction
balances the torque, the Coulomb law's stick and slip (ṗ1 = −Fc1 sgn θ̇1 while
sliding, at rest while |u| < Fc1), and energy conservation without friction; and the
Fv1 finding of NOTES.md (printed Fv1: top speed below 4 rad/s; the paper's figures
show 10-15 rad/s).
"""

from __future__ import annotations

import numpy as np
import pytest

from rip_gym.model.dynamics import mass_matrix, momenta, velocities
from rip_gym.model.params import PRESETS, get_params
from rip_gym.sim.plant import coulomb_impulse_k, plant_step_k, simulate, simulate_k

DT = 0.005
HANG = np.array([0.0, -np.pi / 2, 0.0, 0.0])
DEFAULT = PRESETS["default"]
PRINTED = PRESETS["jung_wen_2003_printed"]


def paper_energy(p, s):
    w = np.asarray(s[2:], float)
    M = mass_matrix(s[1], p)
    return 0.5 * w @ M @ w + p.m2 * p.g * p.lc2 * np.sin(s[1])


# ---------------------------------------------------------------- the Fv1 finding


def test_printed_fv1_caps_the_arm_below_4_rad_s():
    X = simulate(HANG, np.full(1000, 0.45), PRINTED, DT)  # 5 s of full torque
    steady = X[-200:, 2].mean()
    assert steady == pytest.approx((0.45 - PRINTED.Fc1) / PRINTED.Fv1, rel=2e-3)  # 3.874
    assert steady < 4.0
    # The transient peak (the pendulum's swing couples into the arm) stays far below
    # the 10-15 rad/s of the paper's figures.
    assert np.abs(X[:, 2]).max() < 4.5


def test_default_fv1_lets_the_arm_exceed_15_rad_s():
    X = simulate(HANG, np.full(600, 0.45), DEFAULT, DT)  # 3 s of full torque
    assert np.abs(X[:, 2]).max() > 15.0
    # and it gets there in well under a second, as in the paper's swing-ups
    assert np.argmax(X[:, 2] > 15.0) * DT < 0.25


# ---------------------------------------------------------------- Coulomb friction


@pytest.mark.parametrize("u", [0.0, 0.003, -0.005, 0.0079, -0.0079])
def test_torque_below_coulomb_level_does_not_move_the_arm(u):
    assert abs(u) < DEFAULT.Fc1
    X = simulate(HANG, np.full(1000, u), DEFAULT, DT)
    assert np.all(X[:, 0] == 0.0)  # the arm never moves
    assert np.abs(X[:, 2]).max() < 1e-20  # zero up to roundoff of p1 = m12 p2 / m22
    assert np.all(X[:, 1] == -np.pi / 2)  # the pendulum is not kicked
    assert np.abs(X[:, 3]).max() < 1e-12  # (cos(-π/2) = 6e-17 in floating point)


def test_torque_just_above_coulomb_level_moves_the_arm():
    X = simulate(HANG, np.full(400, DEFAULT.Fc1 * 1.05), DEFAULT, DT)
    assert X[-1, 0] > 1e-3 and np.all(X[1:, 2] > 0)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_sliding_arm_stops_in_finite_time_and_stays(sign):
    params = DEFAULT.replace(Fv1=0.0)  # Coulomb friction alone on the arm
    w0 = 3.0 * sign
    X = simulate(np.array([0.0, -np.pi / 2, w0, 0.0]), np.zeros(600), params, DT)
    P = momenta(X, params)
    w = X[:, 2]
    rest = np.nonzero(np.abs(w) < 1e-12)[0]
    assert len(rest) > 0
    k_stop = rest[0]
    t_stop = k_stop * DT
    # while sliding, ṗ1 = -Fc1 sgn θ̇1 exactly (no torque, no viscous friction)
    slope = np.diff(P[: k_stop - 1, 2]) / DT
    np.testing.assert_allclose(slope, -sign * params.Fc1, rtol=1e-7)
    # so it stops after about p1(0)/Fc1 (the pendulum's swing holds part of p1),
    # at the deceleration Fc1/m11 of the arm
    assert t_stop == pytest.approx(abs(P[0, 2]) / params.Fc1, rel=0.05)
    m11 = mass_matrix(-np.pi / 2, params)[0, 0]
    assert abs(w0) / t_stop == pytest.approx(params.Fc1 / m11, rel=0.05)
    # no sign flips while sliding, and exactly at rest afterwards
    assert np.all(np.sign(w[1:k_stop]) == sign)
    assert np.all(X[k_stop:, 0] == X[k_stop, 0])
    assert np.abs(w[k_stop:]).max() < 1e-12
    # the pendulum keeps swinging while the arm is held
    assert np.ptp(X[k_stop:, 1]) > 1e-3


def holding_torque(p, s):
    """Torque the arm's friction must supply to hold it (θ̇1 = θ̈1 = 0) while the
    pendulum swings: from row 1 of M θ̈ + C θ̇ = ..., m12 θ̈2 + (∂m12/∂θ2) θ̇2²,
    with θ̈2 = −(m2 g lc2 cos θ2 + Fv2 θ̇2)/m22 of the pendulum alone."""
    th2, w2 = s[1], s[3]
    m22 = p.m2 * p.lc2**2 + p.I11_2
    m12 = -p.m2 * p.l1 * p.lc2 * np.sin(th2) + p.I12_2 * np.sin(th2) + p.I13_2 * np.cos(th2)
    dm12 = -p.m2 * p.l1 * p.lc2 * np.cos(th2) + p.I12_2 * np.cos(th2) - p.I13_2 * np.sin(th2)
    wd2 = -(p.m2 * p.g * p.lc2 * np.cos(th2) + p.Fv2 * w2) / m22
    return m12 * wd2 + dm12 * w2**2


def test_stick_slip_follows_the_holding_torque():
    # A fast arm stopped by viscous + Coulomb friction sets the pendulum swinging; the
    # swing then pushes the arm. It must stay exactly at rest while the torque needed to
    # hold it is below Fc1, and break free when that torque reaches Fc1.
    p = DEFAULT
    X = simulate(np.array([0.0, -np.pi / 2, 5.0, 0.0]), np.zeros(400), p, DT)
    rest = np.abs(X[:, 2]) < 1e-12
    k_stop = np.argmax(rest)
    assert 0 < k_stop * DT < 1.0  # viscous friction alone would never stop it
    assert np.all(X[1:k_stop, 2] > 0)  # no sign flip on the way
    f = np.array([holding_torque(p, s) for s in X])
    both = rest[:-1] & rest[1:]  # at rest over a whole sample
    assert both.sum() > 20
    assert np.abs(f[:-1][both]).max() <= p.Fc1 * 1.001
    # exactly held: the angle does not change over a sample at rest
    assert np.all(X[1:, 0][both] == X[:-1, 0][both])
    breakaway = np.nonzero(rest[:-1] & ~rest[1:])[0]
    assert len(breakaway) >= 1
    for i in breakaway:  # the holding torque crosses Fc1 within the sample
        assert max(abs(f[i]), abs(f[i + 1])) >= p.Fc1 * 0.95


@pytest.mark.parametrize("fc1", [0.008, 0.05])
@pytest.mark.parametrize("u", [0.2, -0.45])
def test_steady_speed_under_constant_torque(fc1, u):
    # Steady state: u = Fv1 θ̇1 + Fc1 sgn θ̇1. The pendulum is damped (Fv2) so it
    # settles in the run; fine substeps, since the speed sampled just after a friction
    # impulse is low by ½ (M⁻¹)11 Fc1 h (first order in the substep h).
    params = PRINTED.replace(Fc1=fc1, Fv2=0.01)
    X = simulate(HANG, np.full(800, u), params, DT, substeps=32)
    assert np.ptp(X[-100:, 2]) < 1e-4  # settled
    assert X[-1, 2] == pytest.approx(np.sign(u) * (abs(u) - fc1) / params.Fv1, rel=2e-3)


def test_steady_speed_bias_is_first_order_in_the_substep():
    params = PRINTED.replace(Fc1=0.05, Fv2=0.01)
    target = (0.2 - 0.05) / params.Fv1
    err = [target - simulate(HANG, np.full(800, 0.2), params, DT, substeps=n)[-1, 2] for n in (4, 8, 16)]
    assert err[0] / err[1] == pytest.approx(2.0, rel=0.05)
    assert err[1] / err[2] == pytest.approx(2.0, rel=0.05)
    assert err[0] < 0.02 * target


def test_coulomb_impulse_stick_and_slip():
    k = DEFAULT.packed()
    h = 1e-3
    # slip: the momentum loses exactly Fc1 h, against the motion, not reversing
    for w1 in (2.0, -2.0):
        x = momenta(np.array([0.0, -1.0, w1, 0.5]), DEFAULT)
        y = x.copy()
        coulomb_impulse_k(k, y, h)
        assert y[2] - x[2] == pytest.approx(-np.sign(w1) * DEFAULT.Fc1 * h, rel=1e-12)
        assert y[3] == x[3] and np.sign(velocities(y, DEFAULT)[2]) == np.sign(w1)
    # stick: a speed that Fc1 h can stop is brought exactly to rest
    x = momenta(np.array([0.0, -1.0, 1e-3, 0.5]), DEFAULT)
    coulomb_impulse_k(k, x, h)
    assert abs(velocities(x, DEFAULT)[2]) < 1e-15


def test_plant_step_k_matches_simulate():
    rng = np.random.default_rng(20)
    u = rng.uniform(-0.45, 0.45, 50)
    s0 = np.array([0.1, -1.0, 2.0, -3.0])
    X = simulate(s0, u, DEFAULT, DT, substeps=4)
    x = momenta(s0, DEFAULT)
    tmp = np.empty(4)
    for t in range(50):
        plant_step_k(DEFAULT.packed(), x, u[t], DT, 4, tmp)
    np.testing.assert_allclose(velocities(x, DEFAULT), X[-1], rtol=1e-13, atol=1e-13)


# ---------------------------------------------------------------- robustness, energy


def test_no_nan_over_a_million_random_steps():
    rng = np.random.default_rng(21)
    n = 1_000_000
    u = rng.uniform(-0.45, 0.45, n)
    u[rng.random(n) < 0.3] = 0.45 * rng.choice([-1.0, 1.0])  # bursts at the limit
    k = DEFAULT.packed()
    X = np.empty((n + 1, 4))
    simulate_k(k, momenta(np.array([0.0, -np.pi / 2 + 0.5, 0.0, 0.0]), DEFAULT), u, DT, 4, X)
    assert np.isfinite(X).all()
    S = velocities(X[::1000], DEFAULT)
    # the arm cannot outrun the viscous limit; the pendulum's energy stays bounded
    assert np.abs(S[:, 2]).max() < 1.2 * 0.45 / DEFAULT.Fv1
    assert np.abs(S[:, 3]).max() < 100.0


@pytest.mark.parametrize("substeps, tol", [(4, 3e-8), (10, 1e-9)])
def test_energy_conserved_without_friction(substeps, tol):
    params = DEFAULT.replace(Fv1=0.0, Fc1=0.0, Fv2=0.0, Fc2=0.0)
    s0 = np.array([0.0, -np.pi / 2 + 2.5, 5.0, 10.0])
    X = simulate(s0, np.zeros(400), params, DT, substeps=substeps)  # 2 s
    assert np.ptp(X[:, 1]) > np.pi  # over the top
    E = np.array([paper_energy(params, s) for s in X])
    assert np.abs(E - E[0]).max() / abs(E[0]) < tol


def test_energy_decreases_with_friction():
    s0 = np.array([0.0, -np.pi / 2 + 2.5, 5.0, 10.0])
    X = simulate(s0, np.zeros(400), DEFAULT, DT)
    E = np.array([paper_energy(DEFAULT, s) for s in X])
    assert np.all(np.diff(E) <= 1e-12) and E[-1] < E[0] - 1e-3


def test_simulate_refuses_a_substep_beyond_the_rk4_bound_as_the_env_does():
    from rip_gym.sim.plant import VELOCITY_BOUND, max_substep, simulate

    p = get_params("default")
    h_max = max_substep(p, VELOCITY_BOUND)
    x0 = np.array([0.0, -np.pi / 2, 0.0, 0.0])
    assert np.all(np.isfinite(simulate(x0, np.full(10, 0.45), p, dt=0.005, substeps=2)))
    with pytest.raises(ValueError, match=r"largest allowed, 0\.005\d* s.*allowed: substeps >= 20"):
        simulate(x0, np.full(10, 0.45), p, dt=0.1, substeps=1)
    assert 0.005 < h_max < 0.0053


def test_an_arm_spring_is_held_by_the_coulomb_friction_inside_its_dead_band():
    """The arm released at θ1 stays stuck while the spring's Ks1 |θ1| is below Fc1, and outside
    that band it swings back and sticks within it: |θ1| <= Fc1 / Ks1 (the Coulomb law's dead band);
    no torque. (The swing it leaves the pendulum nudges the stuck arm by less than a µrad.)"""
    sprung = DEFAULT.replace(Ks1=0.02)  # dead band Fc1/Ks1 = 0.4 rad
    inside = simulate(np.array([0.3, -np.pi / 2, 0.0, 0.0]), np.zeros(400), sprung, DT)
    np.testing.assert_array_equal(inside[:, 0], 0.3)
    outside = simulate(np.array([1.5, -np.pi / 2, 0.0, 0.0]), np.zeros(1200), sprung, DT)
    assert outside[:, 0].min() < 0.4  # it moved back,
    assert np.ptp(outside[-600:, 0]) < 1e-6 and np.all(np.abs(outside[-600:, 0]) <= 0.4)  # and stuck in the band
