"""The Ray backend: the same results as the local pool, on a local Ray instance of 2 CPUs."""

import json
import math
import os

import pytest

from rip_gym.cli.main import main
from rip_gym.evaluation import compare as cmp
from rip_gym.jobs import LOCAL_RAY_CONFIG, run_jobs

COMPUTE = ("compute_median_us", "compute_p99_us", "compute_p99_over_dt")
SCENARIOS = {"nominal": {"max_episode_steps": 120}, "coarse": {"max_episode_steps": 120, "encoder_counts": 256}}


def without_compute(results):
    out = []
    for r in results:
        r = {k: v for k, v in r.items() if k != "aggregate"}
        r["episodes"] = [{k: v for k, v in e.items() if k not in COMPUTE} for e in r.get("episodes", [])]
        out.append(r)
    return out


@pytest.fixture(scope="module")
def ray_instance():
    """One local Ray instance of 2 CPUs for the tests that take it: a run finds it started, uses it
    and leaves it up (a start and a shutdown are 5 to 10 s each), as on a cluster it joins."""
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, _system_config=LOCAL_RAY_CONFIG)
    yield
    ray.shutdown()


def test_a_run_starts_ray_at_the_callers_priority_and_shuts_it_down():
    ray = pytest.importorskip("ray")  # first in the module: no instance is up yet
    # at the caller's priority, as the pool's workers are: not starved by a loaded machine
    assert dict(run_jobs(os.nice, [(0,)], workers=1, backend="ray")) == {0: os.nice(0)}
    assert not ray.is_initialized()


def test_jobs_on_ray_are_the_jobs_of_the_pool(ray_instance):  # on the module's instance: a start is 5-10 s
    # a job workers can import by name (Ray's workers do not see the tests folder)
    local = dict(run_jobs(math.factorial, [(k,) for k in range(6)], workers=2))
    on_ray = dict(run_jobs(math.factorial, [(k,) for k in range(6)], workers=2, backend="ray"))
    assert local == on_ray == {k: math.factorial(k) for k in range(6)}


def test_compare_on_ray_gives_the_local_results_and_the_same_cache(tmp_path, capsys, ray_instance):
    policies, seeds = ["energy", "zero", "lqr"], [0, 1]
    local = cmp.compare(policies, SCENARIOS, seeds, workers=2, out=tmp_path / "local", progress=False)
    on_ray = cmp.compare(policies, SCENARIOS, seeds, workers=2, out=tmp_path / "ray", progress=False, backend="ray")
    assert without_compute(local) == without_compute(on_ray)
    names = sorted(p.name for p in (tmp_path / "local" / "cache").iterdir())
    assert names == sorted(p.name for p in (tmp_path / "ray" / "cache").iterdir()) and len(names) == 6


def test_rip_gym_compare_backend_ray(tmp_path, capsys, ray_instance):
    (tmp_path / "s.toml").write_text('[nominal]\nmax_episode_steps = 100\n')
    argv = ["compare", "--policies", "zero,energy", "--seeds", "2", "--scenarios", str(tmp_path / "s.toml"),
            "--out", str(tmp_path / "out"), "--no-progress", "--backend", "ray", "--workers", "2"]  # fmt: skip
    assert main(argv) == 0
    results = json.loads((tmp_path / "out" / "results.json").read_text())["results"]
    assert {(r["policy"], r["status"]) for r in results} == {("zero", "ok"), ("energy", "ok")}
    assert "| energy | nominal |" in capsys.readouterr().out


def test_an_address_without_ray_is_refused():
    with pytest.raises(ValueError, match="backend='ray' only"):
        list(run_jobs(math.factorial, [(1,)], address="auto"))
    with pytest.raises(ValueError, match="unknown backend 'dask'; allowed"):
        list(run_jobs(math.factorial, [(1,)], backend="dask"))
