"""``rip-gym robustness --protocol dfki``: DFKI's six criteria as their code defines them, held
against the sequences worked on their simulator (the notes' stub plant) and by hand."""

import dataclasses
import math
import subprocess
import sys

import numpy as np
import pytest

from rip_gym.envs.env import RotaryInvertedPendulumEnv
from rip_gym.evaluation import robustness as rb
from rip_gym.evaluation.compare import OK
from rip_gym.model.dynamics import energy
from rip_gym.model.params import get_params

DT = 0.005
REST = (0.0, -np.pi / 2, 0.0, 0.0)  # hanging at rest, exactly
BY_NAME = {c.name: c for c in rb.DFKI_CRITERIA}


def _torques(actions, **kwargs):
    """The applied torques (info["torque"]) and pushes of an episode from rest under `actions`."""
    env = RotaryInvertedPendulumEnv(obs_mode="angles", **kwargs)
    env.reset(seed=0, options={"state": REST})
    infos = [env.step(np.array([a]))[4] for a in actions]
    return np.array([i["torque"] for i in infos]), infos


def _observations(env_kwargs, actions):
    env = RotaryInvertedPendulumEnv(obs_mode="angles", **env_kwargs)
    obs, _ = env.reset(seed=0, options={"state": REST})
    return np.array([obs] + [env.step(np.array([a]))[0] for a in actions])


def _sweep_env(criterion, level):
    (sweep,) = BY_NAME[criterion].sweeps
    return sweep.env(level)


# --- time delay: DFKI's measurement delay --------------------------------------------------


@pytest.mark.parametrize("delay, lag", [(0.005, 1), (0.0125, 2), (0.015, 3), (0.0037, 0)])
def test_the_measurement_delay_is_dfkis_whole_periods_and_x0_before_it_passes(delay, lag):
    # the notes' lag in periods of the state DFKI's controller sees, at dt = 5 ms
    assert rb.measurement_delay_periods(delay) == lag
    actions = np.random.default_rng(1).uniform(-1, 1, 40)
    plain = _observations({}, actions)
    delayed = _observations(_sweep_env("time-delay", delay), actions)
    # the observation of `lag` periods ago, the first one (of x0) until then; the torque acts at once
    expected = plain[np.maximum(np.arange(len(plain)) - lag, 0)]
    np.testing.assert_array_equal(delayed, expected)


# --- torque response: DFKI's discrete filter -------------------------------------------------


def test_the_response_factor_is_dfkis_discrete_filter_from_zero():
    # k = 1 − e^(−dt/τ) at τ = dt: DFKI applies 0.632, 0.865, 0.950, … (1 − (1 − k)^n)
    torques, _ = _torques([1.0] * 3, torque_limit=1.0, torque_response=0.632)
    assert [round(t, 3) for t in torques] == [0.632, 0.865, 0.950]
    np.testing.assert_allclose(torques, [1 - 0.368**n for n in (1, 2, 3)], rtol=0, atol=1e-15)


def test_a_response_factor_of_two_oscillates_as_dfkis_does():
    torques, _ = _torques([0.4] * 4, torque_limit=2.5, torque_response=2.0)  # a command of 1 N·m
    assert torques.tolist() == [2.0, 0.0, 2.0, 0.0]


def test_the_perturbation_enters_the_filter_state():
    # k 0.5, no command, a 1 N·m perturbation at step 2 only (σ 0.1 ms: e^(−1250) is 0 a period away)
    pulse = {"mu": [[2 * DT], []], "sigma": [[1e-4], []], "amplitude": [[1.0], []]}
    torques, infos = _torques([0.0] * 5, torque_limit=1.0, torque_response=0.5, perturbations=pulse)
    assert torques.tolist() == [0.0, 0.0, 1.0, 0.5, 0.25]
    assert [i["push"][0] for i in infos] == [0.0, 0.0, 1.0, 0.0, 0.0]


def test_the_chain_runs_beside_the_observation_history_with_its_pulses_after_the_ring():
    # k 0.5 from 0 under 1, 1, -0.5 N·m and a 0.25 N·m pulse at step 1, by hand:
    # 0.5; 0.5 + 0.5·0.5 = 0.75, + 0.25 = 1.0; 1.0 + 0.5·(−0.5 − 1.0) = 0.25
    pulse = {"mu": [[DT], []], "sigma": [[1e-4], []], "amplitude": [[0.25], []]}
    env = RotaryInvertedPendulumEnv(
        obs_mode="angles", torque_limit=1.0, torque_response=0.5, perturbations=pulse, history=1
    )
    obs, _ = env.reset(seed=0, options={"state": REST})
    size = obs.shape[0] - 1
    steps = [env.step(np.array([a])) for a in (1.0, 1.0, -0.5)]
    assert [s[4]["torque"] for s in steps] == [0.5, 1.0, 0.25]
    assert [s[0][size] for s in steps] == [1.0, 1.0, -0.5]  # the history's command: the one sent


