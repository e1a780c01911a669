"""``rip-gym train --seeds``: one run per seed, locally or on Ray, the same runs; resumable."""

import pytest

from rip_gym.cli.main import main
from rip_gym.training.curves import read_learning_curve, seed_spread
from rip_gym.training.sweep import parse_seeds

TINY = ["--steps", "300", "--hp", "learning_starts=100", "--hp", "batch_size=32", "--hp", "buffer_size=2000",
        "--hp", "policy_kwargs.net_arch=[16, 16]", "--eval-every", "100", "--eval-episodes", "1",
        "--final-episodes", "1", "--checkpoint-every", "100", "--env", "max_episode_steps=100", "--no-progress"]  # fmt: skip
TIMING = ("wall_time_s",)


def curve(path):
    return [{k: v for k, v in row.items() if k not in TIMING} for row in read_learning_curve(path)]


@pytest.fixture(scope="module")
def sweeps(tmp_path_factory):
    root = tmp_path_factory.mktemp("sweep")
    # Ray on one CPU: one worker process (torch's start, 5 s of CPU) trains both seeds in turn,
    # as a cluster's reused worker does; the local pool has a process a seed
    for backend, workers in (("local", "2"), ("ray", "1")):
        argv = ["train", "sac", "--seeds", "0-1", "--out", str(root / backend), "--backend", backend,
                "--workers", workers, *TINY]  # fmt: skip
        assert main(argv) == 0
    return root


def test_each_seed_has_its_run_and_the_aggregate_its_spread(sweeps):
    out = sweeps / "local"
    for seed in (0, 1):
        assert (out / f"seed_{seed}" / "model.zip").exists()
        assert [r["steps"] for r in read_learning_curve(out / f"seed_{seed}" / "learning_curve.csv")] == [0, 100, 200, 300]
    assert (out / "learning_curves.png").stat().st_size > 10_000
    rows = (out / "learning_curves.csv").read_text().splitlines()
    assert rows[0].startswith("steps,success_rate_mean,success_rate_min,success_rate_max") and len(rows) == 5
    curves = [read_learning_curve(out / f"seed_{s}" / "learning_curve.csv") for s in (0, 1)]
    spread = seed_spread(curves, "return_mean")
    assert spread["min"][-1] == min(c[-1]["return_mean"] for c in curves)
    assert spread["mean"][-1] == pytest.approx(sum(c[-1]["return_mean"] for c in curves) / 2)


def test_ray_trains_the_same_runs_as_the_local_pool(sweeps):
    for seed in (0, 1):
        name = f"seed_{seed}/learning_curve.csv"
        assert curve(sweeps / "local" / name) == curve(sweeps / "ray" / name)
    assert curve(sweeps / "local" / "seed_0/learning_curve.csv") != curve(sweeps / "local" / "seed_1/learning_curve.csv")


def test_a_finished_seed_is_not_trained_again_and_a_new_one_is(sweeps, capsys):
    out = sweeps / "local"
    model = out / "seed_0" / "model.zip"
    before = model.stat().st_mtime_ns
    assert main(["train", "sac", "--seeds", "0,2", "--out", str(out), "--workers", "1", *TINY]) == 0
    assert model.stat().st_mtime_ns == before and (out / "seed_2" / "model.zip").exists()
    assert "seed 0: 300 steps" in capsys.readouterr().out


@pytest.mark.parametrize("text, seeds", [("0-3", [0, 1, 2, 3]), ("0,5", [0, 5]), ("0-1,7", [0, 1, 7]), ("4", [4])])
def test_seed_specs(text, seeds):
    assert parse_seeds(text) == seeds


@pytest.mark.parametrize("text", ["", "a-b", "-1", "3-1", "0,0", "1-2-3"])
def test_bad_seed_specs(text):
    with pytest.raises(ValueError, match="seeds"):
        parse_seeds(text)
