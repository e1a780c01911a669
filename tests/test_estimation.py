"""The estimators of ``rip_gym.estimation`` (issue 19) against the truth: the extended filter
converges on the exact model, equals the linear Kalman filter where the model is linear, the
"kalman" estimator is the balancer's filter bit for bit, a batch is n envs one at a time, and
bad settings are refused with what is allowed."""

import math

import gymnasium as gym
import numpy as np
import pytest

import rip_gym
from rip_gym.estimation import ESTIMATORS, make_estimator
from rip_gym.estimation.kalman import MEASURED, kalman_gain, upright_model, velocity_noise_input
from rip_gym.model.angles import wrap
from rip_gym.model.dynamics import mass_matrix
from rip_gym.model.params import get_params
from rip_gym.policies import make_policy
from rip_gym.policies.balancer import LQRBalancer
from rip_gym.policies.base import observations_to_states

NO_COULOMB = {"Fc1": 0.0, "Fc2": 0.0}
# the plant of the controllers' model: viscous friction only, RK4 at the sample, exact angles
EXACT = {"params": NO_COULOMB, "substeps": 1, "encoder_counts": None, "obs_mode": "angles"}


def excitation(k):
    """A torque (N·m) that swings the pendulum about its hanging position, the same every run."""
    return 0.25 * math.sin(2 * math.pi * 2.0 * k * 0.005) + 0.1 * math.sin(2 * math.pi * 7.3 * k * 0.005)


def track(estimator, env, steps, seed=0, start=None):
    """Estimation errors (steps, 4) against the true state of each sample, under :func:`excitation`."""
    obs, info = env.reset(seed=seed, options=None if start is None else {"state": start})
    errors = []
    for k in range(steps):
        estimate = estimator.estimate(observations_to_states(obs, env.unwrapped.obs_mode), np.array([k == 0]))
        error = estimate[0] - info["state"]
        errors.append(np.concatenate([wrap(error[:2]), error[2:]]))
        action = np.array([excitation(k) / 0.45], np.float32)
        estimator.applied(np.array([float(action[0]) * 0.45]))
        obs, _, _, _, info = env.step(action)
    return np.array(errors)


# the velocity error (rad/s) each model-based estimator reaches on the exact model: the UKF's
# points spread over its process noise, which leaves a bias of the model's curvature
CONVERGED = {"ekf": 1e-4, "ukf": 1e-3, "mhe": 1e-4}


@pytest.mark.parametrize("name", list(CONVERGED))
def test_each_model_based_estimator_converges_to_the_true_state_on_the_exact_model_without_noise(name):
    env = gym.make(rip_gym.ENV_ID, **EXACT)
    errors = track(make_estimator(name, env, params=NO_COULOMB), env, 400)
    assert np.abs(errors[0, 2:]).max() > 0.0  # it starts at the env's estimates (0), not the truth
    assert np.abs(errors[-100:, :2]).max() < 1e-5 and np.abs(errors[-100:, 2:]).max() < CONVERGED[name]


def test_the_mhe_with_a_window_of_one_sample_is_the_ekf():
    """Its cost is then the EKF's update as least squares, which one Gauss–Newton step solves."""
    env = gym.make(rip_gym.ENV_ID, obs_mode="angles")
    ekf, mhe = make_estimator("ekf", env), make_estimator("mhe", env, window=1, iterations=1)
    obs, _ = env.reset(seed=4)
    for k in range(300):
        measured, start = observations_to_states(obs, "angles"), np.array([k == 0])
        np.testing.assert_allclose(mhe.estimate(measured, start), ekf.estimate(measured, start), rtol=1e-9, atol=1e-9)
        torque = np.array([excitation(k)])
        ekf.applied(torque)
        mhe.applied(torque)
        obs, *_ = env.step(np.array([excitation(k) / 0.45], np.float32))


