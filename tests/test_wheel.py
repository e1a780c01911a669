"""A wheel built from the clone works outside it: the SB3 models inside, ``experiments`` not.

The wheel is built offline (``pip wheel --no-build-isolation``) from a copy of the clone,
so that a stale ``build/`` cannot add files and the clone gets none. It is installed with
``pip install --target`` and run from another folder with ``python -S``: the installed
copy and the dependencies' site-packages are the whole path, so neither the clone nor
an editable install of it (a ``.pth`` file, which ``-S`` does not read) can stand in.
"""

import json
import os
import pathlib
import shutil
import site
import subprocess
import sys
import sysconfig
import zipfile

import pytest

from rip_gym.policies import trained

pytest.importorskip("setuptools")  # the build backend, used offline (no build isolation)
pytest.importorskip("stable_baselines3")

ROOT = pathlib.Path(__file__).resolve().parents[1]
NOT_SOURCES = shutil.ignore_patterns(
    ".git", "build", "dist", "results", ".venv*", "__pycache__", "*.egg-info", ".pytest_cache"
)
PIP = [sys.executable, "-m", "pip", "-q"]


def pip(*args: object) -> None:
    """Run pip with `args` in this interpreter; fail the test with its stderr if it fails."""
    done = subprocess.run([*PIP, *map(str, args)], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> pathlib.Path:
    tmp = tmp_path_factory.mktemp("wheel")
    shutil.copytree(ROOT, tmp / "src", ignore=NOT_SOURCES)
    pip("wheel", "--no-deps", "--no-build-isolation", "-w", tmp / "dist", tmp / "src")
    (found,) = (tmp / "dist").glob("rip_gym-*.whl")
    return found


@pytest.fixture(scope="module")
def installed(wheel, tmp_path_factory) -> pathlib.Path:
    target = tmp_path_factory.mktemp("installed")
    pip("install", "--no-deps", "--target", target, wheel)
    return target


def run_outside(
    target: pathlib.Path, cwd: pathlib.Path, *args: str, **env: str
) -> subprocess.CompletedProcess[str]:
    """``python -S ARGS`` in `cwd`, its path the installed `target` and then the dependencies."""
    paths = sysconfig.get_paths()
    dependencies = sorted({paths["purelib"], paths["platlib"], *site.getsitepackages()})
    environ = {**os.environ, "PYTHONPATH": os.pathsep.join([str(target), *dependencies]), **env}
    command = [sys.executable, "-S", *args]
    return subprocess.run(command, cwd=cwd, env=environ, capture_output=True, text=True, timeout=300)


def test_the_wheel_holds_the_models_and_the_scenarios_but_not_the_scripts(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    models = {f"rip_gym/policies/models/{path.name}" for path in trained.MODELS_DIR.iterdir()}
    assert {"rip_gym/policies/models/sac.zip", "rip_gym/policies/models/ppo.zip"} <= models
    assert models <= names  # the learning curves and the models' README too
    assert "rip_gym/evaluation/scenarios.toml" in names
    assert {f"rip_gym/training/hyperparams/{algo}.yml" for algo in trained.ALGORITHMS} <= names
    assert {name.split("/")[0] for name in names if ".dist-info/" not in name} == {"rip_gym", "nmpc", "ilc"}


def test_the_installed_copy_finds_its_models_and_no_clone(installed, tmp_path):
    code = (
        "import importlib.util, json, rip_gym, nmpc\n"
        "from rip_gym.policies import registry, trained\n"
        "from rip_gym.training import hyperparameters as hp  # reads the hyperparameter files\n"
        "files = [p for a in ('sac', 'ppo') for p in trained.shipped_model(a).data_files if p.is_file()]\n"
        "print(json.dumps({'modules': [rip_gym.__file__, nmpc.__file__], 'models': list(map(str, files)),\n"
        "    'hp_files': [str(hp.hyperparameter_file(a)) for a in trained.ALGORITHMS],\n"
        "    'experiments': importlib.util.find_spec('experiments') is not None,\n"
        "    'policies': registry.policy_names()}))\n"
    )
    out = run_outside(installed, tmp_path, "-c", code)
    assert out.returncode == 0, out.stderr
    seen = json.loads(out.stdout)
    assert all(pathlib.Path(f).is_relative_to(installed) for f in seen["modules"] + seen["models"]), seen
    hp_files = list(map(pathlib.Path, seen["hp_files"]))  # rip-gym train's defaults
    assert len(hp_files) == 3 and all(f.is_relative_to(installed) and f.is_file() for f in hp_files)
    assert len(seen["models"]) == 2  # what compare's cache key hashes: the installed model files
    assert not seen["experiments"]
    assert {"sac", "ppo", "nmpc", "ilc"} <= set(seen["policies"])  # the entry points of the wheel


def test_the_installed_rip_gym_compares_the_shipped_models_from_another_folder(installed, tmp_path):
    (tmp_path / "short.toml").write_text("[short]\nmax_episode_steps = 100\n")
    argv = ["compare", "--policies", "sac,ppo", "--seeds", "1", "--scenarios", "short.toml", "--workers", "1",
            "--no-progress", "--out", "out"]  # fmt: skip
    # A fresh install compiles its numba code for a minute (the cache lies beside the
    # installed sources); the same code run as Python takes seconds.
    out = run_outside(installed, tmp_path, str(installed / "bin" / "rip-gym"), *argv, NUMBA_DISABLE_JIT="1")
    assert out.returncode == 0, out.stderr
    results = json.loads((tmp_path / "out" / "results.json").read_text())["results"]
    ran = [(r["policy"], r["status"], len(r["episodes"])) for r in results]
    assert ran == [("sac", "ok", 1), ("ppo", "ok", 1)]
