"""The Section 5.2 experiment scripts on tiny configurations, their shared helpers and plants."""

import csv
import json

import numpy as np
import pytest

from experiments import (
    arm_travel,
    common,
    episodes,
    ilc_common,
    ilc_paper,
    nmpc_alone,
    nmpc_common,
    nmpc_figures,
    nmpc_horizon,
    nmpc_robustness,
    plants,
)

TINY = ["--duration", "0.3"]


def header(path):
    with open(path, newline="") as f:
        return next(csv.reader(f))


def rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


# --- helpers --------------------------------------------------------------------------


def test_phases_count_swing_ups_and_falls_with_hysteresis():
    errors = np.array([3.0, 0.1, 0.5, 1.0, 0.15, 2.0, 3.0, 0.1, 1.0])
    p = episodes.phases(errors)
    assert p.swing_ups == (1, 7)  # 0.15 at 4 is no new swing-up: no fall since 1
    assert p.falls == (5,)


def test_swings_ignore_wiggles_smaller_than_the_hysteresis():
    t = np.linspace(0, 2, 401)
    theta2 = -np.pi / 2 + 0.5 * np.sin(2 * np.pi * 2 * t) + 0.01 * np.sin(2 * np.pi * 40 * t)
    assert episodes.swings_before(theta2) == 8  # 4 periods: 8 extremes, each a reversal
    assert episodes.swings_before(theta2, end=0) == 0


def test_cached_recomputes_only_for_another_config(tmp_path):
    calls = []

    def compute():
        calls.append(1)
        return {"value": len(calls)}

    path = tmp_path / "cell.json"
    assert common.cached(path, {"seeds": [0, 1]}, compute) == {"value": 1}
    assert common.cached(path, {"seeds": [0, 1]}, compute) == {"value": 1}
    assert common.cached(path, {"seeds": [0, 1, 2]}, compute) == {"value": 2}
    assert json.loads(path.read_text())["config"] == {"seeds": [0, 1, 2]}



def test_run_jobs_computes_each_job_once_and_keeps_their_order(tmp_path):
    calls = []

    def job(i):
        return common.Job(tmp_path / f"{i}.json", {"i": i}, lambda bar: calls.append(i) or {"i": i}, 2)

    assert common.run_jobs([job(1), job(0)], "jobs", "unit") == [{"i": 1}, {"i": 0}]
    assert common.run_jobs([job(1), job(0)], "jobs", "unit") == [{"i": 1}, {"i": 0}]  # from the cache
    assert calls == [1, 0]

def test_experiment_plant_is_the_documented_mismatch():
    params = plants.experiment_env()["params"]
    assert params["m2"] == pytest.approx(0.04474 * 1.05)
    assert params["Fv1"] == pytest.approx(0.01 * 1.5)
    assert params["Fc1"] == pytest.approx(0.008 * 1.5)


def test_the_ilc_experiments_run_on_the_same_rig_with_euler_rates():
    assert ilc_common.plant_env("experiment") == plants.experiment_env(velocity_estimator="euler")
    nominal = ilc_common.plant_env("nominal")
    assert nominal == {**plants.experiment_env(velocity_estimator="euler"), "params": {}}
    assert ilc_common.PLANTS["Coulomb x2"] == {"Fc1": pytest.approx(0.016)}


# --- the scripts ----------------------------------------------------------------------


def test_ilc_paper_sweeps_the_readings_resumably_and_scores(tmp_path, monkeypatch, capsys):
    from ilc import FourierBasis, LaguerreBasis

    two = {"per sample (preset=paper)": LaguerreBasis(10, 0.9), "Fourier N = 10": FourierBasis(10)}
    monkeypatch.setattr(ilc_paper, "readings", lambda: two)
    ilc_paper.main(["--out", str(tmp_path), "--seeds", "1"])
    table = (tmp_path / "paper.md").read_text()
    assert "| per sample (preset=paper) | not converged |" in table
    assert "| 0/1 |" in table and "| 1/1 |" in table
    assert [r["captured_within_3"] for r in rows(tmp_path / "paper.csv")] == ["0", "1"]
    assert (tmp_path / "paper.png").stat().st_size > 0
    monkeypatch.setattr(ilc_paper, "run_one", None)  # resumed from the cache: nothing is learned again
    ilc_paper.main(["--out", str(tmp_path), "--seeds", "1"])
    assert capsys.readouterr().out.count("| 1/1 |") == 2
    for bad, match in [
        ({"seeds": []}, "at least one seed"),
        ({"basis": "wavelet"}, "allowed: 'laguerre', 'fourier'"),
        ({"preset": "papers"}, r"allowed: \['default', 'paper'\]"),
    ]:
        kwargs = {"seeds": [0], **bad}
        with pytest.raises(ValueError, match=match):
            ilc_paper.score_ilc(None, plants.experiment_env(velocity_estimator="euler"), **kwargs)