def test_the_torque_noise_is_added_before_the_limit_and_clipped():
    # σ 0.5 N·m on a 1 N·m command at a 1 N·m limit: DFKI's max 1.000; the mean of
    # min(1 + N(0, σ²), 1) is 1 − σ/√(2π) = 0.8005
    torques, _ = _torques([1.0] * 2000, torque_limit=1.0, **_sweep_env("torque-noise", 0.5))
    assert torques.max() == 1.0 and torques.min() < 0.0
    assert torques.mean() == pytest.approx(1 - 0.5 / math.sqrt(2 * math.pi), abs=0.03)
    beside, _ = _torques([1.0] * 20, torque_limit=1.0, torque_noise=0.5)  # rip-gym's: on the arm, not in it
    assert beside.tolist() == [1.0] * 20


# --- velocity noise: on the true velocities -------------------------------------------------


def test_the_velocity_noise_is_on_the_true_velocities():
    actions = np.random.default_rng(2).uniform(-1, 1, 2000)
    for level, spread in ((0.0, 0.0), (0.5, 0.5)):
        env = RotaryInvertedPendulumEnv(obs_mode="angles", **_sweep_env("velocity-noise", level))
        env.reset(seed=0, options={"state": REST})
        errors = []
        for a in actions:
            obs, _, _, _, info = env.step(np.array([a]))
            errors.append(obs[2:] - info["state"][2:])
        errors = np.array(errors)
        assert np.abs(errors.mean(axis=0)).max() < 0.05
        assert np.abs(errors.std(axis=0) - spread).max() <= 0.05 * spread + 1e-5


# --- perturbations: DFKI's random Gaussians --------------------------------------------------


def test_the_perturbations_are_drawn_as_dfki_draws_them():
    env = RotaryInvertedPendulumEnv(**_sweep_env("perturbations", rb.DFKI_PERTURBATIONS["peak"][1]))
    low, high = rb.DFKI_PERTURBATIONS["peak"]
    signs = set()
    for seed in range(20):
        env.reset(seed=seed)
        table = env.sim.W[0, env.sim._pulses : env.sim.icfg[7]].reshape(-1, 4)
        joint, mu, sigma, amplitude = table.T
        assert joint.tolist() == [0.0] * 3 + [1.0] * 3  # 3 a joint
        centres = np.sort(mu)
        assert np.diff(centres).min() >= 1.0 and centres[0] >= 1.0 and centres[-1] <= 9.0
        assert ((0.05 <= sigma) & (sigma <= 0.1)).all()
        assert ((low <= np.abs(amplitude)) & (np.abs(amplitude) <= high)).all()
        signs |= set(np.sign(amplitude))
    assert signs == {-1.0, 1.0}


def test_a_perturbation_is_a_full_gaussian_sampled_at_the_periods_start():
    mu, sigma, peak = 0.0512, 0.01, 0.3
    pulse = {"mu": [[mu], [mu]], "sigma": [[sigma], [sigma]], "amplitude": [[peak], [-peak]]}
    _, infos = _torques([0.0] * 20, perturbations=pulse)
    t = DT * np.arange(20)
    expected = peak * np.exp(-((t - mu) ** 2) / (2 * sigma**2))
    pushes = np.array([i["push"] for i in infos])
    np.testing.assert_allclose(pushes[:, 0], expected, rtol=1e-12, atol=1e-300)
    np.testing.assert_allclose(pushes[:, 1], -expected, rtol=1e-12, atol=1e-300)


# --- negative friction -----------------------------------------------------------------------


@pytest.mark.parametrize("name, rate", [("Fv1", lambda w: w * w), ("Fc1", np.abs)])
def test_negative_arm_friction_does_work_on_the_rig(name, rate):
    # a free, frictionless pendulum and no torque: dE/dt = −Fv1 θ̇1² or −Fc1 |θ̇1|
    value = -0.004
    params = {"Fv1": 0.0, "Fc1": 0.0, "Fv2": 0.0, "Fc2": 0.0, name: value}
    env = RotaryInvertedPendulumEnv(obs_mode="angles", params=params, encoder_counts=None, substeps=10)
    env.reset(seed=0, options={"state": (0.0, -np.pi / 2 + 0.3, 3.0, 0.0)})
    states = [env.sim.W[0, 8:12].copy()] + [env.step(np.array([0.0]))[4]["state"] for _ in range(100)]
    states = np.array(states)
    p = get_params("default").replace(**params)
    e = energy(states, p)
    work = -value * np.sum(0.5 * (rate(states[1:, 2]) + rate(states[:-1, 2]))) * DT
    assert e[-1] - e[0] == pytest.approx(work, rel=0.01)


