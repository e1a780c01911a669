"""The paper's NMPC (Section 3): shift, equilibrium input, penalty, Newton step, safeguards,
errors, and the closed-loop swing-up."""

import gymnasium as gym
import numpy as np
import pytest

import rip_gym
from nmpc import NMPCPolicy, equilibrium_input
from nmpc.hybrid import TRAVEL_SHARE
from nmpc.receding import shift_k
from rip_gym.model.angles import wrap
from rip_gym.model.discrete import rollout, terminal_sensitivity
from rip_gym.model.dynamics import UPRIGHT, mass_matrix, momenta
from rip_gym.model.params import get_params
from rip_gym.model.shooting import horizon_steps, momentum_weight, newton_direction, newton_step, penalty
from rip_gym.policies.balancer import STATE_MAX, LQRBalancer
from rip_gym.policies.registry import make_policy
from test_energy import largest_arm_angle_and_swing_up

DT = 0.005
K = get_params("default").packed()
XD = momenta(UPRIGHT, K)
HANGING = np.array([0.0, -np.pi / 2, 0.0, 0.0])
IDEAL = dict(encoder_counts=None, velocity_estimator="exact", obs_mode="angles")


def make_env(**kw):
    return gym.make(rip_gym.ENV_ID, **kw)


def merit(x0, u, gamma=0.45, u_max=0.1, tau=None):
    """‖e‖² + z recomputed from scratch, independently of the kernels; with τ the weighted
    merit: the momentum errors as rate errors at the target, M(θ_d)⁻¹ e_p, times τ."""
    X, _, _ = rollout(x0, u, K, DT, "euler", jacobians=False)
    e = X[-1] - XD
    e[:2] = (e[:2] + np.pi) % (2 * np.pi) - np.pi
    if tau is not None:
        e[2:] = tau * np.linalg.solve(mass_matrix(np.pi / 2, get_params("default")), e[2:])
    excess = np.maximum(np.abs(u) - u_max, 0.0)
    return float(e @ e + gamma * np.sum(excess**2))


def random_case(rng, M=80):
    state = np.array([rng.uniform(-np.pi, np.pi), rng.uniform(-np.pi, np.pi), *rng.normal(0, 3, 2)])
    return momenta(state, K), rng.normal(0, 0.2, M)


# --- shift and equilibrium input ----------------------------------------------------


def test_shift_drops_first_and_appends_ud():
    u = np.arange(5.0)
    shift_k(u, 0.25)
    np.testing.assert_array_equal(u, [1, 2, 3, 4, 0.25])


@pytest.mark.parametrize("merit_name", ["plain", "weighted"])
def test_policy_step_is_newton_step_then_saturate_then_shift(merit_name):
    env = make_env(**IDEAL)
    pol = NMPCPolicy(env, merit=merit_name, velocity_weight=0.2)
    rng = np.random.default_rng(1)
    pol._u[:] = rng.normal(0, 0.3, pol.steps)
    u_before = pol.input_sequence
    state = np.array([0.3, -1.0, 2.0, -5.0])
    weight = momentum_weight(K, np.pi / 2, 0.2) if merit_name == "weighted" else None
    v, _ = newton_step(K, momenta(state, K), u_before, DT, XD, weight=weight)
    torque = pol.act(state)
    assert torque == pytest.approx(np.clip(v[0], -0.45, 0.45), abs=1e-12)
    np.testing.assert_allclose(pol.input_sequence[:-1], v[1:], atol=1e-12)
    assert pol.input_sequence[-1] == pol.equilibrium_input


@pytest.mark.parametrize("method", ["euler", "rk4"])
def test_equilibrium_input_is_a_fixed_point_of_the_discrete_map(method):
    ud, residual = equilibrium_input(K, XD, DT, method)
    X, _, _ = rollout(XD, np.full(50, ud), K, DT, method, jacobians=False)
    assert abs(ud) < 1e-12  # upright at rest needs no torque
    assert residual < 1e-15
    np.testing.assert_allclose(X, np.broadcast_to(XD, X.shape), atol=1e-14)