def test_figures(tmp_path):
    assert (
        nmpc_figures.main(
            [*TINY, "--out", str(tmp_path), "--runs", "1", "--balancer-runs", "1", "--gif-fps", "20"]
        )
        == 0
    )
    for name in (
        "fig02_simulation.png",
        "fig03_experiment_seed0.png",
        "fig07_states_overlay.png",
        "fig08_inputs_overlay.png",
        "fig09_balancer_seed0.png",
        "nmpc_balancer_seed0.gif",
    ):
        assert (tmp_path / name).stat().st_size > 0, name
    assert header(tmp_path / "nmpc_runs.csv") == list(nmpc_figures.RUN_COLUMNS)
    assert [r["figure"] for r in rows(tmp_path / "nmpc_runs.csv")] == [
        "fig02",
        "sim-balancer",
        "fig03",
        "fig09",
    ]
    assert header(tmp_path / "nmpc_trajectories.csv") == list(episodes.TRAJECTORY_COLUMNS)
    assert len(rows(tmp_path / "nmpc_trajectories.csv")) == 4 * 60  # 4 runs of 0.3 s at 5 ms


def test_robustness_writes_tables_and_resumes(tmp_path, capsys):
    argv = [*TINY, "--out", str(tmp_path), "--seeds", "1", "--horizons", "0.3", "--sampling-times", "0.005"]
    assert nmpc_robustness.main(argv) == 0
    cache = sorted((tmp_path / "cache" / "robustness").glob("*.json"))
    assert [p.name for p in cache] == [
        "nmpc-alone-washout_T0.300_ts5.0ms.json", "nmpc-alone_T0.300_ts5.0ms.json", "nmpc_T0.300_ts5.0ms.json"
    ]
    stamps = [p.stat().st_mtime_ns for p in cache]
    assert nmpc_robustness.main(argv) == 0  # resumed: every cell from the cache
    assert [p.stat().st_mtime_ns for p in cache] == stamps
    assert header(tmp_path / "robustness.csv") == [*nmpc_robustness.META, *nmpc_common.STAT_COLUMNS]
    assert header(tmp_path / "robustness_episodes.csv") == [*nmpc_robustness.META, *episodes.EPISODE_COLUMNS]
    assert [r["M"] for r in rows(tmp_path / "robustness.csv")] == ["60", "60", "60"]
    assert (tmp_path / "robustness_capture.png").stat().st_size > 0
    assert "NMPC + linear balancer" in (tmp_path / "robustness.md").read_text()
    assert "NMPC alone" in capsys.readouterr().out


def test_robustness_with_nmpc_robusts_estimator_writes_files_of_its_own(tmp_path):
    argv = [*TINY, "--out", str(tmp_path), "--seeds", "1", "--horizons", "0.3", "--sampling-times", "0.005",
            "--policies", "nmpc", "--estimator", "robust"]  # fmt: skip
    assert nmpc_robustness.main(argv) == 0
    assert [p.name for p in (tmp_path / "cache" / "robustness").glob("*.json")] == ["nmpc_T0.300_ts5.0ms_robust.json"]
    episodes_csv = rows(tmp_path / "robustness_robust_episodes.csv")
    assert len(episodes_csv) == 1 and float(episodes_csv[0]["velocity_error_swing"]) > 0  # fed the EKF
    assert not (tmp_path / "robustness.md").exists() and (tmp_path / "robustness_robust_capture.png").exists()


def test_horizon(tmp_path):
    argv = [
        *TINY,
        "--out",
        str(tmp_path),
        "--seeds",
        "1",
        "--horizons-near",
        "none",
        "0.1",
        "--sensing",
        "washout",
    ]
    assert nmpc_horizon.main(argv) == 0
    assert header(tmp_path / "horizon.csv") == [*nmpc_horizon.META, *nmpc_common.STAT_COLUMNS]
    assert [r["horizon_near"] for r in rows(tmp_path / "horizon.csv")] == ["", "0.1"]
    assert header(tmp_path / "horizon_episodes.csv") == [*nmpc_horizon.META, *episodes.EPISODE_COLUMNS]
    assert (tmp_path / "horizon.png").stat().st_size > 0
    assert "0.4 s (fixed)" in (tmp_path / "horizon.md").read_text()


