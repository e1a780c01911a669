"""Every Python block of the README runs as it is, each in a fresh interpreter."""

import pathlib
import re
import shutil
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
BLOCKS = re.findall(r"^```python\n(.*?)^```", README.read_text(encoding="utf-8"), flags=re.S | re.M)


def test_the_readme_has_python_blocks():
    assert len(BLOCKS) >= 3


@pytest.mark.parametrize("code", BLOCKS, ids=[f"block{i}" for i in range(len(BLOCKS))])
def test_readme_block_runs(code, tmp_path):
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert out.returncode == 0, out.stderr


def walk_through_outputs() -> set[str]:
    """The paths that the identification walk-through writes: its commands' outputs, its code's files."""
    section = README.read_text(encoding="utf-8").split("## System identification", 1)[1].split("\n## ", 1)[0]
    written = set(re.findall(r"--(?:out|params-out|json|plot) (\S+)", section))
    return written | set(re.findall(r'(?:write_csv\([^)"]*|\.save\()"([^"]+)"', section))


@pytest.mark.skipif(shutil.which("git") is None or not (ROOT / ".git").exists(), reason="not a git clone")
def test_the_walk_throughs_outputs_are_ignored_by_git():
    outputs = walk_through_outputs()
    assert {"runs/", "rig.json", "identify.json", "identify.png", "runs/run_000.csv"} <= outputs
    check = ["git", "check-ignore", "--", *sorted(outputs)]
    ignored = set(subprocess.run(check, cwd=ROOT, capture_output=True, text=True).stdout.split())
    assert ignored == outputs, f"not in .gitignore: {sorted(outputs - ignored)}"


def _keyword_table():
    """{keyword: (default cell, row)} of the README's table of env keywords."""
    text = README.read_text(encoding="utf-8")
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
            listed = re.search(r"with defaults `([^`]*)`", README.read_text(encoding="utf-8")).group(1)
            pairs = (kv.split("=") for kv in listed.split(", "))
            assert {k: float(v) for k, v in pairs} == REWARD_WEIGHTS
        else:
            assert ast.literal_eval(default) == made[name], row
    for version, overrides in rip_gym.ENV_VERSIONS.items():
        for name, value in overrides.items():
            assert f"`{version}`: {value:g}" in rows[name][1]
