"""Iterative learning control (Section 2, Appendix A): bases, the model solve, the learning
update on a mismatched plant, saving and resuming, and the playback policies."""

import json

import gymnasium as gym
import numpy as np
import pytest
import scipy.signal

import rip_gym
from ilc import (
    ContinuousLaguerreBasis,
    FourierBasis,
    ILCHybridPolicy,
    ILCPolicy,
    ILCSettings,
    LaguerreBasis,
    LearningOptions,
    learn,
    load_run,
    make_basis,
    make_ilc_policy,
    solve_open_loop,
)
from ilc.learning import options_for, settings_for
from ilc.openloop import (
    HANGING,
    endpoint_error,
    gradient,
    model_trajectory,
    newton_direction_lambda,
    weighted_norm,
)
from ilc.openloop import _iterate as newton_iteration
from ilc.trials import centered_velocities, measured_states, run_trial, trial_env, trial_seed
from ilc.update import jacobians_along, learning_direction
from rip_gym.model.discrete import rollout
from rip_gym.model.dynamics import momenta
from rip_gym.model.shooting import first_step, penalty
from rip_gym.policies.balancer import LQRBalancer
from rip_gym.policies.hybrid import BALANCE, SWING_UP

SETTINGS = ILCSettings()
M2_PLUS_10 = {"params": {"m2": 0.04474 * 1.1}}


@pytest.fixture(scope="module")
def solution():
    return solve_open_loop(SETTINGS)


# --- bases ----------------------------------------------------------------------------


@pytest.mark.parametrize("a, n", [(0.9, 10), (0.5, 6), (0.95, 20)])
def test_laguerre_is_orthonormal_over_a_long_horizon(a, n):
    psi = LaguerreBasis(n, a).matrix(3000)
    np.testing.assert_allclose(psi.T @ psi, np.eye(n), atol=1e-10)


@pytest.mark.parametrize("a", [0.9, 0.6])
def test_laguerre_recursion_is_the_impulse_response_of_its_z_transform(a):
    """ψ_i,k = (−1)^i × the impulse response from k = 0 of
    √(1−a²)/(1 − a z⁻¹) · ((z⁻¹ − a)/(1 − a z⁻¹))^i, by a cascade of first-order lfilters
    (one high-order filter with a repeated pole loses digits)."""
    n, M = 10, 400
    psi = LaguerreBasis(n, a).matrix(M)
    impulse = np.zeros(M)
    impulse[0] = 1.0
    h = scipy.signal.lfilter([np.sqrt(1 - a * a)], [1.0, -a], impulse)
    for i in range(n):
        np.testing.assert_allclose(psi[:, i], (-1) ** i * h, atol=1e-12)
        h = scipy.signal.lfilter([-a, 1.0], [1.0, -a], h)
    # L_0 (k = 0) is √(1 − a²) (1, a, a², …), as Appendix A prints it.
    np.testing.assert_allclose(psi[0], np.sqrt(1 - a * a) * a ** np.arange(n), rtol=1e-14)


def test_laguerre_omega_as_printed():
    omega = LaguerreBasis(4, 0.9).omega()
    a = 0.9
    expected = np.array(
        [
            [a, 0, 0, 0],
            [a * a - 1, a, 0, 0],
            [a * (a * a - 1), a * a - 1, a, 0],
            [a * a * (a * a - 1), a * (a * a - 1), a * a - 1, a],
        ]
    )
    np.testing.assert_allclose(omega, expected, rtol=1e-14)


@pytest.mark.parametrize("n, M", [(10, 300), (7, 7), (1, 5)])
def test_fourier_is_orthonormal_over_the_horizon(n, M):
    psi = FourierBasis(n).matrix(M)
    assert psi.shape == (M, n)
    np.testing.assert_allclose(psi.T @ psi, np.eye(n), atol=1e-12)


def test_held_laguerre_advances_the_recursion_every_k_samples_and_stays_orthonormal():
    plain, held = LaguerreBasis(6, 0.8).matrix(40), LaguerreBasis(6, 0.8, hold=3).matrix(120)
    np.testing.assert_allclose(held[::3], plain / np.sqrt(3))
    np.testing.assert_array_equal(held[1::3], held[::3])
    long = LaguerreBasis(6, 0.8, hold=3).matrix(3000)
    np.testing.assert_allclose(long.T @ long, np.eye(6), atol=1e-10)