def test_nmpc_alone_study_runs_every_row_and_resumes(tmp_path, capsys):
    argv = [*TINY, "--out", str(tmp_path), "--seeds", "1"]
    assert nmpc_alone.main(argv) == 0
    table = rows(tmp_path / "nmpc_alone.csv")
    assert len(table) == len(nmpc_alone.ROWS) + 2 * len(nmpc_alone.INJECTED)
    assert header(tmp_path / "nmpc_alone_episodes.csv") == [*nmpc_alone.META, *episodes.EPISODE_COLUMNS]
    estimated = [r for r in rows(tmp_path / "nmpc_alone_episodes.csv") if r["velocity_error_swing"]]
    assert len(estimated) == sum("estimator" in kw or p == "nmpc-robust" for *_, p, _, kw in nmpc_alone.ROWS) + 14
    assert (tmp_path / "nmpc_alone.png").stat().st_size > 0
    capsys.readouterr()
    assert nmpc_alone.main(argv) == 0  # from the cache
    assert "nmpc_alone: 100%" in capsys.readouterr().err


def test_the_injected_bias_is_added_near_the_top_only():
    import gymnasium as gym

    import rip_gym

    estimator = nmpc_alone.Injected(gym.make(rip_gym.ENV_ID), 0.3)
    measured = np.array([[0.0, np.pi / 2 + 0.1, 1.0, 2.0], [0.0, -np.pi / 2, 1.0, 2.0]])
    out = estimator.estimate(measured, np.ones(2, bool))
    np.testing.assert_array_equal(out, measured + [[0, 0, 0, 0.3], [0, 0, 0, 0]])


def test_nmpc_robust_holds_the_experiment_plant():
    from rip_gym.evaluation.evaluate import evaluate

    report = evaluate("nmpc-robust", {**plants.experiment_env(), "max_episode_steps": 1000}, episodes=10,
                      progress=False)  # fmt: skip
    assert report["aggregate"]["swung_up"] >= 9  # issue 19's goal: >= 90 %
    assert report["aggregate"]["velocity_error_capture"] < 0.3


# The summary over a backend's runs is the same code for both: the sim's two seeds check it,
# the rig's one (an emulator started a run, a subprocess of 2-3 s of CPU each) its recording.
@pytest.mark.parametrize("backend, seeds", [("sim", 2), ("rig", 1)], ids=["sim", "rig"])
def test_arm_travel_records_the_arm_and_resumes_from_its_cache(tmp_path, backend, seeds):
    """No torque from hanging at rest leaves the arm at 0 on either backend; the energy swing-up's
    figure is the largest |θ1| of its own trace; a second run reads every run from the cache."""
    argv = ["--backends", backend, "--seeds", str(seeds), "--duration", "0.3", "--policies", "zero,energy",
            "--out", str(tmp_path)]  # fmt: skip
    rows = {row["policy"]: row for row in arm_travel.main(argv)}
    assert rows["zero"]["max_abs_theta1"] == 0.0 and rows["zero"]["runs"] == seeds
    runs = [json.loads(p.read_text())["result"] for p in sorted((tmp_path / "runs").glob(f"{backend}-energy-*.json"))]
    assert len(runs) == seeds and all(len(run["theta1"]) == 61 for run in runs)  # 60 steps and the start
    largest = max(max(abs(a) for a in run["theta1"]) for run in runs)
    assert rows["energy"]["max_abs_theta1"] == pytest.approx(largest, abs=1e-5)  # the trace keeps 5 decimals
    assert rows["energy"]["max_abs_theta1"] > 0.5  # the kick moves the arm
    stamps = {p: p.stat().st_mtime_ns for p in (tmp_path / "runs").iterdir()}
    assert arm_travel.main(argv) == list(rows.values())
    assert {p: p.stat().st_mtime_ns for p in (tmp_path / "runs").iterdir()} == stamps
    assert header(tmp_path / "arm_travel.csv") == list(arm_travel.COLUMNS)
    assert (tmp_path / "arm_travel.png").stat().st_size > 0
