"""``rip-gym robustness``: the scores' rules, the sweeps' levels, and a small grid run end to end."""

import csv
import dataclasses
import inspect
import json
import math
import pathlib
import subprocess
import sys

import numpy as np
import pytest

from rip_gym.evaluation import robustness as rb
from rip_gym.evaluation.compare import OK, check_scenario, compare
from rip_gym.envs.make import make_env
from rip_gym.sim.simulator import Simulator

UP = math.pi / 2
# The env keywords of issue 17's item 1, which the delay, lag and push criteria sweep.
ACTUATOR_KEYWORDS = {"action_delay", "torque_lag", "pushes"}
HAS_ACTUATOR = ACTUATOR_KEYWORDS <= set(inspect.signature(Simulator).parameters)
needs_actuator = pytest.mark.skipif(
    not HAS_ACTUATOR, reason="needs the env's action_delay, torque_lag and pushes"
)
# Two criteria over keywords of every rip-gym, two levels each, one repetition.
GRID = {
    "policies": ["energy", "nmpc"],
    "criteria": ["torque-noise", "washout-cutoff"],
    "levels": 2,
    "seeds": [0],
}
PAGE = pathlib.Path(__file__).parents[1] / "docs" / "robustness.md"


def png_size(path):
    """(width, height) in pixels of a PNG file, from its IHDR chunk."""
    data = pathlib.Path(path).read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", path
    return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")


def synthetic_board(criteria, levels, successes, p99s):
    """The leaderboard :func:`rb.robustness` makes of made-up tasks, without running any:
    ``successes(policy, scenario)`` gives a task's episodes' successes, `p99s` each policy's
    measured p99 step time over dt (the compute budget's timings)."""
    chosen = rb.chosen_criteria(criteria)
    cells, scenarios = rb.plan(chosen, levels)

    def task(policy, scenario, **body):
        return {"policy": policy, "scenario": scenario, "env": {}, "seeds": [0], "status": OK, "reason": None,
                **body}  # fmt: skip

    results = [
        task(policy, name, episodes=[{"swung_up": ok} for ok in successes(policy, name)])
        for policy in p99s
        for name in scenarios
    ]
    timings = [task(policy, rb.COMPUTE_SCENARIO, episodes=[{"swung_up": True}],
                    aggregate={"compute_p99_over_dt": p99}) for policy, p99 in p99s.items()]  # fmt: skip
    return rb._board(chosen, levels, cells, results, timings, "held")


# --- scores ------------------------------------------------------------------------------


def test_a_level_counts_when_more_than_half_of_its_repetitions_succeed():
    assert rb.level_counts([True, True, False]) and rb.level_counts([True])
    assert not rb.level_counts([True, False])  # half is not more
    assert not rb.level_counts([True, False, False])


def test_scores_of_a_synthetic_table():
    cells = {
        # 3 levels of 3 repetitions: 2/3 counts twice, 0/3 does not: 2 of 3 levels, where
        # the mean success rate would be 4/9
        "noise": [[True, True, False], [True, True, False], [False, False, False]],
        # DFKI's model score pools the cells: a parameter of 2 levels that count and one of
        # 4 that do not score 2/6, not the mean of 1 and 0; 1 of 2 is not more than half
        "model": [[True], [True], [False, True], [False], [False], [False]],
        "budget": [[True], [False]],
    }
    got = rb.scores(cells, overall=["noise", "model"])
    assert got == {"noise": 2 / 3, "model": 2 / 6, "budget": 0.5, "overall": (2 / 3 + 2 / 6) / 2}
    missing = rb.scores({"noise": [[True], None], "model": [[True]]}, overall=["noise", "model"])
    assert missing == {"noise": None, "model": 1.0, "overall": None}  # a task that did not run scores none