def test_equilibrium_input_is_least_squares_for_a_non_equilibrium():
    # Arm momentum p1 > 0 at the top: only the viscous term acts on p1, so the input
    # that holds p1 is Fv1·θ̇1; the angles still move, which no input can stop.
    xd = XD + np.array([0.0, 0.0, 1e-3, 0.0])
    ud, residual = equilibrium_input(K, xd, DT)
    X, _, B = rollout(xd, np.array([ud]), K, DT, "euler")
    r = X[1] - xd
    assert abs(B[0] @ r) < 1e-18  # normal equation of the least-squares problem
    assert residual > 0


def test_policy_targets_upright_at_rest():
    pol = NMPCPolicy(make_env())
    np.testing.assert_allclose(pol.target, [0.0, np.pi / 2, 0.0, 0.0])
    assert pol.equilibrium_residual < 1e-15 and abs(pol.equilibrium_input) < 1e-12


# --- penalty --------------------------------------------------------------------------


def test_penalty_value_and_gradient_against_finite_differences():
    rng = np.random.default_rng(0)
    u = rng.uniform(-0.5, 0.5, 200)
    u = u[np.abs(np.abs(u) - 0.1) > 1e-3]  # away from the kinks at ±u_max
    gamma, u_max = 0.45, 0.1
    z, G = penalty(u, gamma, u_max)
    assert z == pytest.approx(gamma * np.sum(np.maximum(np.abs(u) - u_max, 0) ** 2), rel=1e-14)
    h = 1e-6
    fd = np.array([(penalty(u + h * e, gamma, u_max)[0] - penalty(u - h * e, gamma, u_max)[0]) / (2 * h)
                   for e in np.eye(len(u))])  # fmt: skip
    np.testing.assert_allclose(G, fd, atol=1e-8)
    inside = np.abs(u) <= u_max
    assert np.all(G[inside] == 0) and np.all(np.sign(G[~inside]) == np.sign(u[~inside]))


def test_penalty_is_zero_within_the_bound():
    z, G = penalty(np.linspace(-0.1, 0.1, 11), 0.45, 0.1)
    assert z == 0 and not G.any()


# --- Newton direction and Armijo ------------------------------------------------------


def sensitivity(x0, u):
    X, A, B = rollout(x0, u, K, DT, "euler")
    e = X[-1] - XD
    e[:2] = wrap(e[0]), wrap(e[1])
    return terminal_sensitivity(A, B), e


def test_newton_direction_zeroes_the_linearized_error_when_unconstrained():
    u = np.zeros(80)
    S, e = sensitivity(momenta(HANGING, K), u)
    z, G = penalty(u, 0.45, 0.1)
    assert z == 0
    d, delta = newton_direction(S, G, e, z)
    assert delta > 0
    assert np.linalg.norm(e + S @ d) < 1e-6 * np.linalg.norm(e)
    # Minimum norm: d lies in the row space of S, so it matches the pseudo-inverse.
    np.testing.assert_allclose(d, -np.linalg.pinv(S) @ e, rtol=1e-5, atol=1e-9)


def test_newton_direction_with_penalty_row_is_the_minimum_norm_solution():
    rng = np.random.default_rng(3)
    x0, u = random_case(rng)
    u[:10] = 0.3  # penalty active
    S, e = sensitivity(x0, u)
    z, G = penalty(u, 0.45, 0.1)
    d, _ = newton_direction(S, G, e, z)
    J, r = np.vstack([S, G]), np.r_[e, z]
    assert np.linalg.norm(r + J @ d) < 1e-6 * np.linalg.norm(r)
    np.testing.assert_allclose(d, -np.linalg.pinv(J) @ r, rtol=1e-5, atol=1e-9)


