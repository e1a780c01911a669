"""Policies told their actuator (issue 28, item 1): what they predict, how they are designed, what they refuse."""

import json

import control
import numpy as np
import pytest
from test_policy_batch import PULSES, factory, run_singles, run_vector
from test_prediction import TRUE

from ilc.playback import ILCHybridPolicy
from nmpc.policy import NMPCPolicy
from rip_gym.envs.make import make_env
from rip_gym.model.dynamics import linearize
from rip_gym.model.params import get_params
from rip_gym.policies import make_policy
from rip_gym.policies.balancer import STATE_MAX, TORQUE_MAX, LQRBalancer, bryson_weights, lagged_model
from rip_gym.policies.energy import EnergySwingUp

TOLD = {"action_delay": 0.0125, "torque_lag": 0.02, "sensor_delay": 0.005}


def _exact_env(**actuator):
    return make_env(params=TRUE, encoder_counts=None, velocity_estimator="exact", obs_mode="angles", **actuator)


def test_a_told_policy_predicts_the_envs_state_when_its_command_acts():
    """From float32 observations and its own float32 actions, to float32 rounding: with a whole
    delay of 3 periods, a lag and a sensor delay, the state predicted at k is the env's at k + 3."""
    actuator = {"action_delay": 0.015, "torque_lag": 0.03, "sensor_delay": 0.01}
    env = _exact_env(**actuator)
    policy = EnergySwingUp(env, params=TRUE, actuator="env")
    assert policy.actuator == actuator
    obs, info = env.reset(seed=0)
    predicted, truths = [], [info["state"]]
    for k in range(300):
        action, _ = policy.predict(obs, episode_start=np.array([k == 0]))
        predicted.append(policy.predicted[0, :4].copy())
        obs, _, _, _, info = env.step(action)
        truths.append(info["state"])
    predicted, truths = np.array(predicted), np.array(truths)
    assert np.abs(truths[:, 1] + np.pi / 2).max() > 1.0  # the pumping swung the pendulum up
    error = predicted[:-3] - truths[3:-1]
    error[:, :2] = (error[:, :2] + np.pi) % (2 * np.pi) - np.pi
    assert np.abs(error).max() < 2e-5  # the observation's float32 rounding, 1e-7 rad, grown over 25 ms: 2.0e-6


@pytest.mark.parametrize("name, kwargs", [("energy", {}), ("nmpc", {}), ("lqr", {})])
def test_told_batches_are_the_single_envs_bit_for_bit(name, kwargs):
    env_kwargs = dict(TOLD)
    make = factory(name, actuator="env", **kwargs)
    vector = run_vector(make, env_kwargs, 3, 5, 200)
    singles = run_singles(make, env_kwargs, 3, 5, 200)
    for a, b in zip(vector, singles):
        np.testing.assert_array_equal(a, b)


def test_the_delay_augmented_lqr_is_the_gain_on_the_prediction():
    """python-control's dlqr on the system with its m commands in flight as states gives
    K [Ad^m, Ad^(m−1) Bd, …, Bd]: the undelayed gain on the predicted state, as the told balancer acts."""
    balancer = LQRBalancer(make_env())
    Ad, Bd, m = balancer.Ad, balancer.Bd, 4
    n = 4 + m
    Az, Bz = np.zeros((n, n)), np.zeros((n, 1))
    Az[:4, :4], Az[:4, 4:5] = Ad, Bd  # the oldest command in flight acts now
    Az[4:-1, 5:] = np.eye(m - 1)  # the others move up
    Bz[-1, 0] = 1.0
    Q, R = bryson_weights(STATE_MAX, TORQUE_MAX)
    Kz, _, _ = control.dlqr(Az, Bz, np.pad(Q, (0, m)), R)
    prediction = [np.linalg.matrix_power(Ad, m)] + [np.linalg.matrix_power(Ad, m - 1 - j) @ Bd for j in range(m)]
    np.testing.assert_allclose(Kz, balancer.K @ np.hstack(prediction), rtol=1e-6)


