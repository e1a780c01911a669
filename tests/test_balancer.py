"""The linear balancer (LQR + Kalman filter), the hand-over to it, and the policy registry."""

import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
import scipy.linalg

import rip_gym
from rip_gym.evaluation.episodes import run_episode
from rip_gym.evaluation.evaluate import upright_error
from rip_gym.model.params import get_params
from rip_gym.policies import (
    CaptureRegion,
    HybridPolicy,
    LQRBalancer,
    Policy,
    make_hybrid,
    make_policy,
    register_policy,
    registry,
)
from rip_gym.estimation.kalman import MEASURED, kalman_gain, quantization_std, upright_model, velocity_noise_input
from rip_gym.model.linalg import lqr_gain
from rip_gym.policies.balancer import STATE_MAX, TORQUE_MAX, bryson_weights
from rip_gym.policies.hybrid import BALANCE, SWING_UP, in_capture_region, next_mode

UP = np.pi / 2


def make(**kwargs):
    return gym.make(rip_gym.ENV_ID, **kwargs)


@pytest.fixture(scope="module")
def env():
    return make(obs_mode="angles")


@pytest.fixture(scope="module")
def balancer(env):
    return LQRBalancer(env)


# --- the gains ---------------------------------------------------------------------------


def test_lqr_gain_matches_an_independent_riccati_solution():
    Ad, Bd = upright_model(get_params(), 0.005)
    Q, R = bryson_weights(STATE_MAX, TORQUE_MAX)
    X = scipy.linalg.solve_discrete_are(Ad, Bd, Q, R)
    K_expected = np.linalg.solve(R + Bd.T @ X @ Bd, Bd.T @ X @ Ad)
    K, S, E = lqr_gain(Ad, Bd, Q, R)
    np.testing.assert_allclose(K, K_expected, rtol=1e-8)
    np.testing.assert_allclose(S, X, rtol=1e-8)
    np.testing.assert_allclose(
        np.sort_complex(E), np.sort_complex(np.linalg.eigvals(Ad - Bd @ K)), atol=1e-10
    )


@pytest.mark.parametrize("dt", [0.004, 0.005, 0.006])
def test_lqr_stabilizes_the_discrete_linearization(dt):
    pol = LQRBalancer(make(dt=dt))
    Ad, Bd = upright_model(get_params(), dt)
    np.testing.assert_allclose(pol.Ad, Ad)
    assert max(abs(np.linalg.eigvals(Ad))) > 1.05  # the upright is unstable without feedback
    assert max(abs(np.linalg.eigvals(Ad - Bd @ pol.K))) < 1.0
    # Weights as documented: Bryson's rule from STATE_MAX and TORQUE_MAX.
    Q, R = bryson_weights(STATE_MAX, TORQUE_MAX)
    np.testing.assert_allclose(pol.K, lqr_gain(Ad, Bd, Q, R)[0])


def test_observer_is_the_kalman_filter_and_its_error_dynamics_are_stable(balancer):
    Ad, C, M = balancer.Ad, MEASURED, balancer.M
    assert max(abs(np.linalg.eigvals(Ad - Ad @ M @ C))) < 1.0  # prediction error
    assert max(abs(np.linalg.eigvals((np.eye(4) - M @ C) @ Ad))) < 1.0  # update error
    np.testing.assert_allclose(
        np.sort_complex(balancer.observer_poles),
        np.sort_complex(np.linalg.eigvals(Ad - Ad @ M @ C)),
        atol=1e-10,
    )
    # Independently: the filter Riccati equation is the dual of the control one.
    G, QN = velocity_noise_input(0.005), np.diag([10.0, 20.0]) ** 2
    RN = np.eye(2) * quantization_std(1024) ** 2
    P = scipy.linalg.solve_discrete_are(Ad.T, C.T, G @ QN @ G.T, RN)
    np.testing.assert_allclose(balancer.P, P, rtol=1e-6)
    np.testing.assert_allclose(M, P @ C.T @ np.linalg.inv(C @ P @ C.T + RN), rtol=1e-6)
    np.testing.assert_allclose(kalman_gain(Ad, G, C, QN, RN)[0], M)