def test_the_mhe_with_the_ekfs_noise_in_its_window_estimates_what_the_ekf_does():
    """The full-information problem over the window, whose last state the EKF approximates:
    on a model this close to linear over 50 ms the two agree."""
    env = gym.make(rip_gym.ENV_ID, obs_mode="angles")
    errors = {name: track(make_estimator(name, env, disturbance_noise=0.1, **kw), env, 600)[100:]
              for name, kw in (("ekf", {}), ("mhe", {"window_noise": True}))}  # fmt: skip
    np.testing.assert_allclose(errors["mhe"][:, 2:], errors["ekf"][:, 2:], atol=0.02)
    np.testing.assert_allclose(np.sqrt(np.mean(errors["mhe"] ** 2, axis=0)),
                               np.sqrt(np.mean(errors["ekf"] ** 2, axis=0)), rtol=0.02)  # fmt: skip


def test_the_mhe_with_a_disturbance_state_beats_the_ekf_on_the_plant_with_coulomb_friction():
    env = gym.make(rip_gym.ENV_ID, obs_mode="angles")  # the default plant, 1024 counts
    rms = {name: np.sqrt(np.mean(track(make_estimator(name, env, disturbance_noise=0.1), env, 1200)[100:, 2:] ** 2))
           for name in ("ekf", "mhe")}  # fmt: skip
    assert rms["mhe"] < 0.85 * rms["ekf"]


def test_the_differences_converge_to_a_constant_speed():
    env = gym.make(rip_gym.ENV_ID, obs_mode="angles", encoder_counts=None)
    for name in ("euler", "washout"):
        estimator = make_estimator(name, env)
        speed = np.array([3.0, -7.0])
        for k in range(200):  # the arm turning and the pendulum rolling over, wrapped readings
            angles = wrap(speed * k * 0.005 + [0.1, -math.pi / 2])
            estimate = estimator.estimate(np.array([[*angles, 0.0, 0.0]]), np.array([k == 0]))
        np.testing.assert_allclose(estimate[0, 2:], speed, rtol=1e-9)
        np.testing.assert_allclose(estimate[0, :2], angles)  # neither filters the angles


def test_the_kalman_estimator_converges_on_its_own_linear_model():
    env = gym.make(rip_gym.ENV_ID, obs_mode="angles")
    estimator = make_estimator("kalman", env)
    Ad, Bd = upright_model(get_params(), 0.005)
    K = LQRBalancer(env).K[0]  # it holds the unstable linear plant near the upright
    x = np.array([0.2, 0.05, -1.0, 2.0])  # error coordinates about the upright, the arm at 0.2 rad
    for k in range(300):
        measured = np.array([[x[0], math.pi / 2 + x[1], 0.0, 0.0]])
        estimate = estimator.estimate(measured, np.array([k == 0]))[0]
        u = -K @ x + 0.1 * excitation(k)
        estimator.applied(np.array([u]))
        truth = x + [0.0, math.pi / 2, 0.0, 0.0]
        x = Ad @ x + Bd[:, 0] * u
    np.testing.assert_allclose(estimate, truth, atol=1e-9)


def test_the_ekf_at_the_upright_is_the_linear_kalman_filter():
    """Where the model is its linearization (at rest upright) the EKF's covariance converges to
    the steady-state Kalman filter's: P⁺ = (I − M C) P, in momenta instead of speeds."""
    env = gym.make(rip_gym.ENV_ID, obs_mode="angles")
    ekf = make_estimator("ekf", env, torque_noise=0.0)
    upright = np.array([[0.0, math.pi / 2, 0.0, 0.0]])
    for k in range(2000):
        ekf.estimate(upright, np.array([k == 0]))
        ekf.applied(np.zeros(1))
    Ad, _ = upright_model(get_params(), 0.005)
    QN = np.diag(np.square([10.0, 20.0]))
    RN = np.eye(2) * ekf.cfg[1]
    M, P, _ = kalman_gain(Ad, velocity_noise_input(0.005), MEASURED, QN, RN)
    T = np.eye(4)
    T[2:, 2:] = mass_matrix(math.pi / 2, get_params())  # (θ, θ̇) → (θ, p)
    expected = T @ ((np.eye(4) - M @ MEASURED) @ P) @ T.T
    np.testing.assert_allclose(ekf.covariance[0, :4, :4], expected, rtol=1e-5, atol=1e-12)
    np.testing.assert_allclose(make_estimator("kalman", env).M, M)  # the estimator's gain is that filter's


