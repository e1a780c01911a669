"""System identification (issue 11): runs and their CSV files, the excitation policy, the
base-parameter convention, the fit against hidden rigs, the params file, the command line
and the Minari export.

The goals are checked against the parameters hidden in the simulated rigs (drawn by
``experiments.identify.hidden_rig``), not against the package's own output: inertial and
gravity base parameters within 3 %, Fv1 within 10 %, Fc1 within 20 %, and a fit of at
least 90 % by free simulation on held-out 2 s windows.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest

import rip_gym
from experiments import identify as experiment
from experiments.identify import INERTIAL, hidden_rig, independent_run, simulated_runs
from rip_gym.cli.identify import configure_identify, configure_record
from rip_gym.cli.main import main
from rip_gym.identification import (
    BASE,
    ConventionWarning,
    NotExcitedWarning,
    Run,
    base_of,
    identify,
    load_runs,
    params_from_base,
    read_csv,
    record,
    record_minari,
    write_csv,
)
from rip_gym.identification.base import CONVENTION_FIELDS
from rip_gym.model.params import PRESETS, get_params
from rip_gym.policies.excite import SIGNALS, ExcitationPolicy
from rip_gym.policies.registry import make_policy, policy_names, register_policy
from said import said_lines

if "excite" not in policy_names():  # until the registry names it
    register_policy("excite", "rip_gym.policies.excite:ExcitationPolicy")


def _run(n: int = 50, rates: bool = True) -> Run:
    rng = np.random.default_rng(0)
    t = 0.005 * np.arange(n)
    extra = {"theta1_dot": rng.normal(size=n), "theta2_dot": rng.normal(size=n)} if rates else {}
    # Random angles, but within the model's speeds (a random walk of 0.01 rad steps).
    return Run(t=t, u=rng.uniform(-0.4, 0.4, n), theta1=np.cumsum(rng.normal(scale=0.01, size=n)),
               theta2=-np.pi / 2 + 0.01 * rng.normal(size=n), settings={"dt": "0.005", "policy": "excite"},
               **extra)  # fmt: skip


# --- runs and CSV -----------------------------------------------------------------------


@pytest.mark.parametrize("rates", [True, False])
def test_csv_round_trip_keeps_columns_and_settings(tmp_path, rates):
    run = _run(rates=rates)
    back = read_csv(write_csv(run, tmp_path / "run.csv"))
    for column in ("t", "u", "theta1", "theta2") + (("theta1_dot", "theta2_dot") if rates else ()):
        np.testing.assert_allclose(getattr(back, column), getattr(run, column), rtol=1e-11, atol=1e-12)
    assert back.has_rates is rates
    assert back.settings == {"dt": "0.005", "policy": "excite"}


def test_csv_columns_in_any_order_and_comments_anywhere(tmp_path):
    path = tmp_path / "hw.csv"
    path.write_text(
        "# rig: bench 2\ntheta2,t,theta1,u\n-1.5,0,0,0.1\n# a note\n\n-1.4,0.005,0.01,0.2\n-1.3,0.01,0.02,0\n"
    )
    run = read_csv(path)
    np.testing.assert_allclose(run.theta2, [-1.5, -1.4, -1.3])
    np.testing.assert_allclose(run.u, [0.1, 0.2, 0.0])
    assert run.dt == pytest.approx(0.005) and not run.has_rates
    assert run.settings == {"rig": "bench 2"}


@pytest.mark.parametrize(
    "text, message",
    [
        ("t,u,theta1\n0,0,0\n", "missing column(s) ['theta2']"),
        ("t,u,theta1,theta2,speed\n0,0,0,0,0\n", "unknown column(s) ['speed']"),
        ("t,u,theta1,theta2\n0,0,0,0\n0.005,x,0,0\n", "bad.csv:3: column u: 'x' is not a finite number"),
        ("t,u,theta1,theta2\n0,0,0,0\n0.005,0,nan,0\n", "bad.csv:3: column theta1"),
        (
            "# only a comment\nt,u,theta1,theta2\n0,0,0,0\n0.005,0,0\n",
            "bad.csv:4: 3 values, the header has 4",
        ),
        ("t,u,theta1,theta2\n0,0,0,0\n0.005,0,0,0\n0.02,0,0,0\n", "evenly spaced"),
        ("t,u,theta1,theta2,theta1_dot\n0,0,0,0,0\n0.005,0,0,0,0\n", "both rates"),
        ("# nothing\n", "no header line"),
        ("t,u,theta1,theta2\n", "no data rows"),
    ],
)
def test_bad_csv_files_raise_naming_file_line_and_column(tmp_path, text, message):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(ValueError) as err:
        read_csv(path)
    assert message in str(err.value) and "bad.csv" in str(err.value)


def test_load_runs_reads_folders_and_rejects_missing_paths(tmp_path):
    for j in range(2):
        write_csv(_run(), tmp_path / f"run_{j}.csv")
    assert len(load_runs([tmp_path])) == 2
    with pytest.raises(ValueError, match="no run file or folder"):
        load_runs([tmp_path / "nope.csv"])
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="no \\*.csv"):
        load_runs([tmp_path / "empty"])


# --- excitation ---------------------------------------------------------------------------


def _excite(signal: str, params=PRESETS["default"], seconds: float = 20.0, seed: int = 0, **kwargs) -> Run:
    env = gym.make(rip_gym.ENV_ID, params=params, max_episode_steps=round(seconds / 0.005))
    (run,) = record(ExcitationPolicy(env, signal=signal, seed=seed, **kwargs), env, 1, seed=seed)
    return run


@pytest.mark.parametrize("signal", SIGNALS)
def test_excitation_stays_within_torque_and_travel_limits_on_hidden_rigs(signal):
    rng = np.random.default_rng(7)
    for params in (PRESETS["default"], hidden_rig(rng), hidden_rig(rng)):
        run = _excite(signal, params)
        assert np.abs(run.u).max() <= 0.45
        assert np.abs(run.theta1).max() < math.pi  # the default arm_limit
        assert np.ptp(run.theta2) > 0.5  # it does swing the pendulum


def test_excitation_is_deterministic_given_its_seed_and_peaks_at_its_amplitude():
    env = gym.make(rip_gym.ENV_ID)
    for signal in SIGNALS:
        a, b, c = (ExcitationPolicy(env, signal=signal, amplitude=0.2, seed=s) for s in (3, 3, 4))
        np.testing.assert_array_equal(a.values, b.values)
        assert np.abs(a.values).max() == pytest.approx(0.2)
        if signal != "chirp":  # the sweep has no random part
            assert not np.array_equal(a.values, c.values)
    u1, u2 = (_excite("multisine", seconds=2.0, seed=5).u for _ in range(2))
    np.testing.assert_array_equal(u1, u2)


def test_excitation_plays_another_realization_each_episode_and_the_same_for_the_same_seed():
    env = gym.make(rip_gym.ENV_ID, max_episode_steps=400)
    first, again = ([r.u for r in record(ExcitationPolicy(env, seed=5), env, 2, seed=0)] for _ in range(2))
    assert not np.allclose(first[0], first[1])
    for a, b in zip(first, again):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"signal": "sine"}, "unknown signal"),
        ({"amplitude": 0.5}, "amplitude"),
        ({"band": (5.0, 1.0)}, "band"),
        ({"band": (1.0, 200.0)}, "Nyquist"),
        ({"arm_limit": 0.0}, "arm_limit"),
        ({"centring": 1.0}, "centring"),
        ({"band": (0.01, 0.05), "period": 1.0}, "no harmonic"),
    ],
)
def test_excitation_rejects_bad_arguments(kwargs, message):
    with pytest.raises(ValueError, match=message):
        ExcitationPolicy(gym.make(rip_gym.ENV_ID), **kwargs)


# --- base parameters and convention -----------------------------------------------------


def test_convention_maps_default_to_itself_and_any_rig_to_the_same_model():
    default = PRESETS["default"]
    mapped = params_from_base(base_of(default))
    np.testing.assert_allclose(list(mapped.as_dict().values()), list(default.as_dict().values()), rtol=1e-12)
    rng = np.random.default_rng(1)
    for _ in range(5):
        rig = hidden_rig(rng)
        mapped = params_from_base(base_of(rig))
        np.testing.assert_allclose(base_of(mapped), base_of(rig), rtol=1e-12)
        assert all(getattr(mapped, f) == getattr(default, f) for f in CONVENTION_FIELDS)


def test_convention_rejects_a_coupling_of_the_wrong_sign():
    base = base_of(PRESETS["default"])
    base[BASE.index("m12_s")] *= -1
    with pytest.raises(ValueError, match="direction"):
        params_from_base(base)


# --- identification against hidden rigs -------------------------------------------------


def _assert_goals(ident, truth) -> None:
    true = dict(zip(BASE, base_of(truth)))
    for name in INERTIAL:
        assert ident.base[name] == pytest.approx(true[name], rel=0.03), name
    assert ident.base["Fv1"] == pytest.approx(true["Fv1"], rel=0.10)
    assert ident.base["Fc1"] == pytest.approx(true["Fc1"], rel=0.20)
    assert ident.fit["windows"] >= 2 and ident.fit["window_s"] == 2.0
    assert ident.fit["theta1"] >= 90 and ident.fit["theta2"] >= 90
    assert not ident.not_excited


@pytest.fixture(scope="module")
def recorded():
    """A hidden rig, a good run recorded on it (20 s of excitation) and a 10 s one to validate on."""
    truth = hidden_rig(np.random.default_rng(2024))
    return (truth, *simulated_runs(truth, seed=3))


def test_identify_meets_the_goals_on_a_hidden_rig(recorded):
    truth, run, validation = recorded
    assert run.t[-1] == pytest.approx(19.995)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # neither a not-excited warning nor a convergence one
        ident = identify([run], holdout=[validation])
    _assert_goals(ident, truth)
    # the standard errors are honest: each error within 5 of them
    true = dict(zip(BASE, base_of(truth)))
    for name in INERTIAL + ("Fv1", "Fc1"):
        assert abs(ident.base[name] - true[name]) < 5 * ident.base_std[name] + 1e-9, name
    # and the linear stage alone is a start, not the answer
    assert any(abs(ident.linear[n] / true[n] - 1) > abs(ident.base[n] / true[n] - 1) for n in INERTIAL)


@pytest.fixture(scope="module")
def independent():
    """A rig and two 12 s runs on a plant integrated by solve_ivp with a smooth Coulomb law
    (``experiments.identify.independent_run``), not by rip-gym's simulator.

    12 s: the last 20 % of each holds one held-out window of 2 s (after its 0.25 s of state
    estimate), two in all; the errors were at most 0.45 %, 0.9 % and 1.3 % (of 3 %, 10 % and
    20 %), as against 0.43 %, 0.8 % and 1.2 % on runs of 20 s and 10 s."""
    truth = hidden_rig(np.random.default_rng(99))
    return truth, [independent_run(truth, 12.0, seed=k) for k in range(2)]


def test_identify_meets_the_goals_on_an_independently_integrated_csv_run(tmp_path, independent):
    """Written as CSV, read back, the last 20 % of each run held out."""
    truth, runs = independent
    for k, run in enumerate(runs):
        write_csv(run, tmp_path / f"run_{k}.csv")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ident = identify(load_runs([tmp_path]), holdout=0.2)
    _assert_goals(ident, truth)
    assert ident.fit["theta2_offset"] == 0 and ident.fit["torque_shift"] == 0


def test_identify_adapts_a_log_zeroed_hanging_with_the_torque_a_sample_late(independent):
    """A hardware log's conventions: θ2 = 0 hanging, and u[k] the torque applied up to t[k]."""
    truth, runs = independent
    logged = [
        dataclasses.replace(r, theta2=r.theta2 + np.pi / 2, u=np.concatenate([[0.0], r.u[:-1]])) for r in runs
    ]
    with pytest.warns(ConventionWarning) as caught:
        ident = identify(logged[:1], holdout=logged[1:])
    assert len(caught) == 2 and "θ2 fits far better" in str(caught[0].message)
    assert "1 sample later" in str(caught[1].message)
    assert ident.fit["theta2_offset"] == pytest.approx(-np.pi / 2) and ident.fit["torque_shift"] == 1
    _assert_goals(ident, truth)


