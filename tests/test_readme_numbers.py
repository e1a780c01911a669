"""The numbers the README and the site's pages publish, measured again as they say they were.

Each test finds one of the published sentences (or table rows) by its own words on
whichever page it stands (the README or ``docs/**/*.md``; a sentence the README repeats
in short is pinned there too), reads the numbers in it, runs what the sentence says was
run (same seeds, same env, same command, through the Python API) and requires the
measured numbers to print as the page prints them. Everything is seeded, so the match is
exact at the printed precision; compute times, which vary with the machine, are not pinned.

The long experiments (NMPC's robustness grid, NMPC alone's rows, the merit and the
calibration study: thousands of 5 s episodes) are read from their per-episode records in
``tests/records/``, of which a sample is run again bit for bit on every run and all on the
CI's second leg (``tests/recorded.py``); their aggregates are computed from the records as
the experiments compute them.

A changed number fails its test with the page, the sentence, the printed and the
measured value; a sentence that is no longer on any page fails with its text and the
measured values, so that either the pages or the code are seen to have moved.

The NMPC-alone tests (``test_nmpc_alone_*``) pin both variants: ``nmpc-alone``, as
the paper ran it (the observer near the top), and ``nmpc-alone-washout``.
"""

import dataclasses
import functools
import json
import re

import numpy as np
import pytest
import recorded
from published import PAGES, page_name, read

from experiments import benchmark_estimation, calibrate, nmpc_alone
from experiments.episodes import episode_summary, run_policy
from experiments.ilc_common import plant_env
from experiments.ilc_convergence import ITERATIONS, plant_summary
from experiments.ilc_figure1 import ITERATION, replay
from experiments.nmpc_common import Cell, cell_episodes, cell_stats
from experiments.nmpc_figures import make_jobs
from experiments.nmpc_robustness import HORIZONS, SAMPLING_TIMES, make_cells
from experiments.plants import experiment_env, simulation_env
from ilc import ILCSettings, LearningOptions, learn
from rip_gym.cli.main import main
from rip_gym.envs.make import make_env, make_vector_env
from rip_gym.evaluation.compare import OK, Task, compare, default_policies, load_scenarios, run_task
from rip_gym.evaluation.evaluate import evaluate
from rip_gym.estimation.kalman import quantization_std
from rip_gym.policies.balancer import LQRBalancer
from rip_gym.policies.registry import policy_names, registrations

pytestmark = pytest.mark.pins

#: A number as the pages print it: signed (ASCII or Unicode minus), decimals, an
#: optional per cent sign; or "-", a table's empty cell.
_NUMBER = r"[−-]?\d+(?:\.\d+)?%?|-"
#: A placeholder of a sentence template: ``{name}`` a number, ``{*}`` any text between.
_PLACEHOLDER = re.compile(r"\{(\w+|\*)\}")


# --- reading the pages -----------------------------------------------------------------


def _flat(text):
    """`text` with every run of white space one space, so that line breaks do not matter."""
    return " ".join(text.split())


def _regex(template):
    """The regular expression of a sentence template (see :func:`assert_published`)."""
    parts, end = [], 0
    for m in _PLACEHOLDER.finditer(template):
        parts.append(re.escape(template[end : m.start()]))
        parts.append(".*?" if m[1] == "*" else f"(?P<{m[1]}>{_NUMBER})")
        end = m.end()
    parts.append(re.escape(template[end:]))
    return "".join(parts)


def _as_printed(value, printed):
    """`value` written as `printed` is written: as many decimals, a percentage if that is one.

    None is written "-" (a table's empty cell); a string stands for itself.
    """
    if value is None:
        return "-"
    if isinstance(value, str):
        return value
    number = printed.rstrip("%")
    decimals = len(number.partition(".")[2])
    return f"{value:.{decimals}%}" if printed.endswith("%") else f"{value:.{decimals}f}"


def _flat_pages():
    """{page's name: its text, flat} of the README and every page of the site."""
    return {page_name(page): _flat(read(page)) for page in PAGES}


def assert_published(template, **measured):
    """Assert that a page has the sentence `template` and prints each measured value in it,
    on every page that has it.

    Parameters
    ----------
    template : str
        The page's words, white space free to differ, with ``{name}`` where the
        page prints the number `name` and ``{*}`` for text that is not pinned.
    **measured
        The measured value of each ``{name}``: a number (compared at the page's
        printed precision), None (printed "-") or a string (compared as it is).
    """
    pattern = _regex(_flat(template))
    found = {page: m for page, text in _flat_pages().items() if (m := re.search(pattern, text))}
    if not found:
        pytest.fail(
            f"no page has a sentence like «{_flat(template)}»; measured: "
            + ", ".join(f"{k} = {v}" for k, v in measured.items())
        )
    wrong = []
    for page, match in found.items():
        for key, value in measured.items():
            printed = match[key]
            if printed.replace("−", "-") != _as_printed(value, printed):
                wrong.append(f"{page} «{match[0]}»: {key}: printed {printed}, measured {value} "
                             f"({_as_printed(value, printed)})")  # fmt: skip
    if wrong:
        pytest.fail("\n".join(wrong))