def test_output_feedback_regulates_the_linear_model(balancer):
    # The implementation, not only the design: act() on the linear model it was built for.
    x = np.array([0.0, 0.05, 0.0, 0.0])
    balancer.reset()
    for _ in range(1500):
        measured = x + np.array([0.0, UP, 0.0, 0.0])
        measured[2:] = 0.0 if _ == 0 else 1e3  # velocities must not matter after the start
        u = balancer.act(measured)
        x = balancer.Ad @ x + balancer.Bd[:, 0] * u
    assert np.abs(x).max() < 1e-4


# --- the policy --------------------------------------------------------------------------


def hold_episode(**env_kwargs):
    env = make(max_episode_steps=1000, **env_kwargs)
    result = run_episode(env, LQRBalancer(env), seed=0, options={"state": (0.0, UP + 0.1, 0.0, 0.0)})
    return result, upright_error(result.states)


@pytest.mark.parametrize("params", ["default", {"m2": 0.04474 * 1.1}], ids=["nominal", "m2+10%"])
def test_balancer_alone_holds_the_pendulum_upright_for_5_s(params):
    # The default env: trig observations, 1024-count encoders, washout velocities.
    result, err = hold_episode(params=params)
    assert result.times[-1] == pytest.approx(5.0)
    assert err.max() < 0.15
    assert err[-200:].max() < 0.02  # settled to within about three encoder counts
    assert abs(result.states[-1, 0]) < 0.5  # and the arm back near where it started
    assert np.abs(result.torques).max() <= 0.45


def test_balancer_reads_only_the_angles(env):
    a, b = LQRBalancer(env), LQRBalancer(env)
    start = np.array([0.1, UP + 0.05, 0.0, 0.0])
    a.initialize(start), b.initialize(start)
    rng = np.random.default_rng(0)
    for k in range(50):
        angles = start[:2] + 0.01 * np.sin(0.1 * k)
        ua = a.act(np.r_[angles, 0.0, 0.0])
        ub = b.act(np.r_[angles, rng.normal(0, 50, 2)])
        assert ua == ub


def test_arm_winding_and_wrapped_readings_change_nothing(env):
    a, b = LQRBalancer(env), LQRBalancer(env)
    t = np.arange(100) * 0.005
    theta1 = 3.0 + 2.0 * t  # the arm passes π, where the observation's angle jumps by 2π
    theta2 = UP + 0.05 * np.cos(7 * t)
    for k in range(len(t)):
        wrapped = np.array([(theta1[k] + np.pi) % (2 * np.pi) - np.pi, theta2[k] - 2 * np.pi, 0.0, 0.0])
        wound = np.array([theta1[k] + 6 * np.pi, theta2[k], 0.0, 0.0])
        assert a.act(wrapped) == pytest.approx(b.act(wound), abs=1e-9)


def test_initialize_takes_the_arm_reference_and_reset_forgets(env):
    pol = LQRBalancer(env)
    state = np.array([2.0, UP + 0.1, 0.5, -1.0])
    pol.initialize(state)
    u = pol.act(state)
    expected = -float(pol.K[0] @ np.array([0.0, 0.1, 0.5, -1.0]))
    assert u == pytest.approx(np.clip(expected, -0.45, 0.45))
    np.testing.assert_allclose(pol.estimate, state, atol=1e-12)
    first = [pol.act(state) for _ in range(5)]
    pol.reset()
    pol.initialize(state)
    pol.act(state)
    assert [pol.act(state) for _ in range(5)] == first


def test_torque_is_saturated_and_the_filter_is_fed_the_saturated_torque(env):
    pol = LQRBalancer(env, saturation=0.2)
    u = pol.act(np.array([0.0, UP + 0.5, 0.0, 0.0]))
    assert u == 0.2 or u == -0.2
    assert pol.last_torque == u
    np.testing.assert_allclose(pol._prior, pol.Ad @ pol._estimate + pol.Bd[:, 0] * u)


@pytest.mark.parametrize(
    "kwargs", [{"state_max": (1, 1, 1)}, {"state_max": (1, 0, 1, 1)}, {"torque_max": -1}, {"angle_noise": 0.0},
               {"acceleration_noise": (1, np.nan)}, {"saturation": 0.0}, {"params": {"m2": -1}}],
)  # fmt: skip
def test_bad_balancer_settings_raise(env, kwargs):
    with pytest.raises(ValueError):
        LQRBalancer(env, **kwargs)