def test_identify_finds_an_arm_spring_and_a_constant_arm_torque():
    """A cable's spring Ks1 and a constant torque on the arm (an amplifier's offset, or the spring's
    zero away from the encoder's): both recovered from 20 s of excitation, the rest as well as
    without them; left out of the fit, the same 4 mN·m took the arm's inertia 8-10 % low."""
    env = gym.make(rip_gym.ENV_ID, params={"Ks1": 0.02}, torque_bias=0.004, max_episode_steps=4000)
    (run,) = record(ExcitationPolicy(env, signal="multisine", seed=3), env, 1, seed=3)
    ident = identify([run])
    assert ident.base["Ks1"] == pytest.approx(0.02, rel=0.01) and ident.params.Ks1 == ident.base["Ks1"]
    assert ident.base["tau1"] == pytest.approx(0.004, rel=0.01) and ident.base_std["tau1"] < 1e-4
    truth = base_of(get_params({"Ks1": 0.02}))
    for name in ("m11_0", "m11_90", "m22", "mgl", "Fv1", "Fc1"):
        assert ident.base[name] == pytest.approx(truth[BASE.index(name)], rel=0.01), name
    assert ident.fit["theta1"] > 95.0 and ident.fit["theta2"] > 95.0


def test_not_moving_pendulum_warns_and_keeps_the_reference():
    n = 2000
    still = Run(t=0.005 * np.arange(n), u=np.zeros(n), theta1=np.zeros(n), theta2=np.full(n, -np.pi / 2))
    with pytest.warns(NotExcitedWarning, match="do not excite m22"):
        ident = identify([still])
    assert {"m11_0", "m22", "mgl", "Fv1"} <= set(ident.not_excited)
    np.testing.assert_allclose(base_of(ident.params), base_of(PRESETS["default"]), rtol=0.05, atol=1e-9)
    assert ident.fit["theta1"] is None and ident.fit["theta2"] is None