def same(values):
    """The one value all of `values` share, else all of them as text (which then fails to match)."""
    values = list(values)
    return values[0] if all(v == values[0] for v in values) else ", ".join(map(str, values))


# --- measurements shared by several tests -------------------------------------------------


@functools.cache
def nominal(policy):
    """:func:`rip_gym.evaluation.compare.run_task` of `policy` in the shipped nominal scenario, 20 seeds
    (``rip-gym compare``'s defaults)."""
    scenario = load_scenarios()["nominal"]
    result = run_task(Task(policy, "nominal", dict(scenario), tuple(range(20))))
    assert result["status"] == "ok", f"{policy}: {result['reason']}"
    return result


@functools.cache
def figure_run(figure):
    """(:func:`~experiments.episodes.episode_summary`, the episode) of one run of
    ``experiments.nmpc_figures`` (its defaults: seed 0, four NMPC-alone and two NMPC + balancer runs)."""
    job = next(j for j in make_jobs(0, 4, 2) if j.figure == figure)
    plant = simulation_env() if job.plant == "simulation" else experiment_env()
    (result,) = run_policy(job.policy, plant, [job.seed])
    return episode_summary(result), result


@functools.cache
def robustness(policy, estimator="none", model="nominal"):
    """``experiments.nmpc_robustness`` for `policy` (with `estimator` and `model`, its options):
    its cells by (T, ts), 50 seeds of 5 s each.

    The episodes of a cell run as one batch (:func:`~experiments.episodes.run_policy`).
    """
    stats = {}
    for cell in make_cells([policy], HORIZONS, SAMPLING_TIMES, estimator, model):
        rerun = sampled(cell.meta["T"], cell.meta["ts_ms"] / 1e3)
        episodes = recorded.episodes("nmpc_robustness", cell.name, summaries(cell), range(50), rerun)
        stats[cell.meta["T"], cell.meta["ts_ms"]] = {**cell_stats(episodes), "episodes": episodes}
    return stats


def sampled(T, ts):
    """Whether the cell (T, ts) of NMPC's grid runs its sample again (:func:`recorded.spread`)."""
    ts_index = [round(t, 6) for t in SAMPLING_TIMES].index(round(ts, 6))
    return recorded.spread(HORIZONS.index(T), ts_index, len(SAMPLING_TIMES))


def summaries(cell):
    """``run(seeds)`` of :func:`recorded.episodes`: `cell`'s episodes of 5 s (an experiment's cell)."""
    return lambda seeds: cell_episodes(cell, seeds, 5.0)


@pytest.fixture(scope="module")
def walk_through(tmp_path_factory):
    """The walk-through record → identify → evaluate of System identification, run in a folder of its own:
    (the identification report, the evaluation with the identified and with the default model)."""
    folder = tmp_path_factory.mktemp("identification")
    rig = ["--env", "params.m2=0.052", "--env", "params.Fv1=0.018"]
    runs, params, report = folder / "runs", folder / "rig.json", folder / "identify.json"
    record = [
        "record",
        "excite",
        "--seeds",
        "2",
        "--env",
        "max_episode_steps=4000",
        *rig,
        "--out",
        str(runs),
    ]
    assert main(record) == 0
    assert main(["identify", str(runs), "--params-out", str(params), "--json", str(report)]) == 0
    env = {"params": {"m2": 0.052, "Fv1": 0.018}}
    identified = evaluate("nmpc", env, episodes=10, policy_kwargs={"params": str(params)}, progress=False)
    default = evaluate("nmpc", env, episodes=10, progress=False)
    return json.loads(report.read_text(encoding="utf-8")), identified["aggregate"], default["aggregate"]


# --- NMPC + balancer ----------------------------------------------------------------------


def test_nmpc_with_the_balancer_on_the_default_env_50_seeds():
    agg = evaluate("nmpc", episodes=50, progress=False)["aggregate"]
    assert_published(
        "**NMPC + balancer, default env, 50 seeds** (`rip-gym evaluate nmpc --seeds 50`): {held}/50 swung up "
        "and held, mean time to swing up {t_up} s, max |u| {max_u} N·m, ∫u² dt = {effort} N²m²s",
        held=agg["swung_up"],
        t_up=agg["swing_up_time_mean"],
        max_u=agg["max_abs_torque"],
        effort=agg["control_effort_mean"],
    )


def test_simulate_prints_the_published_swing_up(tmp_path, capsys):
    assert main(["simulate", "--no-gif", "--out", str(tmp_path)]) == 0
    summary = re.search(r"swung up and held: yes, from (\d+\.\d+) s", capsys.readouterr().out)
    assert summary, "rip-gym simulate did not swing up and hold"
    assert_published("prints a summary (swung up and held from {t_up} s)", t_up=float(summary[1]))