def test_armijo_step_strictly_decreases_the_merit():
    rng = np.random.default_rng(7)
    steps = []
    for _ in range(40):
        x0, u = random_case(rng)
        v, info = newton_step(K, x0, u, DT, XD)
        steps.append(info["step"])
        assert info["merit"] == pytest.approx(merit(x0, u), rel=1e-10)
        if info["step"] > 0:
            assert info["merit_after"] < info["merit"]
            assert merit(x0, v) == pytest.approx(info["merit_after"], rel=1e-10)
            assert info["armijo_iterations"] == 1 - np.log2(info["step"])
        else:
            np.testing.assert_array_equal(v, u)  # no decrease found: sequence kept
    assert min(steps) < 1 and sum(s > 0 for s in steps) >= 30  # halving was exercised


def test_weighted_merit_counts_momentum_errors_as_rate_errors_and_keeps_the_direction():
    rng = np.random.default_rng(7)
    tau = 0.1
    W = momentum_weight(K, np.pi / 2, tau)
    np.testing.assert_allclose(W @ mass_matrix(np.pi / 2, get_params("default")), tau * np.eye(2), atol=1e-15)
    differ = 0
    for _ in range(40):
        x0, u = random_case(rng)
        v, info = newton_step(K, x0, u, DT, XD, weight=W)
        plain, plain_info = newton_step(K, x0, u, DT, XD)
        assert info["merit"] == pytest.approx(merit(x0, u, tau=tau), rel=1e-10)
        assert info["error_norm"] == plain_info["error_norm"]  # the diagnostics' ‖e‖ stays plain
        if info["step"] > 0:
            assert info["merit_after"] < info["merit"]
            assert merit(x0, v, tau=tau) == pytest.approx(info["merit_after"], rel=1e-10)
        if info["step"] > 0 and plain_info["step"] > 0:
            # The same direction: the two steps differ only in their length η.
            np.testing.assert_allclose((v - u) / info["step"], (plain - u) / plain_info["step"], rtol=1e-12, atol=1e-14)
        differ += info["step"] != plain_info["step"]
    assert differ > 0  # the weight changes the accepted step somewhere
    with pytest.raises(ValueError, match="weight"):
        newton_step(K, x0, u, DT, XD, weight=np.eye(3))


def test_sequence_is_kept_when_no_step_decreases_the_merit():
    # With min_step = 1 only the full Newton step is tried; where it overshoots, the
    # sequence must stay as it was rather than let the predicted error grow.
    rng = np.random.default_rng(7)
    kept = 0
    for _ in range(40):
        x0, u = random_case(rng)
        v, info = newton_step(K, x0, u, DT, XD, min_step=1.0)
        if info["step"] == 0:
            kept += 1
            np.testing.assert_array_equal(v, u)
            assert info["merit_after"] == info["merit"] and info["armijo_iterations"] == 1
    assert kept > 0


def test_at_the_target_the_step_changes_nothing():
    v, info = newton_step(K, XD, np.zeros(80), DT, XD)
    assert info["merit"] < 1e-30 and np.abs(v).max() < 1e-12


@pytest.mark.parametrize(
    "S",
    [
        np.zeros((4, 80)),
        np.vstack([np.ones(80), np.ones(80), np.ones(80) * 1e-30, np.zeros(80)]),  # rank 1
        np.vstack([np.ones(80), np.ones(80) * (1 + 1e-15), np.arange(80.0), np.arange(80.0)]),
        np.full((4, 80), 1e-300),
        np.full((4, 80), 1e150),
        np.full((4, 80), np.nan),
        np.full((4, 80), np.inf),
    ],
    ids=["zero", "rank1", "nearly-dependent", "tiny", "huge", "nan", "inf"],
)
def test_ill_conditioned_gradient_gives_a_finite_direction(S):
    G = np.zeros(80)
    d, delta = newton_direction(S, G, np.array([1.0, -2.0, 0.1, 0.3]), 0.0)
    assert np.all(np.isfinite(d))
    assert delta > 0 or not d.any()