def test_the_ukf_at_the_upright_is_the_linear_kalman_filter():
    """Where the model is its linearization (at rest upright) the unscented prediction is the
    linear one, so the UKF's covariance converges to the EKF's and the steady-state filter's."""
    env = gym.make(rip_gym.ENV_ID, obs_mode="angles")
    ekf, ukf = make_estimator("ekf", env), make_estimator("ukf", env)
    upright = np.array([[0.0, math.pi / 2, 0.0, 0.0]])
    for k in range(2000):
        for f in (ekf, ukf):
            f.estimate(upright, np.array([k == 0]))
            f.applied(np.zeros(1))
    np.testing.assert_allclose(ukf.covariance, ekf.covariance, rtol=1e-4, atol=1e-12)  # the points spread 1 mrad


def test_the_kalman_estimator_is_the_balancers_filter_bit_for_bit():
    env = gym.make(rip_gym.ENV_ID, obs_mode="angles", max_episode_steps=300)
    balancer, estimator = LQRBalancer(env), make_estimator("kalman", env)
    obs, _ = env.reset(seed=3, options={"state": [0.3, math.pi / 2 + 0.12, 1.0, -2.0]})
    for k in range(300):
        measured = observations_to_states(obs, "angles")
        estimate = estimator.estimate(measured, np.array([k == 0]))[0]
        action, _ = balancer.predict(obs, episode_start=np.array([k == 0]))
        filtered = balancer.estimate
        np.testing.assert_array_equal(estimate, [*wrap(filtered[:2]), *filtered[2:]])
        estimator.applied(np.array([balancer.last_torque]))
        obs, *_ = env.step(action)


@pytest.mark.parametrize("name", list(ESTIMATORS))
def test_a_batch_of_estimates_is_n_envs_one_at_a_time_bit_for_bit(name):
    n, steps = 3, 150
    envs = [gym.make(rip_gym.ENV_ID, obs_mode="angles") for _ in range(n)]
    obs = np.array([env.reset(seed=i)[0] for i, env in enumerate(envs)])
    batch = make_estimator(name, envs[0])
    singles = [make_estimator(name, env) for env in envs]
    for k in range(steps):
        measured = observations_to_states(obs, "angles")
        starts = np.full(n, k == 0) if k != 90 else np.array([False, True, False])  # env 1 starts again
        together = batch.estimate(measured, starts)
        alone = np.array([s.estimate(measured[i : i + 1], starts[i : i + 1])[0] for i, s in enumerate(singles)])
        np.testing.assert_array_equal(together, alone)
        torques = np.array([excitation(k + 17 * i) for i in range(n)])
        batch.applied(torques)
        for i, s in enumerate(singles):
            s.applied(torques[i : i + 1])
        obs = np.array([env.step(np.array([t / 0.45], np.float32))[0] for env, t in zip(envs, torques)])


def test_an_estimators_batch_changes_its_size_only_where_every_env_starts():
    estimator = make_estimator("ekf", gym.make(rip_gym.ENV_ID))
    measured = np.tile([0.1, -1.5, 0.0, 0.0], (3, 1))
    estimator.estimate(measured, np.zeros(3, bool))  # a fresh estimator takes any size
    estimator.estimate(measured[:2], np.ones(2, bool))
    assert estimator.num_envs == 2
    with pytest.raises(ValueError, match="the estimator holds 2 envs; its batch may change to 3 only where every env"):
        estimator.estimate(measured, np.array([True, False, True]))