def test_figures_9_and_10_nmpc_with_the_balancer_on_the_experiment_plant():
    fig9, fig10 = figure_run("fig09")[0], figure_run("fig10")[0]
    assert fig9["held"] and fig10["held"]
    assert_published(
        "Figs. 9–10, NMPC with the observer-based balancer on the experiment plant: up at {t9} and {t10} s "
        "(after {s9} and {s10} half-swings) and held",
        t9=fig9["first_swing_up_time"],
        t10=fig10["first_swing_up_time"],
        s9=fig9["swings"],
        s10=fig10["swings"],
    )


@pytest.mark.parametrize("T", HORIZONS)
def test_robustness_table_row_of_nmpc_with_the_balancer(T):
    cells = robustness("nmpc")
    measured, row = {}, []
    for ts in SAMPLING_TIMES:
        c = cells[T, round(ts * 1e3, 6)]  # keyed as experiments.nmpc_robustness keys its cells
        k = f"{ts * 1e3:.0f}"
        measured |= {
            f"held{k}": round(c["held_rate"] * c["n"]),
            f"swings{k}": c["swings_mean"],
            f"t{k}": c["capture_time_mean"],
        }
        row.append(f"{{held{k}}}/50, {{swings{k}}}, {{t{k}}} s")
    assert_published(
        "captured / mean half-swings before the swing-up / mean time to capture: "
        "| T (s) | ts = 4 ms | ts = 5 ms | ts = 6 ms | {*} "
        f"| {T:.2f} | " + " | ".join(row) + " |",
        **measured,
    )


# --- the comparison, nominal scenario ----------------------------------------------------

CONTROLLERS = ["energy", "ilc", "lqr", "nmpc", "nmpc-robust", "ppo", "sac", "zero"]  # nmpc-alone: below


@pytest.mark.parametrize("policy", CONTROLLERS)
def test_comparison_nominal_success(policy):
    result = nominal(policy)
    assert_published(
        "Success rate (swung up and held to the end): "
        "| policy | nominal | mismatch | degraded-sensing | disturbance | dt-4ms | {*} "
        f"| {policy} | {{success}} |",
        success=result["aggregate"]["swung_up_rate"],
    )


@pytest.mark.parametrize("policy", CONTROLLERS)
def test_comparison_nominal_row(policy):
    assert_nominal_row_published(policy)


def assert_nominal_row_published(policy):
    """`policy`'s row of the nominal scenario: in full on Comparison, in short in the README."""
    agg = nominal(policy)["aggregate"]
    measured = {
        "success": agg["swung_up_rate"],
        "t_up": agg["swing_up_time_mean"],
        "balanced": agg["upright_fraction_mean"],
        "max_u": agg["max_abs_torque"],
        "effort": agg["control_effort_mean"],
    }
    assert_published(
        "The nominal scenario in full {*} "
        f"| {policy} | nominal | {{success}} | {{t_up}} | {{balanced}} | {{runaways}} | {{max_u}} | "
        "{effort} |",
        runaways=agg["runaways"],
        **measured,
    )
    assert_published(
        "| policy | success | t_up s | balanced | max \\|u\\| N·m | ∫u²dt | {*} "
        f"| {policy} | {{success}} | {{t_up}} | {{balanced}} | {{max_u}} | {{effort}} |",
        **measured,
    )


def test_the_comparisons_policy_count_is_what_compare_runs():
    # the package's and its plugins', not those an experiment imported here registers (nmpc_alone's)
    registered = [name for name in policy_names(controllers=True) if name not in registrations()]
    short = {"short": {"max_episode_steps": 400}}  # long enough for ILC to learn
    results = compare(registered, short, [0], workers=1, out=None, progress=False)
    ran = sorted({r["policy"] for r in results if r["status"] == OK})  # as rip-gym compare counts them
    assert sorted(set(registered) - set(ran)) == ["td3"]
    # a comparison that names no policies runs those that run here, and skips none
    assert [name for name in default_policies() if name not in registrations()] == ran
    counts = {"ran": len(ran), "registered": len(registered)}
    assert_published(
        "Last full run: {ran} policies (the {registered} registered controllers but td3: no model shipped) ×",
        **counts,
    )
    assert_published(
        "| the full comparison ({ran} policies: the {registered} registered controllers but td3, which has no "
        "model;",
        **counts,
    )


