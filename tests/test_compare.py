"""``rip-gym compare``: scenarios, metrics on hand-made trajectories, a tiny comparison."""

import argparse
import csv
import json
import subprocess
import sys

import numpy as np
import pytest

from rip_gym.cli import compare as compare_command
from rip_gym.compiling import NOTICE
from rip_gym.evaluation import compare as cmp

UP = np.pi / 2
COMPUTE_KEYS = {"compute_median_us", "compute_p99_us", "compute_p99_over_dt"}


def states_with_errors(errors):
    """States (n, 4) whose pendulum angle is `errors` (rad) from upright."""
    states = np.zeros((len(errors), 4))
    states[:, 1] = UP + np.asarray(errors, dtype=float)
    return states


def parse(argv):
    parser = argparse.ArgumentParser()
    compare_command.configure(parser)
    return parser.parse_args(argv)


# --- scenarios ---------------------------------------------------------------------------


def test_shipped_scenarios_parse():
    scenarios = cmp.load_scenarios()
    assert {"nominal", "mismatch", "degraded-sensing", "dt-4ms"} <= set(scenarios)
    assert scenarios["nominal"] == {}
    assert scenarios["degraded-sensing"]["encoder_counts"] == 256
    assert scenarios["dt-4ms"]["dt"] == pytest.approx(0.004)
    assert scenarios["mismatch"]["params"]["m2"] == pytest.approx(1.1 * 0.04474)


def test_unknown_env_key_names_the_scenario(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("[fine]\ndt = 0.005\n\n[typo]\nencoder_count = 256\n")
    with pytest.raises(ValueError, match=r"scenario 'typo'.*encoder_count"):
        cmp.load_scenarios(path)


@pytest.mark.parametrize(
    "text, match",
    [("[a]\ndt = ", "not valid TOML"), ("", "no scenarios"), ("a = 1\n", "scenario 'a' must be a table")],
)
def test_bad_scenario_files(tmp_path, text, match):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ValueError, match=match):
        cmp.load_scenarios(path)


# --- metrics -----------------------------------------------------------------------------


def test_upright_fraction_known_answer():
    # 10 samples: 4 inside 0.2 rad of upright (incl. one a full turn over), 6 outside.
    errors = [-np.pi, 1.0, 0.5, 0.19, -0.19, 0.0 + 2 * np.pi, 0.21, -0.3, 0.05, 3.0]
    assert cmp.upright_fraction(states_with_errors(errors)) == pytest.approx(0.4)
    assert cmp.upright_fraction(states_with_errors([0.1, 0.3]), tolerance=0.5) == 1.0
    assert np.isnan(cmp.upright_fraction(np.zeros((0, 4))))


# --- a tiny comparison -------------------------------------------------------------------


@pytest.fixture()
def tiny_scenarios(tmp_path):
    path = tmp_path / "tiny.toml"
    path.write_text(
        "[nominal]\nmax_episode_steps = 200\n\n[coarse]\nmax_episode_steps = 200\nencoder_counts = 256\n"
    )
    return path


def strip_compute(results):
    """The results without the compute times, which vary from run to run."""
    rows = []
    for r in results:
        r = dict(r)
        if "aggregate" in r:
            r["aggregate"] = {k: v for k, v in r["aggregate"].items() if k not in COMPUTE_KEYS}
            r["episodes"] = [{k: v for k, v in e.items() if k not in COMPUTE_KEYS} for e in r["episodes"]]
        rows.append(r)
    return rows