def test_identify_rejects_bad_arguments():
    with pytest.raises(ValueError, match="one or more Run"):
        identify([])
    with pytest.raises(ValueError, match="holdout"):
        identify([_run(2000)], holdout=1.0)
    with pytest.raises(ValueError, match="too short"):
        identify([_run(150)], holdout=0.0)
    for kwargs, message in (
        ({"substeps": 0}, "substeps"),
        ({"window": 0.0}, "window"),
        ({"cutoff": 150.0}, "cutoff"),
    ):
        with pytest.raises(ValueError, match=message):
            identify([_run(2000)], **kwargs)


def test_the_linear_stage_alone_estimates_the_arms_friction(recorded):
    """Stage 2 repairs a wrong start, so the linear stage is checked by itself: the arm's
    Coulomb column with its sign dropped (|θ̇1| for sgn θ̇1) gave Fv1 +34 % and Fc1 −100 %
    here, and passed every other test."""
    truth, run, _ = recorded
    true = dict(zip(BASE, base_of(truth)))
    linear = identify([run], refine=False).linear
    assert linear["Fv1"] == pytest.approx(true["Fv1"], rel=0.15)  # the stage's bias here: −7 %
    assert linear["Fc1"] == pytest.approx(true["Fc1"], rel=0.25)  # −14 %