def test_every_sub_env_seed_the_pages_state_is_s_plus_i_as_the_vector_env_draws():
    pages = _flat_pages().values()
    ends = [(text, m.end()) for text in pages for m in re.finditer("single env reset with seed s", text)]
    assert ends and all(text.startswith(" + i", end) for text, end in ends)
    noisy = {"angle_noise": 0.01, "torque_noise": 0.01}  # every step draws from the generators
    vector = make_vector_env(3, **noisy)
    first = vector.reset(seed=7)[0]
    steps = [vector.step(np.full((3, 1), 0.5))[0] for _ in range(5)]
    for i in range(3):
        single = make_env(**noisy)
        assert np.array_equal(single.reset(seed=7 + i)[0], first[i])
        assert all(np.array_equal(single.step(np.array([0.5]))[0], obs[i]) for obs in steps)


# --- energy swing-up and the balancer ----------------------------------------------------


def test_energy_swing_up_on_the_default_env_20_seeds():
    agg = evaluate("energy", episodes=20, progress=False)["aggregate"]
    assert_published(
        "then the balancer; {held}/20 seeds swung up and held on the default env, mean {t_up} s.",
        held=agg["swung_up"],
        t_up=agg["swing_up_time_mean"],
    )


@pytest.fixture(scope="module")
def balancer():
    return LQRBalancer(make_env())


def test_balancer_gain_and_closed_loop_poles(balancer):
    k = balancer.K[0]
    # One modulus per complex pair, smallest first, as the page lists them.
    moduli = sorted(abs(p) for p in balancer.closed_loop_poles if p.imag >= 0)
    assert_published(
        "K = [{k0}, {k1}, {k2}, {k3}], closed-loop poles |z| = {fast} and {slow} (the slow return of the arm)",
        k0=k[0],
        k1=k[1],
        k2=k[2],
        k3=k[3],
        fast=moduli[0],
        slow=moduli[1],
    )


def test_balancer_observer_noise_and_error_poles(balancer):
    # One modulus per complex pair, largest first, as the page lists them.
    moduli = sorted((abs(p) for p in balancer.observer_poles if p.imag >= 0), reverse=True)
    assert_published(
        "angle noise the 1024-count rounding, {rounding} mrad) gives the velocities; "
        "error poles |z| = {first}, {second}.",
        rounding=quantization_std(1024) * 1e3,
        first=moduli[0],
        second=moduli[1],
    )


# --- ILC ---------------------------------------------------------------------------------


def test_ilc_learns_on_the_default_env_in_two_trials_for_seeds_0_to_4():
    reports = [
        evaluate("ilc", episodes=20, policy_kwargs={"seed": s, "verbose": False}, progress=False)
        for s in range(5)
    ]
    captured_at = [r["policy_info"]["captured_at"] for r in reports]
    assert captured_at == [1] * 5, f"capture after one iteration, seeds 0–4: captured at {captured_at}"
    assert_published(
        "Measured on the default env: {trials} trials (capture after one iteration) for each of seeds 0–4, "
        "and {up}/20 evaluation episodes swung up.",
        trials=same(r["policy_info"]["learning_trials"] for r in reports),
        up=same(r["aggregate"]["swung_up"] for r in reports),
    )


def test_ilc_figure_1_after_the_third_iteration():
    options = LearningOptions(max_trials=ITERATION + 1, stop_on_capture=False)  # as experiments.ilc_figure1
    run = learn(ILCSettings(), options, plant_env("experiment"), 0, progress=False)
    final = replay(run)[ITERATION]
    summary = episode_summary(final.episode)
    assert final.trial.captured and summary["held"], "Figure 1's trial is not captured by the balancer"
    # "after two swings" is not pinned: the experiments' swing count gives 6 half-swings.
    assert_published(
        "with the input after the third learning iteration: swung up at about {t_up} s {*} "
        "and captured by the balancer, |u| ≤ {max_u} N·m, well within the limit as in the paper; "
        "the arm reaches {arm} rad/s.",
        t_up=summary["first_swing_up_time"],
        max_u=final.trial.max_abs_torque,
        arm=float(np.max(np.abs(final.episode.states[:, 2]))),
    )


@functools.cache
def ilc_convergence():
    """``experiments.ilc_convergence``'s row of the experiment plant, 20 seeds."""
    options = LearningOptions(max_trials=ITERATIONS, stop_on_capture=False)  # as experiments.ilc_convergence
    runs = [
        learn(ILCSettings(), options, plant_env("experiment"), seed, progress=False) for seed in range(20)
    ]
    return plant_summary("experiment", runs)


def test_ilc_convergence_on_the_experiment_plant_20_seeds():
    row = ilc_convergence()
    captures = {f"c{k}": round(row[f"captured_within_{k}"] * 20) for k in range(4)}
    errors = {f"e{k}": row[f"error_median_{k}"] for k in range(ITERATIONS)}
    errors |= {f"p{k}": row[f"error_p90_{k}"] for k in range(ITERATIONS)}
    assert_published(
        "Convergence on the plant (`experiments.ilc_convergence`, 20 seeds each): {*} "
        "| experiment | {c0}/20 | {c1}/20 | {c2}/20 | {c3}/20 | {first} | "
        + " | ".join(f"{{e{k}}} ({{p{k}}})" for k in range(ITERATIONS))
        + " |",
        **captures,
        first=row["first_capture_mean"],
        **errors,
    )
    assert_published(
        "Measured (20 seeds each): capture within 3 learning iterations on the experiment plant {c3}/20",
        c3=captures["c3"],
    )