# --- the protocol's plan and scores -----------------------------------------------------------


def test_dfkis_criteria_and_their_ranges():
    assert [c.name for c in rb.DFKI_CRITERIA] == [
        "model", "velocity-noise", "torque-noise", "torque-response", "time-delay", "perturbations"
    ]  # fmt: skip
    model = BY_NAME["model"]
    assert [s.name for s in model.sweeps] == ["lc1", "I33_1", "Fv1", "Fc1", "lc2", "m2", "I2", "Fv2", "Fc2"]
    # DFKI's b ±0.1 and cf ±0.2 (absolute, negative included), torques scaled by 0.45/6
    friction = {s.name: s.high for s in model.sweeps if s.low == -s.high}
    assert friction == pytest.approx({"Fv1": 0.0075, "Fc1": 0.015, "Fv2": 0.0075, "Fc2": 0.015})
    ranges = {c.name: [c.sweeps[0].low, c.sweeps[0].high] for c in rb.DFKI_CRITERIA[1:]}
    expected = {
        "velocity-noise": [0.0, 0.5], "torque-noise": [0.0, 1.1 * 0.075], "torque-response": [0.1, 2.0],
        "time-delay": [0.0, 0.04], "perturbations": [0.375, 0.375],
    }  # fmt: skip
    assert ranges.keys() == expected.keys()
    for name, pair in expected.items():
        assert ranges[name] == pytest.approx(pair), name
    runs = {c.name: (c.repetitions, c.majority) for c in rb.DFKI_CRITERIA}
    assert runs == {
        "model": (1, False), "velocity-noise": (10, True), "torque-noise": (10, True),
        "torque-response": (1, False), "time-delay": (1, False), "perturbations": (50, False),
    }  # fmt: skip


def test_a_scenario_shared_by_criteria_runs_once_with_the_most_seeds_they_ask():
    chosen = rb.chosen_criteria(["model", "torque-noise", "time-delay", "perturbations"], "dfki")
    cells, scenarios = rb.plan(chosen, 21)
    groups = rb._by_runs(cells, scenarios, [0], None)
    # nominal: the model's ×1 levels (1 run), torque noise 0 (10), delays below a period (1)
    assert "nominal" in groups[tuple(range(10))]
    assert [name for name in groups[tuple(range(50))]] == ["perturbation_peak=0.375"]
    assert sum(len(g) for g in groups.values()) == len(scenarios)
    assert len(cells) == 9 * 21 + 21 + 21 + 1
    quick = rb._by_runs(cells, scenarios, [5], rb.QUICK_DFKI_RUNS)
    assert set(quick) == {(5,), tuple(range(5, 15))}


def _task(policy, scenario, successes):
    episodes = [{"final_state": [0.0, math.pi / 2 if ok else -math.pi / 2, 0.0, 0.0]} for ok in successes]
    return {"policy": policy, "scenario": scenario, "status": OK, "episodes": episodes}


def test_dfkis_scores_majority_for_the_noises_only_and_the_overall_the_mean_of_six():
    chosen = rb.chosen_criteria(None, "dfki")
    cells, scenarios = rb.plan(chosen, 2)
    groups = rb._by_runs(cells, scenarios, [0], None)
    cells = [dataclasses.replace(c, repetitions=len(rb._runs(c, [0], None))) for c in cells]
    runs = {name: len(seeds) for seeds, group in groups.items() for name in group}

    def successes(name):
        if name.startswith("perturbation"):
            return [k < 30 for k in range(50)]  # 30 of 50
        if name.startswith(("velocity_noise", "torque_noise")):
            return [k < 6 for k in range(10)]  # 6 of 10: counts
        if name == "nominal":
            return [k < 5 for k in range(runs[name])]  # 1 of 1, or 5 of 10: does not count
        return [False] * runs[name]

    results = [_task("p", name, successes(name)) for name in scenarios]
    (row,) = rb._board(chosen, 2, cells, results, [], "final")["rows"]
    # velocity noise: its σ = 0 level is the true state, not the nominal: both levels count;
    # torque noise: σ = 0 is the nominal, 5 of 10 does not count
    expected = {"velocity-noise": 1.0, "torque-noise": 0.5, "perturbations": 0.6}
    model = [c for c in cells if c.criterion == "model"]
    expected["model"] = sum(c.scenario == "nominal" for c in model) / len(model)
    expected["torque-response"] = 0.0
    delay = [c for c in cells if c.criterion == "time-delay"]
    expected["time-delay"] = sum(c.scenario == "nominal" for c in delay) / len(delay)
    assert {k: row[k] for k in expected} == pytest.approx(expected)
    assert row["overall"] == pytest.approx(sum(expected.values()) / 6)