def test_bad_state_raises(balancer):
    with pytest.raises(ValueError, match="4 finite"):
        balancer.act(np.array([0.0, np.nan, 0.0, 0.0]))


# --- the hand-over -----------------------------------------------------------------------


class FakeSwingUp(Policy):
    """Constant torque; counts its calls and resets."""

    def __init__(self, env, torque=0.1):
        super().__init__(env)
        self.torque, self.calls, self.resets = torque, 0, 0

    def reset(self):
        self.resets += 1

    def act(self, state):
        self.calls += 1
        return self.torque


def state(error, rate=0.0, theta1=0.0, arm_rate=0.0):
    return np.array([theta1, UP + error, arm_rate, rate])


def test_capture_region_and_hysteresis():
    region = CaptureRegion(angle=0.3, rate=5.0, arm_rate=10.0)
    assert in_capture_region(state(0.29, 4.9), region)
    assert in_capture_region(state(-0.29 + 2 * np.pi, -4.9), region)  # wrapped
    assert not in_capture_region(state(0.31), region)
    assert not in_capture_region(state(0.0, 5.1), region)
    assert not in_capture_region(state(0.0, 0.0, arm_rate=-10.5), region)
    assert next_mode(SWING_UP, state(0.2), region, 0.6) == BALANCE
    assert next_mode(SWING_UP, state(0.45), region, 0.6) == SWING_UP
    assert next_mode(BALANCE, state(0.45), region, 0.6) == BALANCE  # between: keep the mode
    assert next_mode(BALANCE, state(0.45, 50.0), region, 0.6) == BALANCE  # release is by angle only
    assert next_mode(BALANCE, state(-0.61), region, 0.6) == SWING_UP


def test_hybrid_hands_over_inside_the_capture_region_and_back_when_it_falls(env):
    swing, balancer = FakeSwingUp(env), LQRBalancer(env)
    hybrid = HybridPolicy(swing, balancer, capture={"angle": 0.3, "rate": 5.0}, release=0.6)
    assert hybrid.mode == SWING_UP and swing.resets == 1
    for s in [state(-np.pi), state(-1.0), state(0.25, rate=8.0), state(0.35, 1.0)]:
        assert hybrid.act(s) == 0.1 and hybrid.mode == SWING_UP
    captured = state(0.25, -2.0, theta1=-5.0, arm_rate=3.0)
    u = hybrid.act(captured)
    assert hybrid.mode == BALANCE and hybrid.handovers == 1 and swing.calls == 4
    np.testing.assert_allclose(balancer.estimate, captured, atol=1e-12)  # filter started there
    assert balancer.arm_reference == -5.0 and u == balancer.last_torque
    for e in [0.4, 0.55, -0.5]:  # beyond the capture angle, inside the release angle
        hybrid.act(state(e, theta1=-5.0))
        assert hybrid.mode == BALANCE
    assert hybrid.act(state(0.65)) == 0.1
    assert hybrid.mode == SWING_UP and hybrid.handovers == 2 and swing.resets == 2
    hybrid.act(state(0.4))
    assert hybrid.mode == SWING_UP  # hysteresis: 0.4 rad does not capture again
    hybrid.reset()
    assert hybrid.mode == SWING_UP and hybrid.handovers == 0


def test_hybrid_catches_and_holds_in_the_env():
    env = make(max_episode_steps=600)
    hybrid = HybridPolicy(FakeSwingUp(env, 0.0), LQRBalancer(env))
    # Start just outside the capture region, moving towards upright, as after a swing-up.
    result = run_episode(env, hybrid, seed=0, options={"state": (0.0, UP - 0.4, 0.0, 6.0)})
    first = result.modes.index(BALANCE)
    assert all(m == SWING_UP for m in result.modes[:first])
    assert upright_error(result.states[first]) < 0.3
    assert set(result.modes[first:]) == {BALANCE}
    assert upright_error(result.states[-100:]).max() < 0.05


def test_hybrid_checks_its_parts(env):
    with pytest.raises(ValueError, match="release"):
        HybridPolicy(FakeSwingUp(env), LQRBalancer(env), release=0.3)
    with pytest.raises(ValueError, match="same env"):
        HybridPolicy(FakeSwingUp(make(dt=0.004)), LQRBalancer(env))
    with pytest.raises(ValueError, match="rate"):
        CaptureRegion(rate=0.0)