# --- system identification ---------------------------------------------------------------


def test_identification_walk_through(walk_through):
    report, identified, default = walk_through
    assert_published(
        "here θ1 {theta1} %, θ2 {theta2} %. With `rig.json` the third command swings up and holds "
        '{held}/10 (mean time to swing up {*} over CPUs, against {t_default} s with the `"default"` model)',
        theta1=report["fit"]["theta1"],
        theta2=report["fit"]["theta2"],
        held=identified["swung_up"],
        t_default=default["swing_up_time_mean"],
    )


def test_identification_mean_swing_up_time_with_the_identified_model(walk_through):
    # Not CPU-independent (the fit's LAPACK kernels, then a chaotic swing-up): the page
    # gives the range measured over kernels, and the mean must lie in it, widened by 0.1 s.
    _, identified, _ = walk_through
    sentence = r"mean time to swing up (\d\.\d\d)–(\d\.\d\d) s over CPUs"
    found = [
        (float(lo), float(hi)) for text in _flat_pages().values() for lo, hi in re.findall(sentence, text)
    ]
    assert found, "no page has the range of the identified model's mean time to swing up"
    assert all(lo - 0.1 <= identified["swing_up_time_mean"] <= hi + 0.1 for lo, hi in found)


# --- NMPC alone: as the paper ran it (``nmpc-alone``) and fed washout only (``nmpc-alone-washout``)


def test_nmpc_alone_figure_2_on_the_analytical_model():
    fig2 = figure_run("fig02")[0]
    assert fig2["held"], "Figure 2's NMPC alone on the model is not held"
    assert fig2["swings"] == 1, f"Figure 2: {fig2['swings']} half-swings, the page says one swing"
    assert_published(
        "on the analytical model (no Coulomb friction, ideal sensing): up at {t_up} s after one swing, held.",
        t_up=fig2["first_swing_up_time"],
    )


def test_nmpc_alone_figures_3_to_6_on_the_experiment_plant():
    s = [figure_run(f"fig{k:02d}")[0] for k in (3, 4, 5, 6)]
    assert not any(x["held"] for x in s), "an NMPC-alone run of Figures 3–6 is held at the end"
    falls = [x["falls"] for x in s]
    measured = {f"up{i}": x["first_swing_up_time"] for i, x in enumerate(s)}
    measured |= {f"fall{i}": x["first_fall_time"] for i, x in enumerate(s)}
    measured |= {f"again{i}": x["recovery_time"] for i, x in enumerate(s)}
    assert_published(
        "on the experiment plant, four seeds: swung up at {up0}, {up1}, {up2} and {up3} s, then **falls** "
        "(first at {fall0}, {fall1}, {fall2}, {fall3} s) and is **swung up again** "
        "({again0}, {again1}, {again2}, {again3} s later), {fewest}–{most} times in 5 s,",
        **measured,
        fewest=min(falls),
        most=max(falls),
    )


def test_nmpc_alone_robustness_swung_up_but_rarely_held():
    cells = {name: robustness(name) for name in ("nmpc-alone", "nmpc-alone-washout")}
    ups = [round(c["swung_up_rate"] * c["n"]) for cell in cells.values() for c in cell.values()]
    held = [round(c["held_rate"] * c["n"]) for c in cells["nmpc-alone"].values()]
    held_at = [f"{T:.2f}/{ts:g}" for (T, ts), c in cells["nmpc-alone"].items() if c["held_rate"] == max(held) / 50]
    assert held_at == ["0.30/6"], f"nmpc-alone holds most at T/ts {held_at}, the page says 0.30/6"
    assert_published(
        "NMPC alone: swung up in {fewest}–{most} of 50 in every cell, held in {low}–{high} of 50 (`nmpc-alone`; "
        "{high2}/50 at T = 0.30 s, ts = 6 ms) and {washout} of 50 (`nmpc-alone-washout`).",
        fewest=min(ups),
        most=max(ups),
        low=min(held),
        high=max(held),
        high2=max(held),
        washout=same(round(c["held_rate"] * c["n"]) for c in cells["nmpc-alone-washout"].values()),
    )


@pytest.mark.parametrize("policy", ["nmpc-alone", "nmpc-alone-washout"])
def test_nmpc_alone_comparison_nominal(policy):
    agg = nominal(policy)["aggregate"]
    assert_published(
        "Success rate (swung up and held to the end): {*} | " + policy + " | {success} |",
        success=agg["swung_up_rate"],
    )
    assert_nominal_row_published(policy)


