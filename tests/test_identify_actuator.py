"""The actuator identified (issue 28, item 2): the delay and the lag between a logged command
and the plant, fitted beside the base parameters, written where ``get_actuator`` and
``--env actuator=FILE`` read them.

Truth: sequences worked by hand from the env's definitions (``rip_gym.sim.actuator``), the
env's own torques and true states, and recordings made by the env with known keywords that
the fit never saw (a hidden rig, not the reference set). Goals: delays 0-20 ms within 0.5 ms,
lags 0-30 ms within 10 %.
"""

from __future__ import annotations

import argparse
import json
import math
import warnings

import gymnasium as gym
import numpy as np
import pytest

import rip_gym
from rip_gym.cli.identify import configure_identify, configure_record
from rip_gym.cli.main import main
from rip_gym.envs.make import make_env, make_vector_env, parse_env_overrides
from rip_gym.identification import NotExcitedWarning, identify, record, write_csv
from rip_gym.identification.actuator import applied_torque, simulate_windows
from rip_gym.model.actuator import get_actuator
from rip_gym.policies.excite import ExcitationPolicy
from rip_gym.policies.registry import policy_names, register_policy

if "excite" not in policy_names():  # until the registry names it
    register_policy("excite", "rip_gym.policies.excite:ExcitationPolicy")

DT = 0.005
#: The plant the recordings come from: not the reference ("default") that the fit starts at.
RIG = {"m2": 0.052, "Fv1": 0.018}
#: The goals: a delay within 0.5 ms, a lag within 10 % (and a lag of 0 within 0.3 ms).
DELAY_TOLERANCE, LAG_SHARE, ZERO_LAG = 5e-4, 0.1, 3e-4


def _recording(seconds: float = 8.0, seed: int = 0, band=(0.5, 5.0), **actuator) -> list:
    env = gym.make(rip_gym.ENV_ID, params=RIG, max_episode_steps=round(seconds / DT), **actuator)
    return record(ExcitationPolicy(env, seed=seed, band=band), env, 1, seed=seed)


def _identified(runs, **kwargs):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        ident = identify(runs, 0.0, actuator=True, **kwargs)
    return ident, [w for w in caught if issubclass(w.category, NotExcitedWarning)]


# --- the actuator's torque, by hand and against the env ----------------------------------


def test_a_delay_of_one_and_a_half_periods_applies_each_command_half_in_each_of_two_periods():
    # The torque in [t, t + dt) is the command of t − 7.5 ms: in period k, the first half
    # holds u[k − 2], the second u[k − 1]; nothing before the first command.
    lag_state, mean = applied_torque(np.array([1.0, 2.0, 3.0, 4.0]), DT, 1.5 * DT, 0.0)
    assert mean.tolist() == [0.0, 0.5, 1.5, 2.5]
    assert lag_state.tolist() == [0.0] * 4


def test_a_lag_of_dt_over_ln2_halves_the_distance_to_a_step_each_period():
    tau = DT / math.log(2.0)
    lag_state, mean = applied_torque(np.ones(3), DT, 0.0, tau)
    np.testing.assert_allclose(lag_state, [0.0, 0.5, 0.75], rtol=1e-14)
    # The mean over period k of 1 − s e^(−t/τ) from s: 1 − s (1 − 1/2) τ/dt.
    np.testing.assert_allclose(mean, [1 - 0.5 / math.log(2), 1 - 0.25 / math.log(2), 1 - 0.125 / math.log(2)],
                               rtol=1e-14)  # fmt: skip


def test_the_applied_torque_is_the_envs_and_the_windows_follow_its_true_state():
    # The env's own mean torque and true angles are the truth; encoders off, so the state
    # is exact, and windows start mid-run, where the ring and the lag hold earlier commands.
    delay, lag = 0.0123, 0.02
    env = gym.make(rip_gym.ENV_ID, params=RIG, action_delay=delay, torque_lag=lag, encoder_counts=None)
    policy, commands, torques = ExcitationPolicy(env, seed=3), [], []
    obs, info = env.reset(seed=3)
    states = [info["state"]]
    for k in range(400):
        action = policy.predict(obs, episode_start=np.array([k == 0]))[0]
        commands.append(float(np.clip(action[0], -1, 1)) * env.unwrapped.torque_limit)
        obs, *_, info = env.step(action)
        states.append(info["state"])
        torques.append(info["torque"])
    u = np.array(commands)
    np.testing.assert_allclose(applied_torque(u, DT, delay, lag)[1], torques, rtol=0, atol=1e-13)
    states = np.array(states)
    starts, length = np.array([37, 150, 263]), 120
    sim = simulate_windows(env.unwrapped.sim.K[0], states[starts], u, starts, np.zeros(3, dtype=np.int64),
                           length, DT, 2, delay, lag)  # fmt: skip
    truth = np.stack([states[s : s + length, :2] for s in starts])
    np.testing.assert_allclose(sim, truth, rtol=0, atol=1e-9)


