"""The calibration study's plants, claims and resumable sweep (experiments.calibrate)."""

from __future__ import annotations

import dataclasses

import pytest

from experiments import calibrate
from experiments.plants import experiment_env, simulation_env


def test_todays_setting_builds_todays_experiment_and_simulation_plants():
    env = calibrate.experiment_plant(calibrate.TODAY)
    expected = experiment_env()
    assert env["params"] == pytest.approx({**expected["params"], "Fc1": env["params"]["Fc1"]})
    assert env["params"]["Fc1"] == pytest.approx(expected["params"]["Fc1"])
    assert {k: v for k, v in env.items() if k not in ("params", "washout_cutoff")} == {
        k: v for k, v in expected.items() if k != "params"
    }
    assert calibrate.simulation_plant(calibrate.TODAY)["params"] == {
        "Fv1": 0.01, "Fc1": 0.0, "Fc2": 0.0
    } | {k: v for k, v in simulation_env()["params"].items()}  # fmt: skip


def test_mismatch_size_scales_the_deviations_and_zero_is_the_model():
    s = dataclasses.replace(calibrate.TODAY, Fv1=0.02, mismatch=2.0)
    p = calibrate.experiment_plant(s)["params"]
    assert p["Fv1"] == pytest.approx(0.02 * 2.0) and p["m2"] == pytest.approx(0.04474 * 1.10)
    model = calibrate.experiment_plant(dataclasses.replace(s, mismatch=0.0))["params"]
    assert model["Fv1"] == pytest.approx(0.02) and model["Fc1"] == pytest.approx(s.Fc1)


def _score(**overrides):
    base = {
        "a_min_capture": 1.0, "b_held": 0.5, "b_balanced": 2.0, "b_recovery": 0.8,
        "c_arm_peak": 12.0, "c_travel": 200.0, "d_held": 1.0,
        "e_captured_within_3": 0.9, "f_laguerre_better": True,
    }  # fmt: skip
    return base | overrides


@pytest.mark.parametrize(
    ("overrides", "met"),
    [
        ({}, "abcdef"),
        ({"a_min_capture": 0.94}, "bcdef"),
        ({"b_held": 0.8}, "acdef"),
        ({"b_held": 0.2}, "acdef"),
        ({"b_balanced": 0.9}, "acdef"),
        ({"b_balanced": None}, "acdef"),
        ({"b_recovery": None}, "acdef"),
        ({"c_arm_peak": 5.0}, "abdef"),
        ({"c_travel": 301.0}, "abdef"),
        ({"d_held": 0.95}, "abcef"),
        ({"e_captured_within_3": 0.85, "f_laguerre_better": False}, "abcd"),
    ],
)
def test_each_claim_is_met_exactly_within_its_bounds(overrides, met):
    assert calibrate.claims_met(_score(**overrides)) == met


def test_a_score_without_ilc_meets_neither_e_nor_f():
    s = _score()
    del s["e_captured_within_3"], s["f_laguerre_better"]
    assert calibrate.claims_met(s) == "abcd"


def test_the_best_row_meets_the_most_claims_and_ties_go_to_todays_values():
    near = dataclasses.replace(calibrate.TODAY, Fv1=0.02)
    far = dataclasses.replace(calibrate.TODAY, Fv1=0.05)
    rows = [
        {"setting": far, "met": "ab"},
        {"setting": near, "met": "ab"},
        {"setting": calibrate.TODAY, "met": "a"},
    ]
    assert calibrate.best(rows)["setting"] == near


def test_the_sweep_resumes_from_its_cache_and_recomputes_other_seeds(tmp_path, monkeypatch):
    calls = []

    def fake(s, seeds):
        calls.append((s, tuple(seeds)))
        return _score(b_held=s.Fv1 * 10)

    monkeypatch.setattr(calibrate, "score", fake)
    settings = calibrate.stage1()[:3]
    first = calibrate.run_settings(settings, range(2), tmp_path, "test")
    again = calibrate.run_settings(settings, range(2), tmp_path, "test")
    assert len(calls) == 3 and [r["met"] for r in first] == [r["met"] for r in again]
    calibrate.run_settings(settings, range(3), tmp_path, "test")
    assert len(calls) == 6


def test_scores_of_one_setting_on_two_seeds_are_numbers_and_reproduce():
    seeds = [1000, 1001]
    first = calibrate.score_cd(calibrate.TODAY, seeds)
    assert first == calibrate.score_cd(calibrate.TODAY, seeds)
    assert 0.0 < first["c_arm_peak"] < 44.0 and first["d_held"] == 1.0
