"""Every Python block of the README and the site's pages runs as it is, each in a fresh
interpreter; the env page's keyword table and the walk-through's outputs hold."""

import re
import shutil
import subprocess
import sys

import pytest
from published import DOCS, ROOT, python_blocks, read

BLOCKS = python_blocks()
ENVIRONMENT = DOCS / "environment.md"


def test_the_readme_and_the_pages_have_python_blocks():
    assert any(place.startswith("README.md:") for place in BLOCKS)
    assert len(BLOCKS) >= 6


@pytest.mark.parametrize("code", BLOCKS.values(), ids=BLOCKS.keys())
def test_readme_block_runs(code, tmp_path):
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert out.returncode == 0, out.stderr


def walk_through_outputs() -> set[str]:
    """The paths that the identification walk-through writes: its commands' outputs, its code's files."""
    page = read(DOCS / "identification.md")
    written = set(re.findall(r"--(?:out|params-out|json|plot) ([^\s`]+)", page))
    return written | set(re.findall(r'(?:write_csv\([^)"]*|\.save\()"([^"]+)"', page))


@pytest.mark.skipif(shutil.which("git") is None or not (ROOT / ".git").exists(), reason="not a git clone")
def test_the_walk_throughs_outputs_are_ignored_by_git():
    outputs = walk_through_outputs()
    assert {"runs/", "rig.json", "identify.json", "identify.png", "runs/run_000.csv"} <= outputs
    check = ["git", "check-ignore", "--", *sorted(outputs)]
    ignored = set(subprocess.run(check, cwd=ROOT, capture_output=True, text=True).stdout.split())
    assert ignored == outputs, f"not in .gitignore: {sorted(outputs - ignored)}"


def _keyword_table():
    """{keyword: (default cell, row)} of the env page's table of keywords."""
    text = read(ENVIRONMENT)
    table = text[text.index("| keyword | default | meaning |") :].split("\n\n")[0]
    rows = {}
    for row in table.splitlines()[2:]:
        names, default, _ = (cell.strip() for cell in row.strip("|").split("|", 2))
        rows.update({name: (default.strip("`"), row) for name in re.findall(r"`(\w+)`", names)})
    return rows


def test_the_keyword_tables_defaults_are_those_of_gym_make():
    # Issue 16: the table gave the washout cutoff of -v0 (100 rad/s) for -v1's (200).
    import ast
    import inspect

    import gymnasium as gym

    import rip_gym
    from rip_gym.envs.env import RotaryInvertedPendulumEnv
    from rip_gym.sim.simulator import REWARD_WEIGHTS, Simulator

    spec = gym.spec(rip_gym.ENV_ID)
    signature = {
        **inspect.signature(Simulator).parameters,
        **inspect.signature(RotaryInvertedPendulumEnv).parameters,
    }
    made = {name: spec.kwargs.get(name, p.default) for name, p in signature.items()}
    made["max_episode_steps"] = spec.max_episode_steps
    rows = _keyword_table()
    assert set(rows) == set(made) - {"num", "settings"}
    for name, (default, row) in rows.items():
        if name == "reward_weights":
            assert "see below" in default
            listed = re.search(r"with defaults `([^`]*)`", read(ENVIRONMENT)).group(1)
            pairs = (kv.split("=") for kv in listed.split(", "))
            assert {k: float(v) for k, v in pairs} == REWARD_WEIGHTS
        else:
            assert ast.literal_eval(default) == made[name], row
    for version, overrides in rip_gym.ENV_VERSIONS.items():
        for name, value in overrides.items():
            assert f"`{version}`: {value:g}" in rows[name][1]