def test_the_final_state_rule_leaves_the_arms_angle_out_and_the_notes_say_so():
    chosen = rb.chosen_criteria(["torque-response"], "dfki")
    cells, scenarios = rb.plan(chosen, 2)
    board = rb._board(chosen, 2, cells, [_task("p", n, [True]) for n in scenarios], [], "final")
    board["settings"].update(seeds=[0], protocol="dfki")
    text = rb.format_leaderboard(board)
    assert "the arm's angle is not checked" in text and "overall: the mean of the six" in text


# --- bad input -------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "kwargs, words",
    [
        ({"torque_response": 0.0}, "torque_response"),
        ({"torque_response": 2.5}, "torque_response"),
        ({"torque_response": float("nan")}, "torque_response"),
        ({"torque_noise_mode": "amp"}, "allowed: ['arm', 'command']"),
        ({"perturbations": {"count": 3}}, "exactly the keys"),
        ({"perturbations": {**rb.DFKI_PERTURBATIONS, "duration": 5.0}}, "duration >= (2 count + 1) spacing"),
        ({"perturbations": {"mu": [[1.0], []], "sigma": [[0.0], []], "amplitude": [[1.0], []]}}, "sigma"),
        ({"perturbations": {"mu": [[1.0], []], "sigma": [[], []], "amplitude": [[1.0], []]}}, "same lengths"),
        ({"torque_response": 0.5, "action_delay": 0.01}, "allowed: sensor_delay"),
        ({"torque_noise_mode": "command", "torque_lag": 0.01}, "allowed: sensor_delay"),
        ({"torque_response": 0.5, "randomize": {"action_delay": [0.0, 0.01]}}, "allowed: sensor_delay"),
        ({"torque_response": 0.5, "randomize": {"torque_lag": [0.0, 0.01]}}, "randomize draws ['torque_lag']"),
    ],
)
def test_bad_dfki_keywords_raise_one_line_value_errors_that_say_what_is_allowed(kwargs, words):
    with pytest.raises(ValueError) as err:
        RotaryInvertedPendulumEnv(**kwargs)
    assert words in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize(
    "args, words",
    [
        (["--protocol", "dfki", "--seeds", "3"], "--seeds sets rip-gym's repetitions"),
        (["--protocol", "dfki", "--criteria", "compute-budget"], "unknown criteria ['compute-budget']"),
        (["--protocol", "acrobot"], "invalid choice"),
    ],
)
def test_the_command_refuses_what_dfkis_protocol_does_not_take_in_one_line(args, words, tmp_path):
    command = [sys.executable, "-m", "rip_gym.cli.main", "robustness", *args, "--out", str(tmp_path)]
    done = subprocess.run(command, capture_output=True, text=True)
    assert done.returncode == 2 and words in done.stderr, done.stderr
    assert len(done.stderr.strip().splitlines()) <= 3  # argparse adds its usage lines


# --- the env's face ---------------------------------------------------------------------------

DFKI_KEYWORDS = {
    "torque_response": 1.5, "torque_noise_mode": "command", "torque_noise": 0.05, "sensor_delay": 2 * DT,
    "perturbations": rb.DFKI_PERTURBATIONS,
}  # fmt: skip


def test_dfkis_keywords_pass_gymnasiums_check_env():
    import warnings

    import gymnasium as gym
    from gymnasium.utils.env_checker import check_env

    import rip_gym

    env = gym.make(rip_gym.ENV_ID, **DFKI_KEYWORDS)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # check_env reports what is not an outright failure as a warning
        check_env(env.unwrapped, skip_render_check=True)


@pytest.mark.filterwarnings("ignore::rip_gym.envs.common.RunawayWarning")  # a pulse may spin a rig away: the end
def test_the_native_vector_env_runs_dfkis_chain_as_the_single_env_does():
    from rip_gym.envs.vector import RotaryInvertedPendulumVectorEnv

    actions = np.random.default_rng(4).uniform(-1, 1, (300, 2, 1))
    vector = RotaryInvertedPendulumVectorEnv(2, **DFKI_KEYWORDS)
    vector.reset(seed=[3, 4])
    singles = [RotaryInvertedPendulumEnv(**DFKI_KEYWORDS) for _ in range(2)]
    for env, seed in zip(singles, (3, 4)):
        env.reset(seed=seed)
    steps = 0
    for a in actions:
        obs, _, terminated, _, infos = vector.step(a)
        for i, env in enumerate(singles):
            single_obs, _, _, _, info = env.step(a[i])
            np.testing.assert_array_equal(obs[i], single_obs)
            assert infos["torque"][i] == info["torque"] and infos["push"][i].tolist() == info["push"].tolist()
        steps += 1
        if terminated.any():  # the vector env resets that rig next
            break
    assert steps > 100