def test_the_final_state_rule_is_dfkis_tolerance():
    assert rb.final_success([12.0, UP + 0.34, 0.9, -0.9])  # any arm angle
    assert rb.final_success([0.0, UP - 2 * math.pi, 0.0, 0.0])  # upright a turn over
    for state in (
        [0.0, UP + 0.36, 0.0, 0.0],
        [0.0, UP, 1.1, 0.0],
        [0.0, UP, 0.0, -1.1],
        [0.0, -UP, 0.0, 0.0],
    ):
        assert not rb.final_success(state), state


# --- criteria, levels, scenarios ---------------------------------------------------------


def test_the_quick_levels_are_among_the_default_ones_bit_for_bit():
    for criterion in rb.CRITERIA:
        for sweep in criterion.sweeps:
            full, quick = sweep.levels(rb.LEVELS), sweep.levels(rb.QUICK_LEVELS)
            assert len(full) == rb.LEVELS and quick == full[:: (rb.LEVELS - 1) // (rb.QUICK_LEVELS - 1)]
            assert (full[0], full[-1]) == (sweep.low, sweep.high)


def test_the_plan_shares_the_nominal_scenario_and_keeps_the_episode():
    cells, scenarios = rb.plan(rb.chosen_criteria(["torque-noise", "control-period", "encoder-counts"]), 21)
    assert len(cells) == 3 * 21 and scenarios["nominal"] == {}
    nominal = [c for c in cells if c.scenario == "nominal"]
    # torque noise 0, encoder counts 1024 = 256·16^(10/20), dt 5 ms = 3 + 5·8/20 ms
    assert [(c.criterion, c.level) for c in nominal] == [
        ("torque-noise", 0.0), ("encoder-counts", 1024), ("control-period", 0.005)
    ]  # fmt: skip
    assert scenarios["encoder_counts=256"] == {"encoder_counts": 256} and "encoder_counts=4096" in scenarios
    for name, env in scenarios.items():
        if "dt" in env:
            assert env["max_episode_steps"] * env["dt"] == pytest.approx(rb.EPISODE, abs=env["dt"] / 2), name
    assert len(scenarios) == len({json.dumps(env, sort_keys=True) for env in scenarios.values()})


def test_the_model_criterion_keeps_the_plant_physical_and_the_controllers_nominal():
    (model,) = rb.chosen_criteria(["model"])
    assert [s.name for s in model.sweeps] == [
        "m1",
        "lc1",
        "I33_1",
        "Fv1",
        "Fc1",
        "m2",
        "lc2",
        "I2",
        "Fv2",
        "Fc2",
    ]
    inertias = model.sweeps[7].env(1.25)["params"]
    assert set(inertias) == {"I11_2", "I22_2", "I33_2", "I23_2"}  # link 2's tensor scaled as one
    cells, scenarios = rb.plan([model], rb.LEVELS)
    assert len(cells) == 10 * rb.LEVELS
    for name, env in scenarios.items():
        check_scenario(name, env)  # every level a valid plant
        assert set(env) <= {"params"}  # the plant only: the policies build their model from their own params


# DFKI's delay sweep, 0–0.04 s (double_pendulum, leaderboard/*/robustness_v2/benchmark_controller.py),
# and the lag's time constant 0–50 ms, as the page's table says both.
@pytest.mark.parametrize(
    "criterion, keyword, high, printed",
    [("time-delay", "action_delay", 0.04, "0–40 ms"), ("torque-response", "torque_lag", 0.05, "0–50 ms")],
)
def test_the_delay_and_lag_sweeps_span_what_dfki_and_the_page_say(criterion, keyword, high, printed):
    chosen = rb.chosen_criteria([criterion])
    (sweep,) = chosen[0].sweeps
    assert sweep.levels(rb.LEVELS) == pytest.approx([high * k / (rb.LEVELS - 1) for k in range(rb.LEVELS)])
    _, scenarios = rb.plan(chosen, rb.LEVELS)
    assert max(env.get(keyword, 0.0) for env in scenarios.values()) == high  # what the env is given
    lines = PAGE.read_text(encoding="utf-8").splitlines()
    (row,) = [line for line in lines if line.startswith(f"| `{criterion}`")]
    assert row.endswith(f"| {printed} |")


@pytest.mark.parametrize(
    "names, message", [(["nope"], "unknown criteria ['nope']; allowed: model, "), ([], "no criteria")]
)
def test_unknown_criteria_are_refused(names, message):
    with pytest.raises(ValueError, match=message.replace("[", r"\[").replace("]", r"\]")):
        rb.robustness(["energy"], names, out=None)


def test_bad_settings_are_refused_before_anything_runs(tmp_path):
    with pytest.raises(ValueError, match="unknown success rule 'all'; allowed: held, final"):
        rb.robustness(["energy"], ["torque-noise"], success="all", out=tmp_path)
    with pytest.raises(ValueError, match="levels must be an integer >= 2"):
        rb.robustness(["energy"], ["torque-noise"], levels=1, out=tmp_path)
    with pytest.raises(ValueError, match="does not take these arguments"):
        rb.robustness(["energy:gain=1"], ["torque-noise"], out=tmp_path)
    assert not any(tmp_path.iterdir())


# --- a small grid end to end -------------------------------------------------------------


@pytest.fixture(scope="module")
def grid(tmp_path_factory):
    out = tmp_path_factory.mktemp("robustness")
    board = rb.robustness(**GRID, workers=1, out=out, progress=False)
    return board, rb.write_leaderboard(board, out)


def test_a_small_grid_scores_every_policy_on_every_criterion(grid):
    board, paths = grid
    assert [r["policy"] for r in board["rows"]] == ["energy", "nmpc"]
    for row in board["rows"]:
        # the nominal level (no torque noise) counts; 0.5 N·m std, beyond the torque limit, does not
        assert (
            row["torque-noise"] == 0.5 and row["overall"] == (row["torque-noise"] + row["washout-cutoff"]) / 2
        )
    assert board["curves"]["nmpc"]["torque-noise"]["torque_noise"] == [1.0, 0.0]
    assert len(board["results"]) == 2 * 4 and all(r["status"] == "ok" for r in board["results"])
    for path in paths.values():
        assert path.stat().st_size > 0
    assert paths["curves"].read_bytes()[:8] == paths["scores"].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with open(paths["csv"], newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["policy"] for r in rows] == ["energy", "nmpc"] and float(rows[1]["torque-noise"]) == 0.5
    saved = json.loads(paths["json"].read_text())
    assert saved["rows"] == board["rows"] and [c["name"] for c in saved["criteria"]] == GRID["criteria"]


def test_the_command_writes_the_same_table_bit_for_bit(grid, tmp_path):
    board, paths = grid
    grid = [
        "--policies",
        "energy,nmpc",
        "--criteria",
        "torque-noise,washout-cutoff",
        "--levels",
        "2",
        "--seeds",
        "1",
    ]
    argv = [sys.executable, "-m", "rip_gym.cli.main", "robustness", *grid, "--out", "out", "--no-progress"]
    done = subprocess.run(argv, cwd=tmp_path, capture_output=True, text=True, timeout=600, check=False)
    assert done.returncode == 0, done.stderr
    assert "| policy | overall | torque-noise | washout-cutoff |" in done.stdout
    for row in board["rows"]:  # overall first, then the torque noise's 1/2
        assert f"| {row['policy']} | {row['overall']:.3f} | 0.500 |" in done.stdout
    assert "2 policies, 8 tasks, 8 episodes in " in done.stdout
    # 2 workers, no cache: the same table
    assert (tmp_path / "out" / "leaderboard.md").read_text() == paths["table"].read_text()
    for name in ("leaderboard.csv", "leaderboard.json", "curves.png", "scores.png"):
        assert (tmp_path / "out" / name).stat().st_size > 0


def test_the_curves_keep_every_controller_visible_where_they_are_equal(grid):
    board, _ = grid
    curves = board["curves"]
    # energy and nmpc both hold without torque noise and fall at 0.5 N·m std: the same line
    assert curves["energy"]["torque-noise"] == curves["nmpc"]["torque-noise"]
    panel = rb._curves_figure(board).axes[0]
    assert panel.get_title() == "torque-noise"
    energy, nmpc = panel.get_lines()
    assert energy.get_marker() != nmpc.get_marker()
    assert np.subtract(nmpc.get_ydata(), energy.get_ydata()) == pytest.approx([rb.CURVE_SPREAD] * 2)
    for line, policy in ((energy, "energy"), (nmpc, "nmpc")):
        truth = 100 * np.array(curves[policy]["torque-noise"]["torque_noise"])
        assert np.all(np.abs(line.get_ydata() - truth) <= rb.CURVE_SPREAD)  # within its offset of the truth


def test_one_criterion_alone_writes_its_figures_and_redraws_them(tmp_path):
    argv = [sys.executable, "-m", "rip_gym.cli.main", "robustness", "--policies", "energy", "--criteria",
            "time-delay", "--levels", "2", "--seeds", "1", "--out", "out", "--no-progress"]  # fmt: skip
    done = subprocess.run(argv, cwd=tmp_path, capture_output=True, text=True, timeout=600, check=False)
    assert done.returncode == 0, done.stderr
    assert "| energy | 0.500 | 0.500 |" in done.stdout  # held without delay, felled by 40 ms
    figures = [tmp_path / "out" / name for name in ("curves.png", "scores.png")]
    drawn = [f.read_bytes() for f in figures]
    assert all(png_size(f)[0] > 200 for f in figures)
    for f in figures:
        f.unlink()
    redraw = [*argv[:4], "--redraw", "--out", "out"]
    again = subprocess.run(redraw, cwd=tmp_path, capture_output=True, text=True, timeout=600, check=False)
    assert again.returncode == 0, again.stderr
    assert [f.read_bytes() for f in figures] == drawn  # the same pixels, from leaderboard.json alone
    (tmp_path / "empty").mkdir()
    refused = subprocess.run([*argv[:4], "--redraw", "--out", "empty"], cwd=tmp_path, capture_output=True,
                             text=True, timeout=600, check=False)  # fmt: skip
    assert refused.returncode == 2 and refused.stderr.splitlines() == [
        "rip-gym robustness: error: no saved leaderboard at empty/leaderboard.json: "
        "a run of rip-gym robustness writes one"
    ]


def test_the_compute_budget_alone_writes_its_figures(tmp_path):
    board = rb.robustness(["energy"], ["compute-budget"], levels=2, seeds=[0], workers=1, out=None,
                          progress=False)  # fmt: skip
    (row,) = board["rows"]
    assert row["overall"] is None  # no simulated criterion to average
    paths = rb.write_leaderboard(board, tmp_path)
    assert all(png_size(paths[name])[0] > 200 for name in ("curves", "scores"))


def test_the_compute_budget_is_measured_and_not_in_the_overall_score():
    criteria = ["torque-noise", "compute-budget"]
    board = rb.robustness(["energy"], criteria, levels=2, seeds=[0], workers=1, out=None, progress=False)
    (row,) = board["rows"]
    p99 = row["compute_p99_over_dt"]
    assert (
        p99 > 0 and row["compute-budget"] == ((p99 <= 0.01) + (p99 <= 1.0)) / 2
    )  # budgets of 1 %, 100 % of dt; that it stays out of overall: the timing-free test below
    table = rb.format_leaderboard(board)
    assert (
        "| policy | overall | torque-noise | compute-budget † |" in table
        and "† measured, machine dependent" in table
    )
    timing = [r for r in board["results"] if r["scenario"] == rb.COMPUTE_SCENARIO]
    assert len(timing) == 1 and timing[0]["episodes"][0]["steps"] == 1000


def test_the_measured_compute_budget_stays_out_of_the_overall_score_whatever_the_timing():
    # made-up timings, so that the budget scores 1 and 0 beside a torque noise of 1/2
    rule = {"nominal": [True, True, False], "torque_noise=0.5": [False, False, False]}
    board = synthetic_board(["torque-noise", "compute-budget"], 2, lambda _, name: rule[name],
                            {"fast": 0.005, "slow": 2.0})  # fmt: skip
    fast, slow = board["rows"]
    assert (fast["compute-budget"], slow["compute-budget"]) == (1.0, 0.0)  # 0.005 fits 1 % of dt, 2 no budget
    # the majority rule's 1/2 (the mean success rate would be 1/3), and overall that alone
    assert fast["torque-noise"] == slow["torque-noise"] == fast["overall"] == slow["overall"] == 0.5
    assert (fast["compute_p99_over_dt"], slow["compute_p99_over_dt"]) == (0.005, 2.0)
    assert board["curves"]["fast"]["torque-noise"]["torque_noise"] == [2 / 3, 0.0]


def test_the_scores_heatmap_writes_every_score_and_fits_1280_px(tmp_path):
    rng = np.random.default_rng(27)
    policies = {f"controller-{k}": float(rng.uniform(0.005, 0.5)) for k in range(8)}
    draws = {}

    def successes(policy, scenario):
        return draws.setdefault((policy, scenario), [bool(b) for b in rng.integers(0, 2, 3)])

    board = synthetic_board(None, 3, successes, policies)  # every criterion, 8 controllers as the default
    figure = rb._scores_figure(board)
    (ax,) = figure.axes
    columns = ["overall", *(c.name for c in rb.CRITERIA)]  # overall first, the measured one last
    assert [t.get_text() for t in ax.get_xticklabels()] == [*columns[:-1], "compute-budget †"]
    assert [t.get_text() for t in ax.get_yticklabels()] == list(policies)
    written = {(round(t.get_position()[1]), round(t.get_position()[0])): t.get_text() for t in ax.texts}
    rows = board["rows"]
    assert written == {(i, j): f"{row[c]:.3f}" for i, row in enumerate(rows) for j, c in enumerate(columns)}
    width, height = png_size(rb.write_figures(board, tmp_path)["scores"])
    assert width <= 1280 and height <= 720


# --- with the env's delay, lag and pushes (issue 17, item 1) -----------------------------


def _held(held, value):
    """Whether an env holds a scenario's `value`: a number it keeps as a range is (v, v)."""
    if isinstance(value, dict):
        return all(_held(held[key], v) for key, v in value.items())
    return held == value or held == (value, value)


def _settings(env, keys):
    """What a built env holds: its plant's parameters by name, its simulator's `keys`, and
    its episode's length (gym.make's, which the simulator does not see)."""
    sim = env.unwrapped.sim
    held = {key: getattr(sim, key) for key in keys}
    held.update(params=dataclasses.asdict(sim.params), max_episode_steps=env.spec.max_episode_steps)
    return held


@needs_actuator
def test_every_scenario_of_the_full_suite_builds_an_env():
    _, scenarios = rb.plan(rb.CRITERIA, rb.LEVELS)
    keys = {key for env in scenarios.values() for key in env} - {"params", "max_episode_steps"}
    nominal = _settings(make_env(), keys)
    for name, env in scenarios.items():
        held = _settings(make_env(**env), keys)
        assert _held(held, env), name  # the scenario's keywords, as the scenario gives them
        changed = {key for key in held if held[key] != nominal[key]}
        changed |= {f"params.{p}" for p, v in held["params"].items() if v != nominal["params"][p]}
        swept = set(env) | {f"params.{p}" for p in env.get("params", {})}
        assert changed <= swept, (name, changed - swept)  # and the nominal env's everywhere else


@needs_actuator
def test_the_delay_lag_and_push_criteria_run_and_their_zero_level_counts():
    board = rb.robustness(["energy"], ["torque-response", "time-delay", "perturbations"], levels=2, seeds=[0],
                          workers=1, out=None, progress=False, told=False)  # fmt: skip
    (row,) = board["rows"]
    curves = board["curves"]["energy"]
    # the zero levels are the nominal env, which energy holds; 50 ms of lag and 40 ms of delay fell it
    assert curves["torque-response"]["torque_lag"] == curves["time-delay"]["action_delay"] == [1.0, 0.0]
    assert row["torque-response"] == row["time-delay"] == 0.5 and row["perturbations"] in (0.5, 1.0)
    tasks = {r["scenario"]: r for r in board["results"]}
    assert {name: task["env"] for name, task in tasks.items()} == {
        "nominal": {},
        "torque_lag=0.05": {"torque_lag": 0.05},
        "action_delay=0.04": {"action_delay": 0.04},
        "push_peak=0.2": {"pushes": {**rb._PUSHES, "peak": 0.2}},
    }
    assert curves["perturbations"]["push_peak"][0] == 1.0
    # the pushes of 0.2 N·m act: the same start, another episode
    (pushed,), (nominal,) = tasks["push_peak=0.2"]["episodes"], tasks["nominal"]["episodes"]
    assert pushed["return"] != nominal["return"] and pushed["control_effort"] != nominal["control_effort"]


# --- rows told the level's actuator --------------------------------------------------------


def test_the_told_rows_are_the_model_based_policies():
    told = rb.told_specs([*rb.DEFAULT_POLICIES, "nmpc:release=0.4", "energy:actuator={'action_delay': 0.01}"])
    assert told == {
        f"{name}+actuator": f"{name}:actuator=env"
        for name in ("energy", "lqr", "nmpc", "nmpc-alone", "nmpc-robust", "ilc", "nmpc:release=0.4")
    }  # sac and ppo take no actuator; a policy told one already keeps it


def test_a_told_row_runs_the_levels_with_an_actuator_and_holds_where_the_blind_falls():
    # time-delay at 0, 20 and 40 ms: blind energy falls at 20 ms, told it holds there
    # (benchmark_told: 20 of 20 seeds told, 0 of 20 blind); torque noise has no actuator
    board = rb.robustness(["energy", "zero"], ["time-delay", "torque-noise"], levels=3, seeds=[0], workers=1,
                          out=None, progress=False)  # fmt: skip
    assert [r["policy"] for r in board["rows"]] == ["energy", "energy+actuator", "zero"]
    assert board["settings"]["told"] == ["energy+actuator"]
    told_tasks = {r["scenario"]: r for r in board["results"] if r["policy"] == "energy+actuator"}
    assert {name: task["env"] for name, task in told_tasks.items()} == {
        "action_delay=0.02": {"action_delay": 0.02}, "action_delay=0.04": {"action_delay": 0.04}
    }  # fmt: skip
    curves = board["curves"]
    assert curves["energy"]["time-delay"]["action_delay"][:2] == [1.0, 0.0]
    assert curves["energy+actuator"]["time-delay"]["action_delay"][:2] == [1.0, 1.0]
    # where the level has no actuator, told is the blind policy, bit for bit: the blind's cells
    assert curves["energy+actuator"]["torque-noise"] == curves["energy"]["torque-noise"]
    rows = {r["policy"]: r for r in board["rows"]}
    assert rows["energy+actuator"]["torque-noise"] == rows["energy"]["torque-noise"]
    assert rows["energy+actuator"]["time-delay"] > rows["energy"]["time-delay"]


def test_told_an_all_zero_actuator_a_policy_runs_the_blind_episode_bit_for_bit():
    nominal = {"nominal": {}}
    blind, told = ([{k: v for k, v in episode.items() if not k.startswith("compute_")}  # the clock's
                    for episode in compare([spec], nominal, [0, 1], workers=1, out=None, progress=False)[0]["episodes"]]
                   for spec in ("nmpc", "nmpc:actuator=env"))  # fmt: skip
    assert blind == told and blind[0]["swung_up"]


def test_no_told_rows_without_a_level_that_has_an_actuator_or_when_asked():
    for criterion, told in (("torque-noise", True), ("time-delay", False)):
        board = rb.robustness(["energy"], [criterion], levels=2, seeds=[0], workers=1, out=None, progress=False,
                              told=told)  # fmt: skip
        assert [r["policy"] for r in board["rows"]] == ["energy"] and board["settings"]["told"] == []
        assert {r["policy"] for r in board["results"]} == {"energy"}
