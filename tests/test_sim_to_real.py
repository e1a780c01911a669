"""``experiments.sim_to_real`` (issue 18, item 5): the rig's path has a delay, and the env with
the delay fitted to a run replays that run nearer the rig than the env without it."""

import math

import pytest

from experiments import sim_to_real


#: Rig runs that kept their period, and the most runs tried for them. The replay holds each torque
#: for exactly 5 ms, so a run that missed a deadline (a loaded machine's: the rig held a torque
#: longer) is replayed as badly with any delay: its differences measure the load, not the path's
#: delay. A fit to one run's 60 samples of 1024-count angles landed at 0 in 1 of 13 quiet
#: runs (1.2-3.0 ms in the others): the median of three is the path's.
CLEAN, ATTEMPTS = 3, 6


def test_the_fitted_delay_replays_the_rig_nearer_than_no_delay(tmp_path, capsys):
    clean, missed = [], 0
    for _ in range(ATTEMPTS):
        errors = sim_to_real.main(["--out", str(tmp_path)])  # its 0.3 s
        out = capsys.readouterr().out
        assert (tmp_path / "sim_to_real.png").stat().st_size > 0
        assert "its torque first differs from the rig's at step" in out
        missed = int(out.split("deadlines missed ")[1].split()[0])
        if missed == 0:
            fitted = float(out.split("the delay fitted to the run ")[1].split(" ms")[0]) * 1e-3
            replayed = [error for label, error in errors.items() if label.startswith("env, action_delay")]
            clean.append((fitted, replayed[0], replayed[-1]))  # the delay, no delay's error, the fit's
            if len(clean) == CLEAN:
                break
    if not clean:
        pytest.skip(f"each of {ATTEMPTS} rig runs missed deadlines on this machine's load (the last {missed}): "
                    "the path's delay is not measurable from them")  # fmt: skip
    fitted, no_delay, fit = (sorted(column)[len(clean) // 2] for column in zip(*clean))
    # the path has a delay (a tick and more: the test asks only that it is there)
    assert fitted > 0.0, clean
    assert fit < no_delay and math.degrees(fit) < 2.0, clean  # 0.26-1.31° in the runs on docs/rigs.md


@pytest.mark.parametrize("delay", [0.0, 0.0025])
def test_a_replay_on_the_env_is_the_run_it_replays(delay):
    run = sim_to_real.in_simulation(sim_to_real.nmpc, 30, delay)
    again = sim_to_real.in_simulation(sim_to_real.replay(run["actions"]), 30, delay)
    assert sim_to_real.rms(again["theta2"], run["theta2"]) == 0.0