@pytest.mark.parametrize("name", ["ekf", "ukf", "mhe"])
def test_a_filter_that_stops_being_finite_starts_again_and_says_so(name):
    env = gym.make(rip_gym.ENV_ID, obs_mode="angles")
    ekf = make_estimator(name, env)
    measured = np.array([[0.1, -1.5, 0.0, 0.0]])
    ekf.estimate(measured, np.array([True]))
    assert list(ekf.restarted) == [False]
    ekf._rows[1][0, 2, 2] = np.inf  # a covariance gone
    estimate = ekf.estimate(measured, np.array([False]))
    assert np.all(np.isfinite(estimate)) and list(ekf.restarts) == [1] and list(ekf.restarted) == [True]
    np.testing.assert_allclose(estimate[0, :2], measured[0, :2], atol=1e-6)


def test_evaluate_reports_the_samples_at_which_the_estimator_started_again():
    from rip_gym.evaluation.evaluate import evaluate, format_report

    class Failing(rip_gym.estimation.ekf.ExtendedKalman):
        """The EKF whose covariance is lost at its 50th sample of each episode."""

        def _estimate(self, measured, starts, out):
            self.samples = np.where(starts, 0, getattr(self, "samples", 0) + 1)
            self._rows[1][self.samples == 50, 2, 2] = np.nan
            super()._estimate(measured, starts, out)

    env = {"max_episode_steps": 200}
    for batch in (1, None):
        report = evaluate(lambda e: make_policy("lqr", e, estimator=Failing(e)), env, episodes=2, progress=False,
                          batch=batch)  # fmt: skip
        assert [e["estimator_restarts"] for e in report["episodes"]] == [1, 1]
        assert report["aggregate"]["estimator_restarts"] == 2 and "restarts" in format_report(report)
    plain = evaluate("lqr", env, episodes=1, policy_kwargs={"estimator": "ekf"}, progress=False)
    assert plain["episodes"][0]["estimator_restarts"] == 0 and "restarts" not in format_report(plain)


def test_the_ekf_with_a_disturbance_state_carries_the_arms_coulomb_friction():
    env = gym.make(rip_gym.ENV_ID, obs_mode="angles", substeps=1)  # the default plant: Coulomb friction
    plain = track(make_estimator("ekf", env), env, 800)[200:]
    carried = make_estimator("ekf", env, disturbance_noise=0.05)
    with_d = track(carried, env, 800)[200:]
    rms = lambda e: np.sqrt(np.mean(e[:, 2] ** 2))  # noqa: E731, the arm's rate
    assert rms(with_d) < rms(plain)
    assert abs(carried.disturbance[0]) > 0.002  # it found a torque the model does not have


@pytest.mark.parametrize(
    "name, settings, message",
    [
        ("nope", {}, "unknown estimator 'nope'; allowed: euler, washout, kalman, ekf, ukf, mhe"),
        ("mhe", {"gain": 1}, "estimator 'mhe' does not take ['gain']; allowed: window, iterations, window_noise, params,"),
        ("mhe", {"window": 0}, "window must be an integer (int or NumPy integer; not bool), finite >= 1"),
        ("mhe", {"iterations": 1.5}, "iterations must be an integer"),
        ("mhe", {"window_noise": "yes"}, "window_noise must be True or False, got 'yes'"),
        ("ukf", {"angle_noise": -1.0}, "angle_noise must be one or two finite numbers > 0"),
        ("ekf", {"gain": 1}, "estimator 'ekf' does not take ['gain']; allowed: params, acceleration_noise"),
        ("euler", {"washout_cutoff": 100.0}, "allowed: none"),
        ("ekf", {"angle_noise": 0.0}, "angle_noise must be one or two finite numbers > 0"),
        ("ekf", {"torque_noise": -1.0}, "torque_noise must be a real number (int, float or NumPy real scalar; "
                                        "not bool or str), finite >= 0"),
        ("ekf", {"acceleration_noise": [1.0, math.nan]}, "acceleration_noise must be"),
        ("washout", {"washout_cutoff": 0.0}, "washout_cutoff"),
    ],
)
def test_bad_settings_are_refused_with_what_is_allowed(name, settings, message):
    env = gym.make(rip_gym.ENV_ID)
    with pytest.raises(ValueError, match=None) as err:
        make_estimator(name, env, **settings)
    assert message in str(err.value)