def test_a_lag_is_a_state_of_the_balancers_design():
    """The lag-augmented model is the zero-order hold of τ u̇ = u_cmd − u beside the plant
    (python-control's c2d), and the gain python-control's dlqr on it."""
    tau = 0.03
    balancer = LQRBalancer(make_env(), actuator={"torque_lag": tau})
    A, B = linearize(balancer.params, np.pi / 2)
    A5 = np.block([[A, B], [np.zeros((1, 4)), -np.ones((1, 1)) / tau]])
    B5 = np.vstack([np.zeros((4, 1)), np.ones((1, 1)) / tau])
    reference = control.c2d(control.ss(A5, B5, np.eye(5), 0), balancer.dt, method="zoh")
    np.testing.assert_allclose(balancer.Ad, reference.A, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(balancer.Bd, reference.B, rtol=1e-9, atol=1e-14)
    np.testing.assert_allclose(lagged_model(A, B, balancer.dt, tau)[0], reference.A, rtol=1e-9, atol=1e-12)
    Q, R = bryson_weights(STATE_MAX, TORQUE_MAX)
    K, _, _ = control.dlqr(reference.A, reference.B, np.pad(Q, (0, 1)), R)
    np.testing.assert_allclose(balancer.K, K, rtol=1e-6)


def test_the_hybrid_predicts_once_for_both_parts():
    env = make_env(**TOLD)
    hybrid = make_policy("energy", env, actuator="env")
    assert hybrid.actuator == TOLD and hybrid._told is not None
    assert hybrid.balancer._told is None and hybrid.swing_up._told is None
    assert hybrid.balancer.K.shape == (1, 5)  # designed for the lag


def test_without_the_keyword_or_with_a_still_actuator_nothing_is_told():
    env = make_env(**TOLD)
    assert make_policy("energy", env).actuator is None
    assert make_policy("energy", env, actuator={"action_delay": 0.0})._told is None
    assert make_policy("lqr", make_env(), actuator="env").K.shape == (1, 4)


@pytest.mark.parametrize("actuator, message", [
    ({"action_delay": -0.001}, r"actuator action_delay \(s\) must be .*>= 0; got -0.001"),
    ({"torque_lag": float("nan")}, r"actuator torque_lag \(s\) must be .*; got nan"),
    ({"sensor_delay": float("inf")}, r"actuator sensor_delay \(s\) must be .*; got inf"),
    ({"delay": 0.01}, r"unknown actuator key\(s\) 'delay'; allowed: action_delay, torque_lag, sensor_delay"),
    ({"sensor_delay": 0.0075}, r"actuator sensor_delay must be a whole number of periods of dt = 0.005 s"),
])  # fmt: skip
@pytest.mark.parametrize("name", ["energy", "lqr", "nmpc", "nmpc-alone", "nmpc-alone-washout", "nmpc-robust", "ilc"])
def test_a_bad_actuator_is_one_line_naming_it(name, actuator, message):
    with pytest.raises(ValueError, match=message) as err:
        make_policy(name, make_env(), actuator=actuator)
    assert "\n" not in str(err.value)


def test_a_file_without_an_actuator_section_is_named(tmp_path):
    path = tmp_path / "fit.json"
    path.write_text(json.dumps({"params": {"m2": 0.045}}))
    with pytest.raises(ValueError, match="has no 'actuator' section"):
        make_policy("energy", make_env(), actuator=str(path))
    path.write_text(json.dumps({"params": {}, "actuator": TOLD}))
    assert make_policy("energy", make_env(), actuator=str(path)).actuator == TOLD


@pytest.mark.parametrize("name", ["nmpc", "nmpc-alone", "nmpc-alone-washout", "nmpc-robust"])
def test_a_delay_beyond_the_nmpc_horizon_is_refused(name):
    with pytest.raises(ValueError, match=r"action_delay \+ sensor_delay = 0.45 s reaches beyond the NMPC's "
                                         r"horizon of 0.4 s; allowed: at most the horizon"):  # fmt: skip
        make_policy(name, make_env(), actuator={"action_delay": 0.4, "sensor_delay": 0.05})
    assert isinstance(NMPCPolicy(make_env(), actuator={"action_delay": 0.4}), NMPCPolicy)


def test_the_lagged_horizons_gradient_is_the_rollouts_through_the_lag():
    """∂x_M/∂u through the lag, against central differences of the end state of the commands
    filtered by τ u̇ = u_cmd − u (each period's exact mean torque) and rolled out."""
    from rip_gym.model.discrete import rollout, terminal_sensitivity
    from rip_gym.model.shooting import lagged_inputs_k, lagged_sensitivity_k

    k, dt, tau, lag0 = get_params("default").packed(), 0.005, 0.03, 0.1
    u = np.random.default_rng(0).uniform(-0.3, 0.3, 40)
    x0 = np.array([0.1, -1.2, 0.001, -0.002])

    def end(commands):
        applied = np.empty_like(commands)
        lagged_inputs_k(commands, lag0, tau, dt, applied)
        return rollout(x0, applied, k, dt, "euler")[0][-1], applied

    _, applied = end(u)
    X, A, B = rollout(x0, applied, k, dt, "euler")
    S = terminal_sensitivity(A, B)
    lagged_sensitivity_k(S, tau, dt)
    h = 1e-6
    steps = h * np.eye(40)
    numeric = np.array([(end(u + steps[i])[0] - end(u - steps[i])[0]) / (2 * h) for i in range(40)]).T
    np.testing.assert_allclose(S, numeric, rtol=1e-6, atol=1e-9 * np.abs(numeric).max())
    mean = lag0 + (u[0] - lag0) * (1 - tau / dt * (1 - np.exp(-dt / tau)))  # the first period's mean, by hand
    assert applied[0] == pytest.approx(mean, rel=1e-14)


def test_an_env_that_does_not_say_its_actuator_cannot_be_read():
    """A rig's env has no simulator to read the keywords from: "env" is refused, naming what is allowed."""

    class Rig:
        dt, torque_limit, obs_mode = 0.005, 0.45, "trig"
        unwrapped = property(lambda self: self)

    with pytest.raises(ValueError, match=r"actuator='env': Rig does not say its actuator; allowed: a mapping"):
        EnergySwingUp(Rig(), actuator="env")
    assert EnergySwingUp(Rig(), actuator={"action_delay": 0.01}).actuator["action_delay"] == 0.01


def test_the_ilc_hybrids_balancer_is_told_and_batches_are_the_single_envs():
    """The playback plays by its clock; the hand-over and the balancer act on the prediction."""
    env = make_env(**TOLD)
    hybrid = ILCHybridPolicy(env, PULSES, actuator="env")
    assert hybrid.actuator == TOLD and hybrid.balancer._told is None and hybrid.balancer.K.shape == (1, 5)

    def make(env):
        return ILCHybridPolicy(env, PULSES, actuator="env")

    for a, b in zip(run_vector(make, TOLD, 3, 5, 200), run_singles(make, TOLD, 3, 5, 200)):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("actuator", [
    {"action_delay": 0.003, "torque_lag": 0.02},  # a fraction of a period, through a lag
    {"action_delay": 0.012, "torque_lag": 0.02, "sensor_delay": 0.01},
    {"action_delay": 0.01},
    {"torque_lag": 0.03},
])  # fmt: skip
def test_an_estimator_beside_a_told_policy_is_given_the_torque_the_plant_holds(actuator):
    # the truth: the env's info["torque"], the mean torque its actuator applied over the step;
    # the estimate is sensor_delay old, so the torque it is given is that of as many steps back
    env = make_env(**actuator)
    policy = make_policy("nmpc-robust", env, actuator="env")
    given, applied = [], []
    tell = policy.estimator.applied
    policy.estimator.applied = lambda torques: (given.append(float(torques[0])), tell(torques))
    obs, _ = env.reset(seed=0)
    for k in range(200):
        obs, *_, info = env.step(policy.predict(obs, episode_start=np.array([k == 0]))[0])
        applied.append(float(info["torque"]))
    back = round(actuator.get("sensor_delay", 0.0) / env.unwrapped.dt)
    assert given[:back] == [0.0] * back
    np.testing.assert_allclose(given[back:], applied[: len(applied) - back], rtol=0.0, atol=1e-12)
    assert max(np.abs(applied)) > 0.1  # the swing-up's torques, not a still pendulum's