def test_make_hybrid_builds_both_parts_from_the_swing_up_class(env):
    factory = make_hybrid(FakeSwingUp)
    hybrid = factory(env, swing_up={"torque": 0.3}, balancer={"params": {"m2": 0.05}}, release=0.5)
    assert isinstance(hybrid.swing_up, FakeSwingUp) and hybrid.swing_up.torque == 0.3
    assert hybrid.balancer.params.m2 == 0.05 and hybrid.release == 0.5
    assert factory.__name__ == f"make_hybrid({__name__}.FakeSwingUp)"
    with pytest.raises(TypeError):  # the shared params go to the swing-up too
        factory(env, params="default")


# --- the registry ------------------------------------------------------------------------



def test_registered_policies():
    assert {"zero", "lqr", "nmpc", "nmpc-alone", "nmpc-alone-washout"} <= set(registry.policy_names())
    env = make()
    assert type(make_policy("zero", env)).__name__ == "ZeroPolicy"
    lqr = make_policy("lqr", env, params={"m2": 0.05})
    assert isinstance(lqr, LQRBalancer) and lqr.params.m2 == 0.05


def test_unknown_policy_lists_the_allowed_ones():
    with pytest.raises(ValueError, match=r"unknown policy 'nope'; allowed: \[.*'lqr'.*'zero'\]"):
        make_policy("nope", make())


def test_arguments_a_policy_does_not_take_are_a_value_error():
    with pytest.raises(ValueError, match="'zero'.*does not take"):
        make_policy("zero", make(), gain=2.0)


def test_register_policy(clean_registry):
    register_policy("mine", f"{__name__}:FakeSwingUp")
    register_policy("mine-too", lambda env, torque=0.2: FakeSwingUp(env, torque))
    assert make_policy("mine", make(), torque=0.3).torque == 0.3
    assert make_policy("mine-too", make()).torque == 0.2
    with pytest.raises(ValueError, match="already registered"):
        register_policy("mine", "x:y")
    register_policy("mine", "rip_gym.policies.base:ZeroPolicy", overwrite=True)
    assert type(make_policy("mine", make())).__name__ == "ZeroPolicy"
    for bad in ["no_colon", "a:b:c", "", 3]:
        with pytest.raises(ValueError):
            register_policy("bad", bad)
    register_policy("missing", "rip_gym.policies.base:Nothing")
    with pytest.raises(ImportError, match="no attribute 'Nothing'"):
        make_policy("missing", make())


def test_rip_gym_does_not_import_nmpc_or_control():
    code = (
        "import sys, rip_gym, rip_gym.policies, rip_gym.evaluation.evaluate, rip_gym.cli.main\n"
        "print(sorted(m for m in ('nmpc', 'control') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_nmpc_policies():
    nmpc_policy = pytest.importorskip("nmpc.policy")
    env = make()
    observed = pytest.importorskip("nmpc.observed")
    alone = make_policy("nmpc-alone", env, params={"m2": 0.05}, horizon=0.3, acceleration_noise=(5.0, 10.0))
    assert isinstance(alone, observed.ObservedNMPCPolicy)
    assert alone.nmpc.params.m2 == alone.observer.params.m2 == 0.05 and alone.nmpc.steps == 60
    washout = make_policy("nmpc-alone-washout", env)
    assert type(washout) is nmpc_policy.NMPCPolicy
    hybrid = make_policy("nmpc", env, params={"m2": 0.05}, swing_up={"horizon": 0.3}, capture={"angle": 0.25})
    assert isinstance(hybrid, HybridPolicy) and isinstance(hybrid.swing_up, nmpc_policy.NMPCPolicy)
    assert hybrid.swing_up.params.m2 == hybrid.balancer.params.m2 == 0.05
    assert hybrid.swing_up.steps == 60 and hybrid.capture.angle == 0.25


def test_nmpc_hands_over_to_the_balancer_and_stays_up():
    pytest.importorskip("nmpc.policy")
    env = make()
    hybrid = make_policy("nmpc", env)
    for seed in range(2):
        result = run_episode(env, hybrid, seed=seed)
        assert BALANCE in result.modes
        assert result.modes[-1] == BALANCE
        assert upright_error(result.states[-200:]).max() < 0.1