# --- the goals, on recordings the fit never saw --------------------------------------------


@pytest.mark.parametrize(
    "delay, lag", [(0.0123, 0.0), (0.02, 0.0), (0.0, 0.03), (0.0071, 0.015), (0.02, 0.03)]
)
def test_delay_and_lag_are_recovered_within_the_goals(delay, lag):
    # 4 s are enough: each case's error was at most 0.07 ms and 0.14 % (of 0.5 ms and 10 %),
    # each standard error at most 0.13 ms (of 0.5 ms), as against 0.05 ms, 0.22 % and 0.1 ms in 8 s.
    ident, not_told = _identified(_recording(seconds=4.0, action_delay=delay, torque_lag=lag))
    fit = ident.actuator
    assert abs(fit.delay - delay) <= DELAY_TOLERANCE, fit
    assert abs(fit.lag - lag) <= (LAG_SHARE * lag if lag else ZERO_LAG), fit
    assert fit.told_apart and not not_told
    assert 0 < fit.delay_std < DELAY_TOLERANCE and 0 < fit.lag_std
    # The section get_actuator reads: the delay as action_delay, no sensor_delay.
    assert get_actuator(ident.to_json()["actuator"]) == {"action_delay": fit.delay, "torque_lag": fit.lag,
                                                          "sensor_delay": 0.0}  # fmt: skip


def test_a_measurement_delay_is_fitted_with_the_commands_as_their_sum():
    # A delayed reading and a delayed command make the same record: the sum is determined.
    ident, _ = _identified(_recording(action_delay=0.0025, sensor_delay=0.01))
    assert abs(ident.actuator.delay - 0.0125) <= DELAY_TOLERANCE, ident.actuator
    assert ident.to_json()["actuator"]["sensor_delay"] == 0.0
    assert ident.to_json()["actuator_std"]["sensor_delay"] is None


def test_slow_commands_cannot_tell_a_delay_from_a_lag_and_identify_says_so():
    # Below 0.25 Hz a 10 ms lag is a 10 ms shift, as a delay is (phase ωτ, attenuation ~(ωτ)²/2).
    ident, not_told = _identified(_recording(seconds=8.0, band=(0.1, 0.25), action_delay=0.01, torque_lag=0.01))
    fit = ident.actuator
    assert not fit.told_apart and max(fit.delay_std, fit.lag_std) > 5e-4
    assert len(not_told) == 1 and "do not tell the actuator's delay from its lag" in str(not_told[0].message)
    assert abs(fit.delay + fit.lag - 0.02) <= DELAY_TOLERANCE


def test_without_the_actuator_the_record_is_the_applied_torque_to_the_bit():
    env = gym.make(rip_gym.ENV_ID, params=RIG, max_episode_steps=200)
    (run,) = record(ExcitationPolicy(env, seed=1), env, 1, seed=1)
    policy, torques = ExcitationPolicy(env, seed=1), []
    obs, _ = env.reset(seed=1)
    for k in range(len(run)):
        obs, *_, info = env.step(policy.predict(obs, episode_start=np.array([k == 0]))[0])
        torques.append(info["torque"])
    assert run.u.tolist() == torques


# --- the params file, the env keyword, the command line -------------------------------------


def _cli(configure, argv):
    parser = argparse.ArgumentParser()
    configure(parser)
    args = parser.parse_args(argv)
    return args.run(args)


@pytest.fixture(scope="module")
def identified_file(tmp_path_factory):
    """`rip-gym record` with a delay and a lag, then `rip-gym identify --actuator --params-out`.

    4 s of excitation: the fit's errors are 0.15 ms and 1.8 % there, well within the goals."""
    folder = tmp_path_factory.mktemp("actuator")
    _cli(configure_record, ["excite", "--env", f"params={json.dumps(RIG)}", "--env", "action_delay=0.0087",
                            "--env", "torque_lag=0.012", "--env", "max_episode_steps=800",
                            "--out", str(folder / "runs")])  # fmt: skip
    return folder, folder / "runs" / "run_000.csv"


