"""Tests of rip_gym.sim.sensors: the 1024-count encoders and the velocity estimators,
against the quantization's definition and the washout filter's continuous transfer
function s/(τs + 1)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rip_gym.sim.sensors import DEFAULT_WASHOUT_CUTOFF, ESTIMATORS, encoder_k, estimate_k, washout_pole

Q = 2 * np.pi / 1024  # one count
DT = 0.005
WASHOUT, EULER, EXACT = ESTIMATORS["washout"], ESTIMATORS["euler"], ESTIMATORS["exact"]


# ---------------------------------------------------------------- encoder


def test_encoder_over_many_turns():
    # 10 rad is 1.59 turns: 1629.74 counts, read as 1630.
    assert encoder_k(10.0, 1024) == pytest.approx(1630 * Q, rel=1e-15)
    assert encoder_k(-10.0, 1024) == pytest.approx(-1630 * Q, rel=1e-15)
    assert encoder_k(1000.0, 1024) == pytest.approx(round(1000.0 / Q) * Q, rel=1e-15)


def test_encoder_quantizes_to_the_nearest_count():
    rng = np.random.default_rng(30)
    for th in rng.uniform(-60, 60, 2000):
        y = encoder_k(th, 1024)
        n = y / Q
        assert abs(n - round(n)) < 1e-9  # a whole number of counts
        assert abs(y - th) <= Q / 2 + 1e-12  # the nearest one
    # turn-invariant: a full revolution is exactly 1024 counts
    for th in rng.uniform(-3, 3, 50):
        seven_turns = 2 * np.pi * 7
        expected = encoder_k(th, 1024) + seven_turns
        assert encoder_k(th + seven_turns, 1024) == pytest.approx(expected, abs=1e-12)


def test_encoder_resolution_follows_counts():
    th = 0.3 * Q  # under half a count of 1024, but not of 4096
    assert encoder_k(th, 1024) == 0.0
    assert encoder_k(th, 4096) == pytest.approx(Q / 4, rel=1e-15)


@pytest.mark.parametrize("th", [0.123456789, -10.0, 1e-9])
def test_encoder_ideal_when_counts_zero(th):
    assert encoder_k(th, 0) == th


# ---------------------------------------------------------------- estimators


def run_estimator(y, estimator, pole, v_true=None):
    v = np.zeros(len(y))
    vt = np.zeros(len(y)) if v_true is None else v_true
    for i in range(1, len(y)):
        v[i] = estimate_k(y[i], y[i - 1], v[i - 1], vt[i], estimator, pole, DT)
    return v


def test_euler_is_the_difference_quotient():
    rng = np.random.default_rng(31)
    for y, yp, vp in rng.normal(size=(20, 3)):
        assert estimate_k(y, yp, vp, 99.0, EULER, 0.6, DT) == (y - yp) / DT


def test_exact_returns_the_true_velocity():
    assert estimate_k(1.0, 0.0, 3.0, -2.5, EXACT, 0.6, DT) == -2.5


def test_washout_pole():
    assert washout_pole(100.0, 0.005) == pytest.approx(math.exp(-0.5), rel=1e-15)
    wc = DEFAULT_WASHOUT_CUTOFF
    assert washout_pole(wc, DT) == pytest.approx(math.exp(-wc * DT), rel=1e-15)
    assert 0 < washout_pole(1.0, 1e-3) < 1


def test_washout_recursion_pole_and_dc_gain():
    a = washout_pole(DEFAULT_WASHOUT_CUTOFF, DT)
    # one step: v = a v_prev + (1 - a)(y - y_prev)/dt
    assert estimate_k(0.0, 0.0, 1.0, 0.0, WASHOUT, a, DT) == pytest.approx(a, rel=1e-15)
    # a reading step of size 1 then constant: impulse response decays by a per sample
    y = np.r_[0.0, np.ones(60)]
    v = run_estimator(y, WASHOUT, a)
    assert v[1] == pytest.approx((1 - a) / DT, rel=1e-14)
    np.testing.assert_allclose(v[2:] / v[1:-1], a, rtol=1e-12)
    # DC gain 1 from the speed: the steady estimate of a constant speed is that speed
    assert estimate_k(3.0 * DT, 0.0, 3.0, 0.0, WASHOUT, a, DT) == pytest.approx(3.0, rel=1e-14)
    assert np.sum(v) * DT == pytest.approx(1.0, rel=1e-7)  # ∫ v dt = total displacement


def test_washout_tracks_a_ramp_exactly():
    # Ramp invariance: with y linear in time, after the transient (decaying as a^k)
    # the estimate equals the speed to machine precision.
    a = washout_pole(DEFAULT_WASHOUT_CUTOFF, DT)
    speed = 7.3
    y = 0.4 + speed * DT * np.arange(200)
    v = run_estimator(y, WASHOUT, a)
    np.testing.assert_allclose(v[100:], speed, rtol=1e-13)
    err = speed - v[1:10]  # while the transient is far above the rounding of v (a^9 ≈ 1e-4 at 200 rad/s)
    np.testing.assert_allclose(err[1:] / err[:-1], a, rtol=1e-9)


def test_washout_matches_a_continuous_ramp_response():
    # s/(τs+1) driven by a ramp starting at t = 0 from rest: v(t) = speed (1 − e^{−t/τ}).
    # Ramp invariance makes the samples exact.
    wc = 60.0
    a = washout_pole(wc, DT)
    speed = -2.0
    t = DT * np.arange(100)
    y = speed * t
    v = run_estimator(y, WASHOUT, a)
    np.testing.assert_allclose(v, speed * (1 - np.exp(-wc * t)), rtol=1e-12, atol=1e-13)


@pytest.mark.parametrize("omega", [2.0, 5.0, 12.9, 20.0])
def test_washout_frequency_response_matches_continuous_filter(omega):
    wc = DEFAULT_WASHOUT_CUTOFF
    a = washout_pole(wc, DT)
    t = DT * np.arange(int(round(20 * 2 * np.pi / omega / DT)))
    y = np.sin(omega * t)
    v = run_estimator(y, WASHOUT, a)
    # least-squares fit of the steady response (second half) to A sin + B cos
    sl = slice(len(t) // 2, None)
    basis = np.column_stack([np.sin(omega * t[sl]), np.cos(omega * t[sl])])
    (s_coef, c_coef), *_ = np.linalg.lstsq(basis, v[sl], rcond=None)
    gain = np.hypot(s_coef, c_coef)
    phase = np.arctan2(c_coef, s_coef)
    H = 1j * omega / (1j * omega / wc + 1)  # s/(τs+1), τ = 1/ω_c
    assert gain == pytest.approx(abs(H), rel=0.02)
    # and phase: ramp invariance means a (zero-phase) linear interpolation of the
    # samples is filtered exactly, so there is no half-sample delay
    assert phase == pytest.approx(np.angle(H), abs=0.01)