# --- hardware users' logging mistakes ---------------------------------------------------


@pytest.fixture(scope="module")
def good_run(recorded):
    """The good recorded run that the logging mistakes are made from."""
    return recorded[1]


@pytest.mark.parametrize(
    "mistake, message",
    [
        (lambda r: {"theta1": -r.theta1}, r"θ1 seems to count the other way round.*Negate theta1"),
        (lambda r: {"theta2": -r.theta2}, r"θ2 seems to count the other way round.*Negate theta2"),
        (lambda r: {"theta1": -r.theta1, "theta2": r.theta2 + np.pi / 2},  # and zeroed hanging
         r"θ1 seems to count the other way round.*Negate theta1"),
        (lambda r: {"u": -r.u}, r"torque u seems to have the opposite sign.*Negate u"),
        (lambda r: {"theta1": np.degrees(r.theta1), "theta2": np.degrees(r.theta2)},
         r"in degrees\? They must be in radians: multiply theta1 and theta2 by π/180"),
        (lambda r: {"theta2": np.mod(r.theta2 + np.pi / 2, 2 * np.pi)},  # zeroed hanging, in [0, 2π)
         r"theta2 .* wrapped: they must be unwrapped"),
        (lambda r: {"t": 1000 * r.t}, r"is t in milliseconds\? It must be in seconds: divide it by 1000"),
    ],
    ids=["arm reversed", "pendulum reversed", "arm reversed, zeroed hanging", "torque reversed", "degrees",
         "wrapped", "milliseconds"],
)  # fmt: skip
def test_a_logging_mistake_is_named_with_its_fix_before_the_fit(good_run, mistake, message):
    bad = dataclasses.replace(good_run, **mistake(good_run))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no ConventionWarning for a θ2 zero either
        with pytest.raises(ValueError, match=message) as refused:
            identify([bad])
    if "Negate" in message:  # and says which way the angles count
        assert "θ1 grows the way a positive torque u turns the arm" in str(refused.value)