def test_continuous_laguerre_is_appendix_a_sampled():
    # Eq. 18: F_i(s) = √(2p) (s − p)^(i−1) / (s + p)^i; its impulse response, sampled, times √ts.
    p, ts = 7.0, 0.005
    psi = ContinuousLaguerreBasis(4, p, ts).matrix(400)
    for i in range(4):
        num = np.sqrt(2 * p) * np.poly(np.full(i, p)) if i else [np.sqrt(2 * p)]
        _, y = scipy.signal.impulse((num, np.poly(np.full(i + 1, -p))), T=np.arange(400) * ts)
        np.testing.assert_allclose(psi[:, i], np.sqrt(ts) * y, atol=1e-6)
    dense = ContinuousLaguerreBasis(4, p, 1e-4).matrix(40000)
    np.testing.assert_allclose(dense.T @ dense, np.eye(4), atol=2e-3)
    with pytest.raises(ValueError, match="sampled every 0.004 s, the settings' dt is 0.005 s"):
        ILCSettings(basis=ContinuousLaguerreBasis(4, p, 0.004))


def test_basis_settings_round_trip_and_bad_input():
    for basis in (
        LaguerreBasis(12, 0.8),
        LaguerreBasis(5, 0.9, hold=2),
        ContinuousLaguerreBasis(3, 9.0, 0.004),
        FourierBasis(5),
    ):
        assert make_basis(json.loads(json.dumps(basis.settings()))) == basis
    with pytest.raises(ValueError, match="pole"):
        LaguerreBasis(10, 1.0)
    with pytest.raises(ValueError, match="n_functions"):
        FourierBasis(0)
    with pytest.raises(ValueError, match="hold must be an integer >= 1"):
        LaguerreBasis(10, 0.9, hold=0)
    with pytest.raises(ValueError, match="pole must be a finite number > 0"):
        ContinuousLaguerreBasis(10, -1.0, 0.005)
    with pytest.raises(ValueError, match="unknown basis kind"):
        make_basis({"kind": "wavelet"})
    with pytest.raises(ValueError, match="horizon"):
        FourierBasis(10).matrix(5)


# --- the model solve ------------------------------------------------------------------


def _model_error(lam, settings):
    return endpoint_error(model_trajectory(lam, settings)[-1], settings)


@pytest.mark.parametrize("method, arm_target", [("euler", None), ("rk4", None), ("euler", 0.3)])
def test_gradient_matches_finite_differences_of_the_rollout(method, arm_target):
    settings = SETTINGS.replace(method=method, arm_target=arm_target)
    lam = np.random.default_rng(3).normal(0, 0.3, settings.basis.n_functions)
    X, A, B = rollout(
        momenta(HANGING, settings.params), settings.psi() @ lam, settings.packed, settings.dt, method
    )
    L = gradient(A, B, X[-1], settings.psi(), settings)
    h = 1e-6
    fd = np.stack(
        [
            (_model_error(lam + h * v, settings) - _model_error(lam - h * v, settings)) / (2 * h)
            for v in np.eye(len(lam))
        ],
        axis=1,
    )
    np.testing.assert_allclose(L, fd, rtol=1e-5, atol=1e-6 * np.abs(fd).max())
    assert np.all(L[0] == 0) == (arm_target is None)


def test_penalty_and_its_gradient_in_lambda():
    settings = SETTINGS.replace(u_max=0.1)
    psi = settings.psi()
    lam = np.random.default_rng(0).normal(0, 0.5, psi.shape[1])
    u = psi @ lam
    z, grad_u = penalty(u, settings.gamma, settings.u_max)
    excess = np.maximum(np.abs(u) - settings.u_max, 0.0)
    assert z == pytest.approx(settings.gamma * np.sum(excess**2), rel=1e-12)
    assert z > 0
    h = 1e-7
    fd = [
        (penalty(psi @ (lam + h * v), 0.45, 0.1)[0] - penalty(psi @ (lam - h * v), 0.45, 0.1)[0]) / (2 * h)
        for v in np.eye(len(lam))
    ]
    np.testing.assert_allclose(psi.T @ grad_u, fd, rtol=1e-6)
    assert penalty(np.full(5, 0.05), 0.45, 0.1) == (0.0, pytest.approx(np.zeros(5)))


