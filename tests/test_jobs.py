"""``rip_gym.jobs``: a worker that dies is reported with what a script most likely lacks."""

import subprocess
import sys

from rip_gym.jobs import BROKEN_POOL

RUN_AT_IMPORT = "from rip_gym.jobs import run_jobs\nprint(sorted(run_jobs(abs, [(-1,), (-2,)], workers=2)))\n"


def test_a_script_without_a_main_guard_is_told_why_its_workers_died(tmp_path):
    # each spawned worker imports the script and starts a pool of its own while bootstrapping
    script = tmp_path / "noguard.py"
    script.write_text(RUN_AT_IMPORT)
    done = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300, check=False)
    assert done.returncode == 1 and done.stderr.rstrip().endswith(f"RuntimeError: {BROKEN_POOL}"), done.stderr
    guarded = tmp_path / "guarded.py"
    guarded.write_text('if __name__ == "__main__":\n' + "".join(f"    {line}\n" for line in RUN_AT_IMPORT.splitlines()))
    done = subprocess.run([sys.executable, str(guarded)], capture_output=True, text=True, timeout=300, check=False)
    assert done.returncode == 0 and done.stdout == "[(0, 1), (1, 2)]\n", done.stderr
