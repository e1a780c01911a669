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