def test_identify_on_the_command_line_writes_the_section_the_env_reads(identified_file, capsys):
    folder, csv = identified_file
    capsys.readouterr()
    rig = folder / "rig.json"
    assert _cli(configure_identify, [str(csv), "--actuator", "--params-out", str(rig), "--json",
                                     str(folder / "report.json")]) == 0  # fmt: skip
    out = capsys.readouterr().out
    assert "actuator: action_delay " in out and "torque_lag " in out and "sensor_delay: not determined" in out
    assert "--env actuator=FILE" in out
    data = json.loads(rig.read_text())
    assert set(data) == {"params", "std", "actuator", "actuator_std"}
    assert abs(data["actuator"]["action_delay"] - 0.0087) <= DELAY_TOLERANCE
    assert abs(data["actuator"]["torque_lag"] - 0.012) <= LAG_SHARE * 0.012
    assert "actuator_correlation" in json.loads((folder / "report.json").read_text())
    expected = get_actuator(str(rig))
    for env in (make_env([f"actuator={rig}"]), make_env(actuator=str(rig))):
        sim = env.unwrapped.sim
        assert {"action_delay": sim.action_delay, "torque_lag": sim.torque_lag,
                "sensor_delay": sim.sensor_delay} == expected  # fmt: skip
    assert make_env([f"params={rig}"]).unwrapped.sim.action_delay == 0.0  # params=FILE: the plant alone
    vector = make_vector_env(2, actuator=str(rig))
    assert vector.sim.action_delay == expected["action_delay"]
    assert parse_env_overrides([f"actuator={rig}"]) == expected


def test_bad_actuator_input_is_refused_in_one_line(tmp_path, identified_file, capsys):
    folder, csv = identified_file
    plain = tmp_path / "plain.json"
    plain.write_text(json.dumps({"params": RIG}))
    for kwargs, message in [
        ({"actuator": str(plain)}, "has no 'actuator' section"),
        ({"actuator": {"action_delay": -0.001}}, "action_delay"),
        ({"actuator": {"torque_lag": math.nan}}, "torque_lag"),
        ({"actuator": {"action_delay": 0.01}, "action_delay": 0.02}, "not both"),
        ({"actuator": "env"}, "only a policy is told"),
        ({"actuator": "rig.toml"}, "a params file"),
    ]:
        with pytest.raises(ValueError, match=message) as err:
            make_env(**kwargs)
        assert "\n" not in str(err.value)
    assert main(["identify", str(csv), "--actuator", "--linear"]) == 2
    line = capsys.readouterr().err.strip()
    assert "\n" not in line and "--actuator" in line and "--linear" in line
    assert main(["simulate", "constant", "--no-gif", "--env", f"actuator={plain}"]) == 2
    assert "has no 'actuator' section" in capsys.readouterr().err


def test_identify_refuses_an_actuator_it_cannot_fit():
    runs = _recording(seconds=3.0)
    with pytest.raises(ValueError, match="needs refine=True"):
        identify(runs, 0.0, actuator=True, refine=False)
    other = _recording(seconds=3.0)[0]
    slower = type(other)(t=2 * other.t, u=other.u, theta1=other.theta1, theta2=other.theta2)
    with pytest.raises(ValueError, match="one sampling period"):
        identify(runs, [slower], actuator=True)


def test_the_rig_experiment_measures_each_commands_delay_from_the_two_logs(tmp_path):
    from experiments.identify_actuator import path_delays
    from rip_gym.identification import Run
    from rip_gym.rig.emulator import LOG_COLUMNS

    # Samples at device times 10, 15, 20, 25 ms; commands 0.1, 0.2, 0.2 (repeated: no moment
    # of its own), 0.3. The ticks (1 ms) apply 0.1 from 18 ms, 0.2 from 26 ms, 0.3 from 37 ms.
    run = Run(t=DT * np.arange(4), u=[0.1, 0.2, 0.2, 0.3], theta1=np.zeros(4), theta2=np.zeros(4))
    write_csv(run, tmp_path / "run.csv", {"device_us": np.array([10e3, 15e3, 20e3, 25e3]), "flags": np.zeros(4)})
    t = np.arange(0, 40) * 1e-3
    torque = np.where(t >= 0.0365, 0.3, np.where(t >= 0.0255, 0.2, np.where(t >= 0.0175, 0.1, 0.0)))
    rows = np.zeros((len(t), len(LOG_COLUMNS)))
    rows[:, 0], rows[:, 1] = t, torque
    np.savetxt(tmp_path / "emulator.csv", rows, delimiter=",", header=",".join(LOG_COLUMNS), comments="")
    # Rows 1 and 3 are measured (row 0 has no command before it to differ from; row 2 repeats):
    # 26 − 15 = 11 ms and 37 − 25 = 12 ms.
    np.testing.assert_allclose(path_delays(tmp_path / "run.csv", tmp_path / "emulator.csv"), [0.011, 0.012],
                               atol=1e-12)  # fmt: skip
