"""``experiments.sim_to_real`` (issue 18, item 5): the rig's path has a delay, and the env with
the delay fitted to a run replays that run nearer the rig than the env without it."""

import math

import pytest

from experiments import sim_to_real


#: Rig runs tried for one that kept its period. The replay holds each torque for exactly 5 ms,
#: so a run that missed a deadline (a loaded machine's: the rig held a torque longer) is replayed
#: as badly with any delay: its differences measure the load, not the path's delay.
ATTEMPTS = 3


def test_the_fitted_delay_replays_the_rig_nearer_than_no_delay(tmp_path, capsys):
    for _ in range(ATTEMPTS):
        errors = sim_to_real.main(["--out", str(tmp_path)])  # its 0.3 s
        out = capsys.readouterr().out
        assert (tmp_path / "sim_to_real.png").stat().st_size > 0
        assert "its torque first differs from the rig's at step" in out
        missed = int(out.split("deadlines missed ")[1].split()[0])
        if missed == 0:
            break
    else:
        pytest.skip(f"each of {ATTEMPTS} rig runs missed deadlines on this machine's load (the last {missed}): "
                    "the path's delay is not measurable from them")  # fmt: skip
    fitted = float(out.split("the delay fitted to the run ")[1].split(" ms")[0]) * 1e-3
    # the path has a delay (a tick and more, but a fit to 60 samples of 1024-count angles lands
    # anywhere from 0.6 ms up: the test asks only that it is there)
    assert fitted > 0.0
    replayed = [error for label, error in errors.items() if label.startswith("env, action_delay")]
    no_delay, fit = replayed[0], replayed[-1]
    assert fit < no_delay and math.degrees(fit) < 2.0, errors  # 0.26–1.31° in the runs on docs/rigs.md


@pytest.mark.parametrize("delay", [0.0, 0.0025])
def test_a_replay_on_the_env_is_the_run_it_replays(delay):
    run = sim_to_real.in_simulation(sim_to_real.nmpc, 30, delay)
    again = sim_to_real.in_simulation(sim_to_real.replay(run["actions"]), 30, delay)
    assert sim_to_real.rms(again["theta2"], run["theta2"]) == 0.0