def test_blown_up_predictions_never_give_nan():
    v, info = newton_step(K, XD, np.full(80, 1e200), DT, XD)
    assert np.all(np.isfinite(v)) and np.isfinite(info["step"])


# --- the policy: errors and bookkeeping -----------------------------------------------


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"horizon": 0.001}, "shorter than one sample"),
        ({"horizon": 0.004}, "shorter than one sample"),
        ({"horizon": np.nan}, "horizon"),
        ({"horizon": np.inf}, "horizon"),
        ({"horizon": -0.4}, "horizon"),
        ({"gamma": 0.0}, "gamma"),
        ({"gamma": -1.0}, "gamma"),
        ({"gamma": np.nan}, "gamma"),
        ({"u_max": 0.0}, "u_max"),
        ({"u_max": -0.1}, "u_max"),
        ({"saturation": 0.0}, "saturation"),
        ({"damping": 0.0}, "damping"),
        ({"min_step": 2.0}, "min_step"),
        ({"method": "midpoint"}, "method"),
        ({"horizon_near": 0.8}, "must not exceed"),
        ({"horizon_near": 0.0}, "horizon_near"),
        ({"pendulum_branch": "nearest"}, "pendulum_branch"),
        ({"merit": "scaled"}, "merit"),
        ({"merit": "weighted", "velocity_weight": 0.0}, "velocity_weight"),
        ({"params": "no-such-preset"}, "preset"),
    ],
)
def test_bad_settings_raise_value_error(kwargs, match):
    with pytest.raises(ValueError, match=match):
        NMPCPolicy(make_env(), **kwargs)


@pytest.mark.parametrize("dt", [0.0, -0.005, np.nan, np.inf])
def test_bad_dt_raises_value_error(dt):
    with pytest.raises(ValueError, match="dt"):
        horizon_steps(0.4, dt)


def test_horizon_steps():
    assert horizon_steps(0.4, 0.005) == 80 and horizon_steps(0.005, 0.005) == 1
    assert horizon_steps(3 * 0.1, 0.1) == 3  # 0.30000000000000004 / 0.1


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_state_or_observation_raises_value_error(bad):
    pol = NMPCPolicy(make_env(obs_mode="angles"))
    before = pol.input_sequence
    with pytest.raises(ValueError, match="finite"):
        pol.act(np.array([0.0, bad, 0.0, 0.0]))
    with pytest.raises(ValueError, match="finite"):
        pol.predict(np.array([0.0, 0.0, bad, 0.0], dtype=np.float32))
    np.testing.assert_array_equal(pol.input_sequence, before)
    with pytest.raises(ValueError, match="shape"):
        pol.act(np.zeros(3))


def test_reset_zeroes_the_sequence_and_info_has_the_diagnostics():
    pol = NMPCPolicy(make_env(obs_mode="angles"))
    pol.act(HANGING)
    info = pol.last_solve_info
    assert {"error_norm", "step", "armijo_iterations", "penalty", "damping", "horizon"} <= set(info)
    assert info["horizon"] == 80 and info["error_norm"] == pytest.approx(np.hypot(np.pi, 0.0))
    assert pol.input_sequence.any()
    pol.reset()
    assert not pol.input_sequence.any()


def test_model_parameters_are_the_policys_own():
    env = make_env(params="default")
    pol = NMPCPolicy(env, params="jung_wen_2003_printed")
    assert pol.params.Fv1 == 0.11409 and env.unwrapped.params.Fv1 == 0.01


def test_short_horizon_near_the_top():
    pol = NMPCPolicy(make_env(obs_mode="angles"), horizon_near=0.1, near_threshold=0.3)
    pol.act(np.array([0.0, np.pi / 2 + 0.2, 0.0, 0.0]))
    assert pol.last_solve_info["horizon"] == 20
    pol.act(np.array([0.0, np.pi / 2 - 0.4, 0.0, 0.0]))
    assert pol.last_solve_info["horizon"] == 80
    assert len(pol.input_sequence) == 80