def test_run_writes_outputs_reproducibly(tmp_path, tiny_scenarios, capsys):
    outs = [tmp_path / "one", tmp_path / "two"]
    for out, workers in zip(outs, (1, 2)):  # in-process and in a pool: the same numbers
        argv = ["--policies", "zero,energy,td3", "--scenarios", str(tiny_scenarios), "--seeds", "2"]
        # td3 (no model shipped) was asked for and skipped: exit 1, the others' outputs written
        assert compare_command.run(parse([*argv, "--workers", str(workers), "--out", str(out), "--no-progress"])) == 1
    printed = capsys.readouterr().out
    assert "| energy | nominal |" in printed and "skipped td3 (nominal, coarse)" in printed

    for out in outs:
        for name in ("table.md", "results.csv", "results.json", "success.png", "trajectories.png"):
            assert (out / name).stat().st_size > 0, name
        assert (out / "success.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    first, second = (json.loads((out / "results.json").read_text())["results"] for out in outs)
    assert strip_compute(first) == strip_compute(second)

    by_key = {(r["policy"], r["scenario"]): r for r in first}
    assert len(by_key) == 6
    assert by_key["td3", "nominal"]["status"] == "skipped" and "td3" in by_key["td3", "nominal"]["reason"]
    zero = by_key["zero", "nominal"]
    assert zero["seeds"] == [0, 1] and [e["seed"] for e in zero["episodes"]] == [0, 1]
    assert zero["aggregate"]["swung_up_rate"] == 0.0 and zero["aggregate"]["max_abs_torque"] == 0.0
    assert zero["aggregate"]["upright_fraction_mean"] == 0.0
    assert all(e["steps"] == 200 for e in zero["episodes"])

    with open(outs[0] / "results.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [(r["policy"], r["status"]) for r in rows[:3]] == [
        ("zero", "ok"),
        ("energy", "ok"),
        ("td3", "skipped"),
    ]
    assert float(rows[1]["success_rate"]) == by_key["energy", "nominal"]["aggregate"]["swung_up_rate"]


RUNAWAY_SCENARIOS = "[nominal]\nmax_episode_steps = 50\n\n[spun]\nmax_episode_steps = 50\ntorque_bias = 1e6\n"


def test_runaways_are_counted_in_the_table_and_a_line_not_warned(tmp_path):
    # A bias of 1e6 N·m beside the amplifier spins the arm past the guard's 100 rad/s at once.
    (tmp_path / "spin.toml").write_text(RUNAWAY_SCENARIOS)
    argv = [sys.executable, "-m", "rip_gym.cli.main", "compare", "--policies", "zero", "--seeds", "3",
            "--scenarios", "spin.toml", "--workers", "2", "--out", "out"]  # fmt: skip
    done = subprocess.run(argv, cwd=tmp_path, capture_output=True, text=True, timeout=300, check=True)
    # no warning through the progress bar (which a terminal would show); a cold cache's notice aside
    assert done.stderr.replace(NOTICE + "\n", "") == ""
    table = done.stdout
    assert "| policy | scenario | success | t_up s | balanced | runaways |" in table
    assert "| zero | nominal | 0% | - | 0% | 0 |" in table and "| zero | spun | 0% | - | 0% | 3 |" in table
    assert "3 episodes ended by the env's runaway guard" in table and "zero / spun 3." in table
    assert (tmp_path / "out" / "table.md").read_text() == table[: table.index("\n\n1 policies")] + "\n"
    with open(tmp_path / "out" / "results.csv", newline="") as fh:
        assert [r["runaways"] for r in csv.DictReader(fh)] == ["0", "3"]
    spun = json.loads((tmp_path / "out" / "results.json").read_text())["results"][1]
    assert spun["aggregate"]["runaways"] == 3 and all(e["runaway"] for e in spun["episodes"])


@pytest.mark.filterwarnings("error")
def test_one_at_a_time_runaways_are_counted_as_in_a_batch():
    spun = {"max_episode_steps": 50, "torque_bias": 1e6}  # the single env would warn, but run_episode counts
    runs = [cmp.compare(["zero"], {"spun": spun}, [0, 1], workers=1, out=None, progress=False, batch=b)[0]
            for b in (1, None)]  # fmt: skip
    assert [r["aggregate"]["runaways"] for r in runs] == [2, 2]


def test_what_a_task_prints_is_kept_in_its_result_not_printed(capsys):
    result = cmp.run_task(cmp.Task("ilc", "short", {"max_episode_steps": 400}, (0,)))
    assert capsys.readouterr() == ("", "")  # not through the progress bar
    assert result["status"] == "ok" and result["output"].startswith("ilc: learned in ")


def test_cached_results_are_reused(tmp_path, monkeypatch):
    scenarios = {"nominal": {"max_episode_steps": 20}}
    first = cmp.compare(["zero"], scenarios, [3], workers=1, out=tmp_path, progress=False)
    assert len(list((tmp_path / "cache").glob("zero--nominal--*.json"))) == 1

    def fail(task, batch=None):
        raise AssertionError("ran a cached task")

    monkeypatch.setattr(cmp, "run_task", fail)
    assert cmp.compare(["zero"], scenarios, [3], workers=1, out=tmp_path, progress=False) == first
    with pytest.raises(AssertionError, match="cached"):
        cmp.compare(["zero"], scenarios, [3], workers=1, out=tmp_path, progress=False, fresh=True)


def test_unknown_policy_is_an_error(tmp_path):
    with pytest.raises(ValueError, match="unknown policies"):
        cmp.compare(["nope"], {"nominal": {}}, [0], out=None)


def trajectory_result(policy, theta2, t_up):
    """A result of run_task's shape with only what the trajectories figure reads."""
    t = np.arange(len(theta2)) * 0.005
    return {
        "policy": policy, "scenario": "nominal", "episodes": [{"swing_up_time": t_up}],
        "trajectory": {"seed": 0, "t": t.tolist(), "theta2": list(theta2)},
    }  # fmt: skip


def test_the_trajectories_figure_draws_a_spinning_pendulum_without_a_jump():
    steps = np.arange(1000)
    spinning = -UP + 0.05 * steps  # a turn every 126 steps, through upright and hanging
    balanced_a_turn_over = np.full(1000, UP - 2 * np.pi)  # upright too
    results = [
        trajectory_result("spin", spinning, None),
        trajectory_result("up", balanced_a_turn_over, 0.0),
        trajectory_result("down", np.full(1000, -UP), None),
    ]
    fig = cmp.trajectories_figure(results)
    panels = [ax for ax in fig.axes if ax.lines]
    assert [ax.get_title(loc="left") for ax in panels] == ["spin: not held", "up: held from 0.00 s", "down: not held"]
    spin, up, down = (ax.lines[0].get_ydata() for ax in panels)
    # the angle from upright: 0 to 180°, a step of 0.05 rad = 2.9° at most, also through hanging
    assert spin.min() < 1.5 and spin.max() > 178.5 and np.abs(np.diff(spin)).max() < 2.9 + 1e-9
    np.testing.assert_allclose(up, 0.0, atol=1e-9)
    np.testing.assert_allclose(down, 180.0)


def test_the_trajectories_figure_has_a_panel_a_policy_and_empties_the_odd_cell(tmp_path):
    results = [trajectory_result(f"p{k}", np.full(10, UP), 0.0) for k in range(5)]
    fig = cmp.trajectories_figure(results)
    assert len(fig.axes) == 6 and sum(ax.axison for ax in fig.axes) == 5
    path = cmp.plot_trajectories(results, tmp_path / "trajectories.png")
    assert path.read_bytes().startswith(b"\x89PNG")