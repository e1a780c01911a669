"""Episodes, metrics (on hand-made trajectories with known answers) and ``rip-gym evaluate``."""

import json
import os

import gymnasium as gym
import numpy as np
import pytest

import rip_gym
from rip_gym.cli.main import main
from rip_gym.compiling import NOTICE
from rip_gym.evaluation import episodes
from rip_gym.evaluation import evaluate as ev
from rip_gym.policies import ZeroPolicy

DT = 0.005
UP = np.pi / 2


def trajectory(errors):
    """Times and states (n, 4) with the given pendulum angle errors from upright."""
    errors = np.asarray(errors, dtype=float)
    states = np.zeros((len(errors), 4))
    states[:, 1] = UP + errors
    return np.arange(len(errors)) * DT, states


# --- metrics -----------------------------------------------------------------------------


@pytest.mark.parametrize(
    "inside, expected",
    [
        ([True, False, True, True], 2),
        ([True, True], 0),
        ([True, False], None),
        ([], None),
        ([False, True], 1),
    ],
)
def test_held_from(inside, expected):
    assert ev.held_from(np.array(inside, dtype=bool)) == expected


def test_swing_up_time_is_the_start_of_the_interval_held_to_the_end():
    # Hanging for 1 s, through the top and out again, then upright from t = 1.5 s to 3 s.
    errors = np.r_[np.full(200, -np.pi), np.full(50, 0.1), np.full(50, 0.5), np.full(301, 0.15)]
    t, s = trajectory(errors)
    assert ev.swing_up_time(t, s, tolerance=0.2, min_hold=0.5) == pytest.approx(1.5)
    assert ev.swing_up_time(t, s, tolerance=0.1, min_hold=0.0) is None  # 0.15 is outside
    assert ev.swing_up_time(t, s, tolerance=0.6, min_hold=0.0) == pytest.approx(1.0)


def test_not_held_when_it_falls_at_the_end():
    t, s = trajectory(np.r_[np.zeros(500), [0.25]])
    assert ev.swing_up_time(t, s, tolerance=0.2, min_hold=0.0) is None


def test_a_pass_through_the_top_at_the_end_is_shorter_than_min_hold():
    t, s = trajectory(np.r_[np.full(100, -np.pi), np.zeros(60)])  # held 59 dt = 0.295 s
    assert ev.swing_up_time(t, s, min_hold=0.5) is None
    assert ev.swing_up_time(t, s, min_hold=0.295) == pytest.approx(0.5)


def test_upright_error_wraps_the_pendulum_angle():
    _, s = trajectory([0.1, -0.1, 2 * np.pi + 0.1, -4 * np.pi - 0.1, np.pi])
    np.testing.assert_allclose(ev.upright_error(s), [0.1, 0.1, 0.1, 0.1, np.pi], atol=1e-12)


def test_torque_metrics():
    u = np.full(200, -0.3)  # 1 s of a constant torque
    assert ev.control_effort(u, DT) == pytest.approx(0.09)
    assert ev.max_abs_torque(u) == pytest.approx(0.3)
    assert ev.max_abs_torque([]) == 0.0
    assert ev.control_effort([0.1, -0.2], 0.5) == pytest.approx(0.5 * 0.05)


def test_compute_time_and_mode_stats():
    median, p99 = ev.compute_time_stats(np.arange(1, 102) * 1e-6)
    assert median == pytest.approx(51.0) and p99 == pytest.approx(100.0)
    fraction, changes = ev.mode_stats(["swing-up", "swing-up", "balance", "balance", "swing-up", "balance"])
    assert fraction == pytest.approx(0.5) and changes == 3


def test_episode_and_aggregate_metrics_of_a_hand_made_episode():
    t, s = trajectory(np.r_[np.full(100, 1.0), np.zeros(201)])
    result = episodes.EpisodeResult(
        seed=7, dt=DT, times=t, states=s, torques=np.full(300, 0.2), rewards=np.ones(300),
        compute_times=np.full(300, 2e-5), modes=("swing-up",) * 100 + ("balance",) * 200, terminated=False,
    )  # fmt: skip
    m = ev.episode_metrics(result, tolerance=0.2, min_hold=0.5)
    assert m["swung_up"] and m["swing_up_time"] == pytest.approx(0.5)
    assert m["control_effort"] == pytest.approx(0.04 * 1.5) and m["max_abs_torque"] == pytest.approx(0.2)
    assert m["return"] == 300 and m["steps"] == 300 and m["seed"] == 7
    assert m["compute_median_us"] == pytest.approx(20.0)
    assert m["balance_fraction"] == pytest.approx(2 / 3) and m["handovers"] == 1
    failed = {**m, "swung_up": False, "swing_up_time": None, "return": 100.0, "max_abs_torque": 0.45}
    agg = ev.aggregate_metrics([m, failed], np.r_[np.full(10, 1e-5), np.full(10, 3e-5)])
    assert agg["swung_up"] == 1 and agg["swung_up_rate"] == 0.5
    assert agg["swing_up_time_mean"] == pytest.approx(0.5) and agg["max_abs_torque"] == 0.45
    assert agg["return_mean"] == pytest.approx(200.0) and agg["compute_median_us"] == pytest.approx(20.0)


def test_run_episode_records_an_episode():
    env = gym.make(rip_gym.ENV_ID, max_episode_steps=50)
    result = episodes.run_episode(env, ZeroPolicy(env), seed=3)
    assert result.states.shape == (51, 4) and result.torques.shape == (50,) and result.rewards.shape == (50,)
    assert result.times[-1] == pytest.approx(50 * DT) and result.modes is None and not result.terminated
    assert np.all(result.torques == 0.0) and np.all(result.compute_times > 0)
    again = episodes.run_episode(env, ZeroPolicy(env), seed=3)
    np.testing.assert_array_equal(result.states, again.states)