def test_nmpc_alone_nominal_falls_and_runaways():
    runs = {name: run_policy(name, {"dt": 0.005}, range(20)) for name in ("nmpc-alone", "nmpc-alone-washout")}
    stats = [calibrate.alone_stats([episode_summary(e) for e in r]) for r in runs.values()]
    assert all(x["swung_up"] == 1.0 for x in stats)
    assert_published(
        "swing up in every nominal episode, pass over the top and fall again {balanced} s after (mean before the "
        "first fall), over and over; two of nmpc-alone's 20 nominal episodes spin",
        balanced=same(round(x["balanced"], 2) for x in stats),
    )
    assert [sum(r.runaway for r in episodes) for episodes in runs.values()] == [2, 0]


# --- the calibration study's chosen row


# --- NMPC alone that balances (issue 19): experiments.nmpc_alone's rows


@functools.cache
def nmpc_alone_row(start):
    """The row of ``experiments.nmpc_alone`` (its defaults: 50 seeds of 5 s) whose label starts with `start`:
    :func:`~experiments.nmpc_common.cell_stats` and :func:`~experiments.nmpc_alone.row_stats`."""
    (cell,) = [c for c in nmpc_alone.make_cells() if c.meta["row"].startswith(start)]
    episodes = recorded.episodes("nmpc_alone", cell.meta["row"], summaries(cell), range(50))
    stats = {**cell.meta, **cell_stats(episodes), "episodes": episodes}
    return {**stats, **nmpc_alone.row_stats(stats)}


def test_nmpc_alone_that_balances_the_studys_rows():
    def held(row):
        return {"held": round(row["held_rate"] * row["n"]), "n": row["n"]}

    paper = nmpc_alone_row("washout, the observer near the top")
    assert_published(
        "| the paper's (`nmpc-alone`: washout, the observer near the top) | {held}/{n} | {up} s | {speed} rad/s | — |",
        **held(paper), up=paper["up_before_fall_mean"], speed=paper["top_speed_mean"],
    )  # fmt: skip
    washout = nmpc_alone_row("washout as an estimator")
    assert_published(
        "| washout as an estimator, its error measured | {held}/{n} | {up} s | {speed} rad/s | {swing} / {capture} rad/s |",
        **held(washout), up=washout["up_before_fall_mean"], speed=washout["top_speed_mean"],
        swing=washout["velocity_error_swing"], capture=washout["velocity_error_capture"],
    )  # fmt: skip
    robust = nmpc_alone_row("nmpc-robust: ekf + d compensated")
    assert_published(
        "| **`nmpc-robust`**: EKF + the disturbance compensated, T shortened | **{held}/{n}** | {up} s | {speed} rad/s | "
        "{swing} / {capture} rad/s |",
        **held(robust), up=robust["up_before_fall_mean"], speed=robust["top_speed_mean"],
        swing=robust["velocity_error_swing"], capture=robust["velocity_error_capture"],
    )  # fmt: skip
    assert robust["velocity_error_capture"] <= washout["velocity_error_capture"] / 3  # issue 19's goal
    fixed = {b: nmpc_alone_row(f"ideal sensing, model known, + {b:g} rad/s near the top, T fixed") for b in (0.3, 0.5)}
    shortened = nmpc_alone_row("ideal sensing, model known, + 1 rad/s near the top, T shortened")
    assert_published(
        "a bias injected into θ̇2 near the top is held at up to {fixed} rad/s with T fixed, and at up to {short} rad/s "
        "with T shortened. The washout errs by {washout} rad/s there, and the EKF by {ekf} rad/s",
        fixed=0.3 if fixed[0.3]["held_rate"] == 1 and fixed[0.5]["held_rate"] == 0 else "no", washout=washout["velocity_error_capture"],
        short=1 if shortened["held_rate"] == 1 else "no", ekf=robust["velocity_error_capture"],
    )  # fmt: skip


@pytest.mark.parametrize(
    "start, label",
    [
        ("nmpc-robust, Coulomb in the NMPC's model", "`nmpc-robust` with the Coulomb friction in the NMPC's model"),
        ("nmpc-robust with the ukf", "`nmpc-robust` with the UKF for the EKF"),
        ("nmpc-robust with the mhe", "`nmpc-robust` with the moving horizon for the EKF"),
    ],
)
def test_nmpc_alone_that_balances_nmpc_robusts_variants(start, label):
    row = nmpc_alone_row(start)
    assert_published(
        "| " + label + " | {held}/{n} | {up} s | {speed} rad/s | {swing} / {capture} rad/s |",
        held=round(row["held_rate"] * row["n"]), n=row["n"], up=row["up_before_fall_mean"],
        speed=row["top_speed_mean"], swing=row["velocity_error_swing"], capture=row["velocity_error_capture"],
    )  # fmt: skip