@pytest.mark.parametrize(
    "header, hint",
    [
        ("t u theta1 theta2 theta1_dot theta2_dot", "separated by commas, not spaces: t,u,theta1,theta2,"),
        ("t;u;theta1;theta2;theta1_dot;theta2_dot", "separated by commas, not semicolons"),
        ("t (s),u [N·m],theta 1,theta2,theta1_dot,theta2_dot",
         "bare names, without quotes, spaces or units, which are s, N·m, rad and rad/s: 't (s)' → 't', "
         "'u [N·m]' → 'u', 'theta 1' → 'theta1'"),
    ],
)  # fmt: skip
def test_a_header_with_spaces_or_units_says_how_to_write_it(tmp_path, good_run, header, hint):
    path = write_csv(good_run, tmp_path / "run.csv")
    lines = path.read_text().splitlines()
    lines[[line.startswith("t,") for line in lines].index(True)] = header
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(ValueError, match="header") as refused:
        read_csv(path)
    assert hint in str(refused.value)


def test_identify_on_the_command_line_names_a_reversed_arm_in_one_line(tmp_path, good_run, capsys):
    write_csv(dataclasses.replace(good_run, theta1=-good_run.theta1), tmp_path / "run.csv")
    assert main(["identify", str(tmp_path / "run.csv")]) == 2
    err = capsys.readouterr().err
    lines = said_lines(err)
    assert len(lines) == 1 and lines[0].startswith("rip-gym identify: error: θ1 seems to count the other way round")


# --- params files -----------------------------------------------------------------------


def test_params_file_is_accepted_by_the_env_and_the_policies(tmp_path):
    rig = hidden_rig(np.random.default_rng(5))
    report = tmp_path / "report.json"
    report.write_text(json.dumps({"params": rig.as_dict(), "std": {"m1": None}, "fit": {}}))
    flat = tmp_path / "flat.json"
    flat.write_text(json.dumps({"m2": 0.05, "Fv1": 0.02}))
    env = gym.make(rip_gym.ENV_ID, params=str(report))
    assert env.unwrapped.params == rig
    assert get_params(str(flat)) == PRESETS["default"].replace(m2=0.05, Fv1=0.02)
    assert make_policy("lqr", env, params=str(report)).params == rig
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"params": {"m2": -1.0}}))
    for path, message in ((bad, "bad.json.*m2"), (tmp_path / "missing.json", "cannot read")):
        with pytest.raises(ValueError, match=message):
            gym.make(rip_gym.ENV_ID, params=str(path))


# --- command line -----------------------------------------------------------------------


def _cli(configure, argv):
    parser = argparse.ArgumentParser()
    configure(parser)
    args = parser.parse_args(argv)
    return args.run(args)