def test_a_policy_takes_an_estimator_by_name_or_with_settings_and_refuses_bad_ones():
    env = gym.make(rip_gym.ENV_ID, max_episode_steps=1600)
    policy = make_policy("nmpc", env, estimator={"name": "ekf", "disturbance_noise": 0.05})
    assert policy.estimator.name == "ekf" and policy.estimator.cfg[7] > 0
    obs, _ = env.reset(seed=0)
    for k in range(1600):
        action, _ = policy.predict(obs, episode_start=np.array([k == 0]))
        obs, _, terminated, _, info = env.step(action)
    assert abs(wrap(info["state"][1] - math.pi / 2)) < 0.1 and not terminated  # swung up and held
    with pytest.raises(ValueError, match="unknown estimator 'kf'; allowed: euler, washout, kalman, ekf, ukf, mhe"):
        make_policy("lqr", env, estimator="kf")
    with pytest.raises(ValueError, match="estimator must be a name or"):
        make_policy("lqr", env, estimator={"disturbance_noise": 0.05})
    with pytest.raises(ValueError, match="the estimator's dt 0.01 s is not the env's 0.005 s"):
        make_policy("lqr", env, estimator=make_estimator("ekf", gym.make(rip_gym.ENV_ID, dt=0.01)))
    with pytest.raises(ValueError, match="does not take these arguments.*allowed: .*estimator"):
        make_policy("lqr", env, gain=2.0, estimator="ekf")


def test_compensation_takes_the_estimated_disturbance_off_the_torque():
    env = gym.make(rip_gym.ENV_ID, obs_mode="angles")
    spec = {"name": "ekf", "disturbance_noise": 0.05, "compensate": True}
    policy, plain = make_policy("lqr", env, estimator=spec), make_policy("lqr", env, estimator=dict(spec, compensate=False))
    obs, _ = env.reset(seed=0, options={"state": [0.0, math.pi / 2 + 0.05, 0.5, 0.0]})
    for k in range(50):
        action, _ = policy.predict(obs, episode_start=np.array([k == 0]))
        reference, _ = plain.predict(obs, episode_start=np.array([k == 0]))
        np.testing.assert_allclose(action * 0.45, reference * 0.45 - policy.estimator.disturbance, atol=1e-7)
        plain.estimator.applied(np.array([float(action[0]) * 0.45]))  # both filters see the same torque
        obs, *_ = env.step(action)
    assert policy.compensate and abs(policy.estimator.disturbance[0]) > 0
    with pytest.raises(ValueError, match="compensate needs an estimator that carries the arm's disturbance"):
        make_policy("lqr", env, estimator={"name": "ekf", "compensate": True})


def test_the_nmpc_model_with_coulomb_friction_is_refused_without_a_width():
    env = gym.make(rip_gym.ENV_ID)
    assert make_policy("nmpc-alone-washout", env, coulomb_width=0.5)._k.shape == (14,)
    with pytest.raises(ValueError, match="width must be a finite number > 0"):
        make_policy("nmpc-alone-washout", env, coulomb_width=-1.0)


def test_evaluate_records_the_estimates_error_and_the_ekf_beats_the_washout_in_the_swing_up():
    from experiments.plants import experiment_env
    from rip_gym.evaluation.evaluate import evaluate

    env = {**experiment_env(), "max_episode_steps": 800}
    errors = {}
    for name in ("washout", "ekf"):
        for batch in (1, None):  # one at a time and batched record the same errors
            report = evaluate("nmpc", env, episodes=3, policy_kwargs={"estimator": name}, progress=False, batch=batch)
            assert all(e["velocity_error_swing"] > 0 for e in report["episodes"])
            errors.setdefault(name, []).append(report["aggregate"]["velocity_error_swing"])
        assert errors[name][0] == errors[name][1]
    assert errors["ekf"][0] < errors["washout"][0] / 2  # its model against the washout's lag
    plain = evaluate("nmpc", env, episodes=1, progress=False)["episodes"][0]
    assert "velocity_error_capture" not in plain  # no estimator, no estimate's error