# --- evaluate ----------------------------------------------------------------------------


def deterministic(report):
    """The report without the compute times, which are the only thing allowed to differ."""
    drop = ("compute_median_us", "compute_p99_us")
    strip = lambda d: {k: v for k, v in d.items() if k not in drop}
    return {
        **report,
        "episodes": [strip(e) for e in report["episodes"]],
        "aggregate": strip(report["aggregate"]),
    }


def test_evaluate_is_seeded_per_episode():
    kwargs = {"max_episode_steps": 100}
    a = ev.evaluate("lqr", kwargs, episodes=2, seed=5, progress=False)
    b = ev.evaluate("lqr", kwargs, episodes=1, seed=6, progress=False)
    assert [e["seed"] for e in a["episodes"]] == [5, 6]
    assert deterministic(a)["episodes"][1] == {**deterministic(b)["episodes"][0], "episode": 1}
    assert a["episodes"][0]["return"] != a["episodes"][1]["return"]


def test_evaluate_takes_a_factory_and_policy_kwargs():
    report = ev.evaluate(ZeroPolicy, {"max_episode_steps": 20}, episodes=1, progress=False)
    assert report["policy"] == "ZeroPolicy" and report["aggregate"]["swung_up_rate"] == 0.0
    report = ev.evaluate("lqr", {"max_episode_steps": 20}, episodes=1, policy_kwargs={"saturation": 0.1})
    assert report["episodes"][0]["max_abs_torque"] == pytest.approx(0.1)
    with pytest.raises(ValueError, match="episodes"):
        ev.evaluate("zero", episodes=0)


# --- the command line --------------------------------------------------------------------


def run_cli(tmp_path, capsys, *args):
    code = main(["evaluate", *args])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_cli_evaluate_lqr_writes_reproducible_json(tmp_path, capsys):
    runs = []
    for name in ("a.json", "b.json"):
        path = tmp_path / "out" / name
        code, out, _ = run_cli(tmp_path, capsys, "lqr", "--seeds", "2", "--env", "max_episode_steps=200",
                               "--json", str(path))  # fmt: skip
        assert code == 0 and "0/2 (0%)" in out and "max|u|" in out and str(path) in out
        runs.append(json.loads(path.read_text()))
    assert deterministic(runs[0]) == deterministic(runs[1])
    assert [e["seed"] for e in runs[0]["episodes"]] == [0, 1] and runs[0]["env"] == {"max_episode_steps": 200}
    assert runs[0]["episodes"][0]["steps"] == 200 and runs[0]["aggregate"]["compute_median_us"] > 0
    assert sorted(os.listdir(tmp_path / "out")) == ["a.json", "b.json"]  # no temporary files left


def test_cli_evaluate_zero_reports_no_swing_up(tmp_path, capsys):
    code, out, _ = run_cli(tmp_path, capsys, "zero", "--seeds", "2", "--seed", "4", "--env", "max_episode_steps=200",
                           "--env", "params.m2=0.05")  # fmt: skip
    assert code == 0
    summary = [line for line in out.splitlines() if line.strip().startswith("all")]
    assert len(summary) == 1 and "0/2 (0%)" in summary[0]


@pytest.mark.filterwarnings("error")  # counted, not warned
def test_cli_evaluate_shows_runaways_in_a_column_when_there_are_some(tmp_path, capsys):
    code, out, err = run_cli(tmp_path, capsys, "zero", "--seeds", "2", "--env", "max_episode_steps=50",
                             "--env", "torque_bias=1e6", "--batch", "1")  # fmt: skip
    header, *_, summary = out.splitlines()[1:]
    assert code == 0 and err.replace(NOTICE + "\n", "") == "" and header.split()[-1] == "runaway"
    assert summary.split()[0] == "all" and summary.split()[-1] == "2/2"
    _, out, _ = run_cli(tmp_path, capsys, "zero", "--seeds", "2", "--env", "max_episode_steps=50")
    assert "runaway" not in out


def test_cli_evaluate_unknown_policy_exits_2_with_the_list(tmp_path, capsys):
    code, _, err = run_cli(tmp_path, capsys, "nope")
    assert code == 2 and "unknown policy 'nope'" in err and "'lqr'" in err and "'zero'" in err


def test_cli_evaluate_bad_arguments_exit_2(tmp_path, capsys):
    assert run_cli(tmp_path, capsys, "zero", "--env", "colour=red")[0] == 2
    assert run_cli(tmp_path, capsys, "zero", "--policy-arg", "nonsense")[0] == 2
    assert run_cli(tmp_path, capsys, "zero", "--seeds", "0")[0] == 2


def test_cli_evaluate_nmpc(tmp_path, capsys):
    pytest.importorskip("nmpc.policy")
    code, out, _ = run_cli(tmp_path, capsys, "nmpc", "--seeds", "1", "--env", "max_episode_steps=400")
    assert code == 0 and "balance" in out


# --- saving ------------------------------------------------------------------------------


def test_save_json_replaces_atomically_and_writes_strict_json(tmp_path, monkeypatch):
    path = tmp_path / "m.json"
    ev.save_json({"a": 1}, path)
    ev.save_json({"x": [np.float64(1.5), float("nan")], "n": np.int64(2)}, path)
    assert json.loads(path.read_text()) == {"x": [1.5, None], "n": 2}

    def fail(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", fail)
    with pytest.raises(OSError, match="disk full"):
        ev.save_json({"b": 2}, path)
    assert json.loads(path.read_text()) == {"x": [1.5, None], "n": 2}  # the old file is intact
    assert os.listdir(tmp_path) == ["m.json"]