def test_record_identify_control_in_three_commands(tmp_path, capsys):
    rig = tmp_path / "rig.json"
    rig.write_text(json.dumps({"params": hidden_rig(np.random.default_rng(8)).as_dict()}))
    runs = tmp_path / "runs"
    # 12 s a run: its last 20 % holds one held-out window of 2 s after 0.25 s of state estimate.
    assert _cli(configure_record, ["excite", "--seeds", "2", "--env", f"params={rig}",
                                   "--env", "max_episode_steps=2400", "--out", str(runs)]) == 0  # fmt: skip
    assert "run_001.csv: 2400 samples of 5 ms" in capsys.readouterr().out
    assert read_csv(runs / "run_000.csv").settings["policy"] == "excite"
    out = {name: tmp_path / name for name in ("report.json", "params.json", "fit.png")}
    assert _cli(configure_identify, [str(runs), "--json", str(out["report.json"]), "--params-out",
                                     str(out["params.json"]), "--plot", str(out["fit.png"])]) == 0  # fmt: skip
    text = capsys.readouterr().out
    assert "m11_0" in text and "±" in text and "fit on held-out data" in text
    report = json.loads(out["report.json"].read_text())
    assert set(report) >= {"params", "std", "fit"} and set(report["params"]) == set(
        PRESETS["default"].as_dict()
    )
    assert (
        report["std"]["l2"] is None
        and report["std"]["m1"] > 0
        and report["std"]["m2"] > 0
        and report["fit"]["theta2"] >= 90
    )
    assert out["fit.png"].stat().st_size > 10_000
    linear = tmp_path / "linear.json"
    assert _cli(configure_identify, [str(runs / "run_000.csv"), "--validate", str(runs / "run_001.csv"),
                                     "--linear", "--json", str(linear)]) == 0  # fmt: skip
    assert "by linear least squares in" in capsys.readouterr().out
    strict = json.loads(linear.read_text(), parse_constant=lambda c: pytest.fail(f"{c} in the JSON"))
    assert strict["fit"]["refined"] is False and strict["fit"]["residual_rad"] is None
    env = gym.make(rip_gym.ENV_ID, params=str(rig))
    policy = make_policy("nmpc", env, params=str(out["params.json"]))
    assert policy is not None


def test_cli_bad_input_raises_value_error(tmp_path):
    with pytest.raises(ValueError, match="no run file"):
        _cli(configure_identify, [str(tmp_path / "none.csv")])
    with pytest.raises(ValueError, match="unknown policy"):
        _cli(configure_record, ["bogus", "--out", str(tmp_path)])


# --- Minari -----------------------------------------------------------------------------


def test_record_writes_a_minari_dataset_with_the_same_episodes(tmp_path, monkeypatch, capsys):
    import minari  # the test extra installs it

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    assert _cli(configure_record, ["excite", "--seeds", "2", "--env", "max_episode_steps=200",
                                   "--out", str(tmp_path / "runs"), "--minari", "rip-gym/excite-v0"]) == 0  # fmt: skip
    assert "2 episode(s), 400 steps" in capsys.readouterr().out
    dataset = minari.load_dataset("rip-gym/excite-v0")
    episodes = list(dataset.iterate_episodes())
    run = read_csv(tmp_path / "runs" / "run_001.csv")
    np.testing.assert_allclose(episodes[1].actions[:, 0] * 0.45, run.u, rtol=1e-6)
    assert episodes[1].observations.shape == (201, 6)


# --- the experiment ---------------------------------------------------------------------


def test_experiment_writes_its_tables_and_plot(tmp_path, capsys):
    """The smallest configuration: no rig of rip-gym's simulator, only the independent one,
    no control episodes, and runs of 5 s and 2.5 s (what the tables need: a fit, and one
    held-out window of 2 s after its 0.25 s of state estimate)."""
    argv = ["--rigs", "0", "--seeds", "0", "--seconds", "5", "2.5", "--out", str(tmp_path)]
    assert experiment.main(argv) == 0
    assert "rig independent:" in capsys.readouterr().out
    table = (tmp_path / "identify.md").read_text()
    assert "| independent |" in table and "| all |" in table
    rows = (tmp_path / "identify.csv").read_text().splitlines()
    assert rows[0] == "rig,parameter,true,estimate,std,linear,relative_error" and len(rows) == 1 + len(BASE)
    assert (tmp_path / "identify.png").stat().st_size > 10_000
    assert len(load_runs([tmp_path / "independent"])) == 2


def test_minari_export_without_minari_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "minari", None)  # as if it were not installed
    env = gym.make(rip_gym.ENV_ID, max_episode_steps=10)
    with pytest.raises(ImportError, match=r'the minari extra: pip install -e "\.\[minari\]" in the clone'):
        record_minari(ExcitationPolicy(env), env, "rip-gym/none-v0")