def test_newton_direction_is_the_minimum_norm_solution():
    rng = np.random.default_rng(1)
    settings = SETTINGS.replace(u_max=0.1)
    psi = settings.psi()
    lam = rng.normal(0, 0.5, psi.shape[1])
    L = rng.normal(size=(4, psi.shape[1]))
    L[0] = 0.0  # the free arm's row, which the solve must drop
    e = rng.normal(size=4)
    e[0] = 0.0
    d, z = newton_direction_lambda(L, e, lam, psi, settings)
    G = psi.T @ penalty(psi @ lam, settings.gamma, settings.u_max)[1]
    J, r = np.vstack([L[1:], G]), -np.append(e[1:], z)
    np.testing.assert_allclose(J @ d, r, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(d, np.linalg.pinv(J) @ r, rtol=1e-6, atol=1e-9)


def _merit(lam, settings):
    z = penalty(settings.psi() @ lam, settings.gamma, settings.u_max)[0]
    return weighted_norm(_model_error(lam, settings), settings) ** 2 + z, z


def test_armijo_halves_the_step_until_the_merit_decreases():
    settings = SETTINGS
    x0 = momenta(HANGING, settings.params)
    psi = settings.psi()
    for seed in range(20):  # a random start where the full Newton step does not decrease the merit
        lam = np.random.default_rng(seed).normal(0, 0.5, settings.basis.n_functions)
        merit, z = _merit(lam, settings)
        e = _model_error(lam, settings)
        step, lam1, e1, _, merit1 = newton_iteration(lam, e, z, merit, psi, settings, x0)
        if 0 < step < 1:
            break
    assert 0 < step < 1 and np.log2(step) == round(np.log2(step)) and merit1 < merit
    d = (lam1 - lam) / step
    larger = 1.0
    while larger > step:  # each rejected: no decrease
        assert _merit(lam + larger * d, settings)[0] >= merit
        larger /= 2
    assert merit1 == pytest.approx(_merit(lam1, settings)[0], rel=1e-12)
    np.testing.assert_allclose(e1, _model_error(lam1, settings), atol=1e-12)
    # Nothing decreases down to min_step: the iteration keeps λ and says so with η = 0.
    stuck = settings.replace(min_step=2 * step)
    assert newton_iteration(lam, e, z, merit, psi, stuck, x0)[0] == 0.0


def test_open_loop_solve_reaches_upright_at_rest(solution):
    assert solution.converged, solution.message
    assert solution.error_norms[-1] <= SETTINGS.tolerance < solution.error_norms[0]
    assert np.max(np.abs(solution.inputs)) <= SETTINGS.u_max + SETTINGS.input_tolerance
    end = solution.trajectory[-1]
    assert end[1] == pytest.approx(np.pi / 2, abs=1e-6) and np.abs(end[2:]).max() < 1e-4
    assert solution.trajectory.shape == (SETTINGS.steps + 1, 4) and SETTINGS.steps == 300


def test_open_loop_solve_reports_non_convergence_in_its_result():
    one = solve_open_loop(SETTINGS.replace(max_iterations=1))
    assert not one.converged and "max_iterations=1" in one.message
    assert one.iterations == 1 and one.error_norms[1] < one.error_norms[0]
    blown = solve_open_loop(SETTINGS, initial=np.full(SETTINGS.basis.n_functions, 1e6))
    assert not blown.converged and "not finite" in blown.message


def test_settings_round_trip_and_validation():
    settings = SETTINGS.replace(basis=FourierBasis(8), arm_target=1.0, params={"m2": 0.05})
    again = ILCSettings.from_dict(json.loads(json.dumps(settings.to_dict())))
    assert again == settings
    with pytest.raises(ValueError, match="method"):
        SETTINGS.replace(method="midpoint")
    with pytest.raises(ValueError, match="unknown ILC settings"):
        ILCSettings.from_dict({"horizon": 1.5, "N": 3})


# --- learning on the plant ------------------------------------------------------------


def test_jacobians_along_a_trajectory_are_the_rollouts():
    u = np.random.default_rng(2).normal(0, 0.2, 50)
    for method in ("euler", "rk4"):
        X, A, B = rollout(momenta(HANGING, SETTINGS.params), u, SETTINGS.packed, SETTINGS.dt, method)
        A2, B2 = jacobians_along(X, u, SETTINGS.packed, SETTINGS.dt, method)
        np.testing.assert_allclose(A2, A, rtol=1e-13, atol=1e-15)
        np.testing.assert_allclose(B2, B, rtol=1e-13, atol=1e-15)


def test_measured_states_unwrap_and_centered_rates():
    t = np.arange(40) * 0.005
    angle = 3.0 + 20.0 * t + 100.0 * t**2  # passes π: wrapped readings jump
    obs = np.stack([angle, -angle, np.zeros_like(t), np.zeros_like(t)], axis=1)
    obs[:, :2] = (obs[:, :2] + np.pi) % (2 * np.pi) - np.pi
    Y = centered_velocities(measured_states(obs), 0.005)
    np.testing.assert_allclose(Y[:, 0], angle, atol=1e-12)
    np.testing.assert_allclose(Y[1:-1, 2], 20.0 + 200.0 * t[1:-1], atol=1e-9)  # exact for a parabola
    np.testing.assert_allclose(Y[1:-1, 3], -(20.0 + 200.0 * t[1:-1]), atol=1e-9)


@pytest.fixture(scope="module")
def mismatched():
    options = LearningOptions()
    env = trial_env(SETTINGS, options, {**M2_PLUS_10, "encoder_counts": None})
    yield env, LQRBalancer(env, params=SETTINGS.params)
    env.close()


def test_learning_update_reduces_the_measured_error_on_a_mismatched_plant(solution, mismatched):
    """m2 + 10 %, Coulomb friction, Euler rates: the model's swing-up misses the top;
    a step along the update direction (in its linear range) brings it closer."""
    env, balancer = mismatched
    first = run_trial(env, solution.coefficients, SETTINGS, 0, balancer, start=HANGING)
    assert first.trial.error_norm > 1.0 and not first.trial.captured
    d, e, _ = learning_direction(solution.coefficients, first.measured, first.episode.torques, SETTINGS)
    np.testing.assert_array_equal(e, first.trial.end_error)
    options = LearningOptions()
    eta = options.step * first_step(SETTINGS.psi() @ d, options.max_input_step)  # the learning's step
    second = run_trial(env, solution.coefficients + eta * d, SETTINGS, 0, balancer, start=HANGING)
    assert second.trial.error_norm < 0.7 * first.trial.error_norm


def test_trials_measure_and_capture(solution, mismatched):
    env, balancer = mismatched
    record = run_trial(env, solution.coefficients, SETTINGS, 7, balancer)
    assert record.trial.seed == 7 and record.measured.shape == (1001, 4)
    # The playback is the input, saturated (to float32 precision: the action's dtype).
    np.testing.assert_allclose(
        record.episode.torques[:300], np.clip(solution.inputs, -0.45, 0.45), rtol=0, atol=1e-7
    )
    assert set(record.episode.modes[:300]) == {SWING_UP}  # no hand-over during the playback
    assert record.trial.captured == (
        record.episode.modes[-1] == BALANCE and record.trial.capture_time is not None
    )


def test_learn_saves_loads_and_resumes_to_the_same_trials(tmp_path):
    path = tmp_path / "run.json"
    options = LearningOptions(max_trials=3, stop_on_capture=False, duration=2.0)
    whole = learn(SETTINGS, options, M2_PLUS_10, seed=4, progress=False)
    part = learn(
        SETTINGS, LearningOptions(max_trials=1, stop_on_capture=False, duration=2.0), M2_PLUS_10, 4, path
    )
    assert len(part.trials) == 1 and len(load_run(path).trials) == 1
    resumed = learn(SETTINGS, options, M2_PLUS_10, seed=4, path=path, progress=False)
    assert [t.to_dict() for t in resumed.trials] == [t.to_dict() for t in whole.trials]
    loaded = load_run(path)
    assert [t.to_dict() for t in loaded.trials] == [t.to_dict() for t in whole.trials]
    assert loaded.settings == SETTINGS and loaded.env_kwargs["params"] == M2_PLUS_10["params"]
    np.testing.assert_allclose(loaded.feedforward(), SETTINGS.psi() @ loaded.learned_trial().coefficients)
    assert [t.seed for t in loaded.trials] == [trial_seed(4, i) for i in range(3)]
    with pytest.raises(ValueError, match="other settings"):
        learn(SETTINGS, options, M2_PLUS_10, seed=5, path=path)
    assert not list(tmp_path.glob(".*.tmp"))  # written atomically, no leftovers


# --- playback -------------------------------------------------------------------------


def _env(**kw):
    return gym.make(rip_gym.ENV_ID, obs_mode="angles", **kw)


def test_ilc_policy_plays_back_by_step_count_then_holds_zero():
    policy = ILCPolicy(_env(), [0.1, -0.2, 0.45])
    state = np.zeros(4)
    assert [policy.act(state) for _ in range(5)] == [0.1, -0.2, 0.45, 0.0, 0.0]
    policy.reset()
    action, _ = policy.predict(np.zeros(4, dtype=np.float32))
    assert action[0] == pytest.approx(0.1 / 0.45)
    with pytest.raises(ValueError, match="finite"):
        ILCPolicy(_env(), [0.1, np.nan])


def test_ilc_hybrid_waits_for_the_playback_then_hands_over():
    env = _env()
    policy = ILCHybridPolicy(env, [0.2] * 3)
    upright = np.array([0.0, np.pi / 2, 0.0, 0.0])  # inside the capture region all along
    torques = [policy.act(upright) for _ in range(3)]
    assert torques == [0.2] * 3 and policy.mode == SWING_UP
    policy.act(upright)
    assert policy.mode == BALANCE
    policy.reset()
    assert policy.playback.step == 0 and policy.mode == SWING_UP


def test_make_ilc_policy_from_a_run_file(tmp_path):
    path = tmp_path / "run.json"
    run = learn(
        SETTINGS, LearningOptions(max_trials=1, duration=2.0), M2_PLUS_10, seed=0, path=path, progress=False
    )
    policy = make_ilc_policy(_env(**M2_PLUS_10), path)
    np.testing.assert_allclose(policy.playback.inputs, run.feedforward())
    with pytest.raises(ValueError, match="dt"):
        make_ilc_policy(_env(dt=0.004, **M2_PLUS_10), path)
    with pytest.raises(ValueError, match="params.m2"):  # learned on another plant
        make_ilc_policy(_env(), path)


def test_the_update_linearizes_along_the_applied_input_not_the_commanded():
    # With RK4 the step's Jacobians depend on the input (Euler's do not), so a trial whose
    # input saturated must be linearized at the torque the plant received.
    from ilc.openloop import HANGING as START
    from rip_gym.sim.plant import simulate

    settings = SETTINGS.replace(method="rk4")
    psi = settings.psi() if callable(settings.psi) else settings.psi
    coefficients = 3.0 * solve_open_loop(settings).coefficients
    commanded = psi @ coefficients
    applied = np.clip(commanded, -0.45, 0.45)
    assert np.abs(commanded).max() > 0.6  # it saturates
    measured = simulate(START, applied, settings.params, settings.dt)
    along_applied, *_ = learning_direction(coefficients, measured, applied, settings)
    along_commanded, *_ = learning_direction(coefficients, measured, commanded, settings)
    assert np.max(np.abs(along_applied - along_commanded)) > 1e-3 * np.max(np.abs(along_applied))


# --- preset=paper (issue 10, item 4) ---------------------------------------------------


def test_the_paper_preset_is_section_5_1_read_per_sample():
    env = _env()
    paper, default = settings_for(env, "paper"), settings_for(env)
    assert (paper.horizon, paper.dt, paper.steps, paper.gamma, paper.u_max) == (1.5, 0.005, 300, 0.45, 0.45)
    assert paper.basis == LaguerreBasis(10, 0.9, hold=1)  # a = 0.9 per 5 ms sample
    assert default.basis == LaguerreBasis(30, 0.9)  # the default is left as it is
    assert options_for("paper").max_input_step is None and options_for("paper").step == 1.0
    assert options_for("default") == LearningOptions() and options_for("paper", max_trials=2).max_trials == 2
    for bad in (
        lambda: settings_for(env, "papers"),
        lambda: options_for("Paper"),
        lambda: make_ilc_policy(env, preset="x"),
    ):
        with pytest.raises(ValueError, match=r"unknown ILC preset .*allowed: \['default', 'paper'\]"):
            bad()


def test_the_paper_preset_fails_on_the_experiment_plant_as_documented():
    # The documented failure (ilc.learning, docs/controllers/ilc.md): at a = 0.9 per sample the ten
    # functions die out by 1.0 s of the 1.5 s horizon, the model solve stalls far from
    # upright, and learning on the experiment plant does not capture within 3 iterations.
    from experiments.ilc_paper import score_ilc
    from experiments.plants import experiment_env

    paper = settings_for(_env(), "paper")
    energy = np.cumsum(paper.psi()[:, -1] ** 2) / np.sum(paper.psi()[:, -1] ** 2)
    assert np.searchsorted(energy, 0.99) == 199
    solved = solve_open_loop(paper)
    assert not solved.converged and "stalled" in solved.message and solved.error_norms[-1] > 1.0
    score = score_ilc(None, experiment_env(velocity_estimator="euler"), [0], "paper")
    assert score["captured_within_3"] == 0.0 and not score["solve_converged"]
    # Laguerre against Fourier at the paper's N = 10 (claim (f)): Fourier captures.
    fourier = score_ilc(None, experiment_env(velocity_estimator="euler"), [0], "paper", "fourier")
    assert fourier["captured_within_3"] == 1.0 and fourier["max_abs_u"] < 0.45
