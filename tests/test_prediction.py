"""The state a policy told its actuator predicts for the instant its command acts, against the env's.

The truth is the env's own: with the true model (no Coulomb friction, which the
controllers' model leaves out), no noise and exact readings, the prediction from the
state at t_{k−s} through the commands in flight is the env's state at t_k + d. For a
whole delay that is a period's end the env reports; for d = m dt + f dt it lies inside a
period, and a second env gives it: with the command delay m dt it runs the same torques
f dt later in time, so its period ends are the first env's instants t_k + d. With
f dt a whole RK4 substep the two integrate on the same grid, bit for bit but for the
first f dt at rest (the hanging start is an equilibrium to cos(−π/2) = 6e-17).
"""

import numpy as np
import pytest

from rip_gym.envs.env import RotaryInvertedPendulumEnv
from rip_gym.model.params import get_params
from rip_gym.model.prediction import told_batch_k, told_config, told_push_batch_k, told_rows
from rip_gym.sim.actuator import actuator_config

#: The true model: the default set without Coulomb friction.
TRUE = {"Fc1": 0.0, "Fc2": 0.0}
#: A period of exactly representable length, so that f dt = dt/2 is exactly a substep.
DT = 1.0 / 256.0
HANGING = (0.0, -np.pi / 2, 0.0, 0.0)
STEPS = 120


def _env(action_delay, torque_lag=0.0, sensor_delay=0.0):
    env = RotaryInvertedPendulumEnv(
        params=TRUE, dt=DT, substeps=2, encoder_counts=None, velocity_estimator="exact", obs_mode="angles",
        action_delay=action_delay, torque_lag=torque_lag, sensor_delay=sensor_delay,
    )  # fmt: skip
    _, info = env.reset(seed=0, options={"state": HANGING})
    return env, info["state"]


def _actions(seed=1):
    """A command sequence that swings the pendulum hard: steps of random full-scale torque."""
    levels = np.random.default_rng(seed).uniform(-1.0, 1.0, STEPS // 6 + 1)
    return np.repeat(levels, 6)[:STEPS].astype(np.float32)


def _predictions(actions, action_delay, torque_lag, sensor_delay, truths):
    """What the predictor gives at each sample k from the true state at t_{k−s} (t_0 before)."""
    actuator = {"action_delay": action_delay, "torque_lag": torque_lag, "sensor_delay": sensor_delay}
    tc, ti = told_config(actuator, DT, 2, 0.45)
    rows = told_rows(ti, 1)
    k = get_params(TRUE).packed()
    s = int(ti[1])
    out = np.empty((len(actions), 5))
    for step, action in enumerate(actions):
        estimate = truths[max(step - s, 0)].reshape(1, 4)
        told_batch_k(k, tc, ti, rows, estimate, np.array([step == 0]), out[step : step + 1])
        told_push_batch_k(tc, ti, rows, np.array([float(action) * 0.45]))
    return out


def _run(started, actions):
    """The true states at the period ends t_0 … t_N (N+1, 4) of a started env."""
    env, state = started
    states = [state]
    for action in actions:
        _, _, _, _, info = env.step(np.array([action]))
        states.append(info["state"])
    return np.array(states)


@pytest.mark.parametrize("periods", [0, 1, 3])
@pytest.mark.parametrize("torque_lag", [0.0, 0.03])
@pytest.mark.parametrize("sensor_periods", [0, 2])
def test_a_whole_delay_is_predicted_to_rounding(periods, torque_lag, sensor_periods):
    actions = _actions()
    truths = _run(_env(periods * DT, torque_lag, sensor_periods * DT), actions)
    predicted = _predictions(actions, periods * DT, torque_lag, sensor_periods * DT, truths)
    # the command of k acts from t_{k+m}, a period's end
    k = np.arange(STEPS - periods)
    assert np.abs(truths[:, 1]).max() > 1.0  # the pendulum swung far from hanging
    np.testing.assert_allclose(predicted[k, :4], truths[k + periods], rtol=0, atol=1e-12)


@pytest.mark.parametrize("periods", [0, 2])
@pytest.mark.parametrize("torque_lag", [0.0, 0.03])
@pytest.mark.parametrize("sensor_periods", [0, 1])
def test_a_fractional_delay_is_predicted_to_rounding(periods, torque_lag, sensor_periods):
    delay = (periods + 0.5) * DT
    actions = _actions()
    assert actuator_config(DT, delay, 0.0, None)[0][0] == 0.5  # the switch at half the period
    truths = _run(_env(delay, torque_lag, sensor_periods * DT), actions)
    later = _run(_env(periods * DT, torque_lag), actions)  # the same torques, f dt later
    predicted = _predictions(actions, delay, torque_lag, sensor_periods * DT, truths)
    k = np.arange(STEPS - periods)
    assert np.abs(later[:, 1] - truths[:, 1]).max() > 0.01  # the instants differ measurably
    np.testing.assert_allclose(predicted[k, :4], later[k + periods], rtol=0, atol=1e-12)


def test_the_lag_predicted_is_the_actuators_torque_then():
    """Through a lag the env's applied torque is the mean over the period; with no delay the lag's
    state at t_k, as predicted, solves τ u̇ = u_cmd − u exactly from 0 under the held commands."""
    tau = 0.03
    actions = _actions()
    truths = _run(_env(0.0, tau), actions)
    predicted = _predictions(actions, 0.0, tau, 0.0, truths)
    u, expected = 0.0, []
    for action in actions:
        expected.append(u)
        command = float(action) * 0.45
        u = command + (u - command) * np.exp(-DT / tau)
    np.testing.assert_allclose(predicted[:, 4], expected, rtol=0, atol=1e-14)
