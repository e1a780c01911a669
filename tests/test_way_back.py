"""The rigs page's way back (issue 29, item 2), its commands run as written: an emulated rig
with a reality profile, 20 s of excitation, identification of the model and the actuator, and
NMPC + balancer told both, which swings up and holds."""

import pathlib
import re
import shlex
import shutil
import subprocess
import sys

import pytest

RIGS = pathlib.Path(__file__).resolve().parents[1] / "docs" / "rigs.md"


def walk_through():
    """The lines of the bash block under the page's "The way back" heading."""
    page = RIGS.read_text(encoding="utf-8")
    section = page[page.index("## The way back, one command at a time") :]
    return re.search(r"```bash\n(.*?)```", section, re.S).group(1).strip().splitlines()


def rip_gym(line):
    """A ``rip-gym ...`` line as this interpreter's command."""
    words = shlex.split(line)
    assert words[0] == "rip-gym", line
    return [sys.executable, "-m", "rip_gym.cli.main", *words[1:]]


def test_the_way_back_on_the_rigs_page_runs_as_written_and_holds(tmp_path):
    lines = walk_through()
    assert lines[0].endswith("&") and lines[-1] == "kill %1"
    emulator = subprocess.Popen(rip_gym(lines[0].removesuffix("&")), cwd=tmp_path, stdout=subprocess.PIPE, text=True)
    try:
        assert emulator.stdout.readline().startswith("listening on socket://127.0.0.1:5555")
        outputs = []
        for line in lines[1:-1]:
            done = subprocess.run(rip_gym(line), cwd=tmp_path, capture_output=True, text=True, timeout=600)
            assert done.returncode == 0, f"{line}\n{done.stderr}"
            outputs.append(done.stdout)
    finally:
        emulator.terminate()
        emulator.wait(30)
    assert (tmp_path / "rig.json").exists() and '"actuator"' in (tmp_path / "rig.json").read_text()
    assert re.search(r"swung up and held: from \d+\.\d+ s to the end", outputs[-1]), outputs[-1]


@pytest.mark.parametrize("output", ["runs/excite", "runs/nmpc", "rig.json"])
def test_the_way_backs_outputs_are_ignored_by_git(output):
    page = "\n".join(walk_through())
    assert output in page
    root = RIGS.parents[1]
    if (root / ".git").exists() and shutil.which("git"):
        ignored = subprocess.run(["git", "check-ignore", "-q", output], cwd=root).returncode == 0
        assert ignored, f"{output} is not in .gitignore"
