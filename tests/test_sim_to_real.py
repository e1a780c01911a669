"""``experiments.sim_to_real`` (issue 29): a cell it finished is kept for the runs and seconds it
had, and only for those, so that a stopped run goes on where it was; its figure draws every cell."""

import argparse
import json

from experiments import sim_to_real
from rip_gym.envs.make import parse_env_overrides
from rip_gym.policies.trained import MODELS_DIR


def test_a_finished_cell_is_kept_for_its_runs_and_seconds_only(tmp_path):
    (tmp_path / "held.json").write_text(json.dumps({"runs": 20, "seconds": 10.0, "held": {"nominal": 19}}))
    same = sim_to_real.Cells(tmp_path, argparse.Namespace(runs=20, seconds=10.0))
    assert same.held == {"nominal": 19}
    for runs, seconds in ((10, 10.0), (20, 5.0)):
        assert sim_to_real.Cells(tmp_path, argparse.Namespace(runs=runs, seconds=seconds)).held == {}


def test_the_figure_has_every_profile_and_column(tmp_path):
    held = dict.fromkeys(sim_to_real.COLUMNS, 20) | {"SAC fine-tuned": None}
    results = {name: {"held": held} for name in ("usb-serial", "cable")}
    path = sim_to_real.plot(results, 20, tmp_path / "sim_to_real.png")
    assert path.stat().st_size > 10_000


def test_sacs_training_env_is_sac_robusts_less_its_randomize():
    """What `rip-gym train --env` makes of the items is the shipped sac-robust's env, the
    identification's ranges in place of its own."""
    robust = json.loads((MODELS_DIR / "sac-robust.json").read_text())["env"]
    env = parse_env_overrides(sim_to_real.robust_env())
    assert env == {k: v for k, v in robust.items() if k != "randomize"}
    assert env["history"] == {"commands": 10, "observations": 3} and env["pushes"]["peak"] == [0, 0.1]