def test_nmpc_and_balancer_with_the_ekf_over_the_grid_and_with_the_model_known():
    def captured(cells):
        return [round(c["held_rate"] * c["n"]) for c in cells.values()]

    nominal, known = captured(robustness("nmpc", "robust")), captured(robustness("nmpc", "robust", "known"))
    short = {f"{T:.2f}/{ts:g}": n for ((T, ts), n) in zip(robustness("nmpc", "robust"), nominal) if n < 49}
    assert list(short) == ["0.40/6", "0.45/4", "0.45/6"], f"the cells below 49/50 are {short}"
    assert_published(
        "short of the goal of 49 in three cells: T = 0.40 s at ts = 6 ms ({a}), 0.45 s at 4 ms ({b}) and "
        "0.45 s at 6 ms ({c}).",
        a=short["0.40/6"], b=short["0.45/4"], c=short["0.45/6"],
    )  # fmt: skip
    assert_published(
        "(`python -m experiments.nmpc_robustness --policies nmpc --estimator robust`) captures {low}–{high} of 50 per cell",
        low=min(nominal), high=max(nominal),
    )  # fmt: skip
    assert_published(
        "plant's parameters (`--model known`), the EKF's grid captures {low}–{high} in every cell.",
        low=min(known), high=max(known),
    )  # fmt: skip


def test_the_estimators_errors_on_recorded_runs_of_nmpc_and_balancer():
    run = benchmark_estimation.record(20, 1000)  # the benchmark's recording: 20 episodes of 5 s
    rows = {"washout": "washout", "EKF + d (nmpc-robust's)": "ekf + d (nmpc-robust's)", "UKF + d": "ukf + d",
            "moving horizon + d": "mhe + d",
            "moving horizon + d, the EKF's noise in the window": "mhe + d, the EKF's noise in the window"}  # fmt: skip
    errors = {}
    for label, key in [*rows.items(), ("moving horizon", "mhe")]:
        errors[label] = benchmark_estimation.estimator_errors(*benchmark_estimation.ESTIMATORS[key], run)
    for label in rows:
        swing, capture = errors[label]
        assert_published("| " + label + " | {swing} / {capture} rad/s | {*} | {*} |", swing=swing, capture=capture)
    assert_published(
        "Without the disturbance state it errs by {swing} / {capture} rad/s, twice the EKF's",
        swing=errors["moving horizon"][0], capture=errors["moving horizon"][1],
    )  # fmt: skip
    (ekf_swing, ekf_capture), (mhe_swing, mhe_capture) = errors["EKF + d (nmpc-robust's)"], errors["moving horizon + d"]
    assert_published(
        "The moving horizon cuts the capture region's error by {cut} % ({ekf} to {mhe} rad/s), and raises the "
        "swing-up's by {raise_} %",
        cut=100 * (1 - mhe_capture / ekf_capture), ekf=ekf_capture, mhe=mhe_capture,
        raise_=100 * (mhe_swing / ekf_swing - 1),
    )  # fmt: skip
    washout = errors["washout"][1]
    assert_published(
        "there the EKF's capture-region error is {ekf} of the washout's (in NMPC alone's loop above, {*}) and the "
        "moving horizon's {mhe}.",
        ekf=ekf_capture / washout, mhe=mhe_capture / washout,
    )  # fmt: skip


#: The calibration study's seeds (``experiments.calibrate``'s default): NMPC alone's 50, the
#: first 20 for the others.
CALIBRATION_SEEDS = range(1000, 1050)


@functools.cache
def chosen_row():
    """The calibration study's chosen setting (the defaults: ω_c 200 rad/s) and its scores."""
    chosen = dataclasses.replace(calibrate.TODAY, washout_cutoff=200.0)

    def run(policy, env_kwargs, seeds, policy_kwargs):
        key = json.dumps({"policy": policy, "env": env_kwargs, "policy_kwargs": policy_kwargs}, sort_keys=True)
        rerun = policy != "nmpc" or sampled(policy_kwargs["swing_up"]["horizon"], env_kwargs["dt"])
        return recorded.episodes(
            "calibration", key, lambda s: calibrate.run_rows(policy, env_kwargs, s, policy_kwargs), seeds, rerun
        )

    return chosen, calibrate.score(chosen, CALIBRATION_SEEDS, run)


def test_the_calibration_studys_chosen_row():
    chosen, r = chosen_row()
    assert calibrate.claims_met(r) == "ad"
    assert_published(
        "| Fv1 | ω_c | {*} | (f) Laguerre vs Fourier | |---|{*}|---| | {fv} | {wc} | 1 | 0.008 | 1 | washout | ad | "
        "{a} | {b} | {balanced} | {recovery} | {washout} | {peak} | {travel} | {d} | {swings} |",
        fv=chosen.Fv1, wc=chosen.washout_cutoff, a=r["a_min_capture"], b=r["b_held"], balanced=r["b_balanced"],
        recovery=r["b_recovery"], washout=r["b_washout_held"], peak=r["c_arm_peak"], travel=r["c_travel"],
        d=r["d_held"], swings=r["d_swings"],
    )  # fmt: skip