# --- closed loop ----------------------------------------------------------------------


def swing_up_time(env, pol, seed, seconds=5.0):
    obs, _ = env.reset(seed=seed)
    pol.reset()
    for i in range(int(round(seconds / env.unwrapped.dt))):
        action, _ = pol.predict(obs)
        obs, _, _, _, info = env.step(action)
        assert abs(info["torque"]) <= 0.45 + 1e-12
        if abs(wrap(info["state"][1] - np.pi / 2)) < 0.2:
            return (i + 1) * env.unwrapped.dt
    return None


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_nmpc_alone_swings_up_with_ideal_sensing(seed):
    env = make_env(**IDEAL)
    t_up = swing_up_time(env, NMPCPolicy(env), seed)
    assert t_up is not None and t_up < 1.0  # measured: 0.45-0.47 s


def test_nmpc_stays_up_with_ideal_sensing():
    env = make_env(**IDEAL)
    pol = NMPCPolicy(env)
    obs, _ = env.reset(seed=0)
    err = []
    for _ in range(1000):
        obs, _, _, _, info = env.step(pol.predict(obs)[0])
        err.append(abs(wrap(info["state"][1] - np.pi / 2)))
    # Coulomb friction of the plant (not in the model) leaves a limit cycle of ~0.11 rad.
    assert max(err[400:]) < 0.2


def test_the_step_size_rule_wants_a_strict_decrease():
    from rip_gym.model.shooting import armijo_rule

    search = armijo_rule(lambda eta, args: args[0])  # every step leaves the merit as it was
    assert search((1.0,), 1.0, 1.0, 2.0**-10) == (0.0, 1.0, 11)  # none accepted: all 11 halvings tried
    assert search((0.999,), 1.0, 1.0, 2.0**-10) == (1.0, 0.999, 1)  # a decrease is taken at once
    assert search((float("nan"),), 1.0, 1.0, 0.25)[0] == 0.0  # a NaN is no decrease


# --- NMPC + balancer told the arm's travel ----------------------------------------------

#: Seeds of the default env on which the free arm goes beyond 1.5 rad.
SEEDS_BEYOND = [1, 4, 6]


def test_arm_travel_weighs_the_arm_in_the_balancer_and_nothing_else():
    env = make_env()
    told, free = make_policy("nmpc", env, arm_travel=1.5), make_policy("nmpc", env)
    expected = LQRBalancer(env, state_max=(1.5 / TRAVEL_SHARE, *STATE_MAX[1:]))
    np.testing.assert_array_equal(told.balancer.K, expected.K)
    np.testing.assert_array_equal(free.balancer.K, LQRBalancer(env).K)
    assert repr(told.swing_up) == repr(free.swing_up)
    own = make_policy("nmpc", env, arm_travel=1.5, balancer={"state_max": (1.0, 0.05, 10.0, 5.0)})
    np.testing.assert_array_equal(own.balancer.K, LQRBalancer(env, state_max=(1.0, 0.05, 10.0, 5.0)).K)


@pytest.mark.parametrize("seed", SEEDS_BEYOND)
def test_arm_travel_keeps_the_arm_within_it_and_still_swings_up(seed):
    env = make_env()
    free, up = largest_arm_angle_and_swing_up(make_policy("nmpc", env), seed)
    assert free > 1.5 and up  # the free arm goes beyond the travel asked for below
    held, up = largest_arm_angle_and_swing_up(make_policy("nmpc", env, arm_travel=1.5), seed)
    assert held < 1.5 and up


@pytest.mark.parametrize("travel", [-1.0, 0.0, np.nan, np.inf, "1.5"])
def test_bad_arm_travel_raises_naming_it(travel):
    with pytest.raises(ValueError, match=r"arm_travel must be .* > 0"):
        make_policy("nmpc", make_env(), arm_travel=travel)