# --- NMPC's step-size merit


def test_the_weighted_merit_captures_no_more():
    def held(merit, T, ts):
        cell = Cell(f"nmpc_{merit}_T{T:.3f}_ts{ts * 1e3:.1f}ms", "nmpc", experiment_env(dt=ts),
                    {"swing_up": {"horizon": T, "merit": merit}}, {})  # fmt: skip
        rows = recorded.episodes("nmpc_merit", cell.name, summaries(cell), range(20), sampled(T, ts))
        return sum(e["held"] for e in rows)

    captured = {
        merit: sum(held(merit, T, ts) for T in HORIZONS for ts in SAMPLING_TIMES) for merit in ("plain", "weighted")
    }
    assert_published(
        "seeds 0–19, captured {plain}/240 with the plain merit and {weighted}/240 weighted;", **captured
    )


# --- the robustness leaderboard ---------------------------------------------------------

#: Cells of the published leaderboard run again here: the full suite takes minutes, one
#: criterion of a controller seconds (21 levels × 3 seeds, as published); nmpc's with its row
#: told the actuator beside it.
LEADERBOARD_CELLS = {"energy": ("time-delay",), "nmpc": ("torque-response",), "nmpc-robust": ("time-delay",)}
LEADERBOARD_TOLD = {"nmpc"}


def _leaderboard():
    """The published leaderboard as {policy: {criterion: printed score}}."""
    pages = [read(page).splitlines() for page in PAGES]
    (lines,) = [lines for lines in pages if any(line.startswith("| policy | overall |") for line in lines)]
    start = next(i for i, line in enumerate(lines) if line.startswith("| policy | overall |"))
    header = [c.strip().rstrip(" †") for c in lines[start].strip("|").split("|")]
    rows = {}
    for line in lines[start + 2 :]:
        if not line.startswith("|"):
            break
        cells = [c.strip() for c in line.strip("|").split("|")]
        rows[cells[0]] = dict(zip(header[1:], cells[1:]))
    return rows


@pytest.mark.parametrize("policy", sorted(LEADERBOARD_CELLS))
def test_robustness_leaderboard_cells(policy):
    from rip_gym.evaluation.robustness import robustness

    published = _leaderboard()
    criteria = LEADERBOARD_CELLS[policy]
    board = robustness([policy], criteria, workers=1, out=None, progress=False, told=policy in LEADERBOARD_TOLD)
    measured = {row["policy"]: {c: f"{row[c]:.3f}" for c in criteria} for row in board["rows"]}
    assert len(measured) == 1 + (policy in LEADERBOARD_TOLD)
    assert measured == {label: {c: published[label][c] for c in criteria} for label in measured}


# --- the README's table of the paper's claims: the measurements of their long forms --------


def test_the_readmes_claims_table():
    captured = [round(c["held_rate"] * c["n"]) for c in robustness("nmpc").values()]
    _, r = chosen_row()
    others = len(CALIBRATION_SEEDS[:20])
    assert_published(
        "| (a) NMPC + balancer: consistent swing-up and capture for T 0.30–0.45 s, ts 4–6 ms | consistent | "
        "{fewest}–{most} of 50 per cell |",
        fewest=min(captured),
        most=max(captured),
    )
    paper = nmpc_alone_row("washout, the observer near the top")
    robust = nmpc_alone_row("nmpc-robust: ekf + d compensated")
    assert_published(
        "| (b) NMPC alone on the rig: 2 of 4 runs held | held 2/4 | "
        "`nmpc-alone` held {held}/{seeds}: it passes over the top at {speed} rad/s and falls {up} s after; "
        "`nmpc-robust` held {robust}/{robust_seeds} |",
        held=round(paper["held_rate"] * paper["n"]), seeds=paper["n"], speed=paper["top_speed_mean"],
        up=paper["up_before_fall_mean"], robust=round(robust["held_rate"] * robust["n"]), robust_seeds=robust["n"],
    )  # fmt: skip
    assert_published(
        "| (c) arm speed 10–15 rad/s in the swing-up | 10–15 rad/s | median peak {peak} rad/s |",
        peak=r["c_arm_peak"],
    )
    assert_published(
        "| (d) Fig. 2, NMPC on the analytical model | swung up and balanced | "
        "held {held}/{seeds}; seed 0 up at {t_up} s |",
        held=round(r["d_held"] * others),
        seeds=others,
        t_up=figure_run("fig02")[0]["first_swing_up_time"],
    )
    assert_published(
        "| (e) ILC, N = 10, a = 0.9: captured after 3 learning iterations | yes | "
        "not with `preset=paper`; the default (N = 30) {captured}/20 |",
        captured=round(ilc_convergence()["captured_within_3"] * 20),
    )
