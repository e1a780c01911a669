"""Wall time of ``rip-gym compare`` as a user runs it: the first run, a later one, Ctrl-C.

Run: ``python -m experiments.benchmark_compare``. Runs the command with its default
arguments (every controller, the shipped scenarios, 20 seeds, the default workers),
each time into a fresh ``--out`` folder, so that compare's own result cache skips
nothing, and prints, in one run on this machine:

- the first run: an empty numba cache (``NUMBA_CACHE_DIR`` a new folder), so every
  kernel compiles, as on the first run after ``pip install``;
- a later run: the same numba cache, now filled, as every run after the first;
- for each, the command's wall time from start to exit (interpreter, imports, the
  comparison, table, CSV, JSON and plots) and the comparison's own time, which the
  command prints ("… in X s");
- the peer of those: the comparison as ``experiments.benchmark_eval`` times it (its
  ``timed_compare``: ``compare()`` called in a Python process that has imported
  everything, 2 workers, no table or plots written), in a fresh process on the same
  filled cache;
- Ctrl-C: SIGINT to the command's process group, as a terminal sends it, once a task has
  finished; the seconds until the command exits, and its exit status (130).

The machine's load average is printed with the machine: other jobs slow every figure.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from experiments.machine import machine_summary

COMMAND = (sys.executable, "-m", "rip_gym.cli.main", "compare")
#: The line in which ``rip-gym compare`` reports the comparison's own wall time.
_OWN_TIME = re.compile(r"policies × \d+ scenarios × \d+ seeds in ([\d.]+) s")


def _start(out: Path, numba_cache: Path, log: Path) -> subprocess.Popen:
    """``rip-gym compare --out OUT`` in a session of its own (as from a terminal), output to `log`."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(numba_cache)}
    with log.open("w") as fh:
        return subprocess.Popen([*COMMAND, "--out", str(out)], stdout=fh, stderr=subprocess.STDOUT, env=env,
                                start_new_session=True, preexec_fn=_default_sigint)  # fmt: skip


def _default_sigint() -> None:
    # A shell that started this script in the background made it ignore SIGINT, and the
    # command would inherit that.
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def timed_run(out: Path, numba_cache: Path) -> tuple[float, float]:
    """(the command's wall time, the comparison's own time as it prints it), in seconds."""
    log = out.with_suffix(".log")
    start = time.perf_counter()
    code = _start(out, numba_cache, log).wait()
    wall = time.perf_counter() - start
    text = log.read_text()
    own = _OWN_TIME.search(text)
    if code != 0 or own is None:
        raise RuntimeError(f"rip-gym compare exited {code}; {_tail(log)}")
    return wall, float(own[1])


def _tail(log: Path) -> str:
    return "its output ends:\n" + log.read_text()[-2000:]


def in_process(numba_cache: Path) -> float:
    """Seconds of ``experiments.benchmark_eval.timed_compare("local", 20)`` on `numba_cache`."""
    code = "from experiments.benchmark_eval import timed_compare; print(timed_compare('local', 20)[0])"
    env = {**os.environ, "NUMBA_CACHE_DIR": str(numba_cache)}
    return float(subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                                check=True).stdout)  # fmt: skip


def ctrl_c(out: Path, numba_cache: Path) -> tuple[float, int]:
    """(seconds from SIGINT to the command's exit, its exit status), once a task has finished."""
    log = out.with_suffix(".log")
    proc = _start(out, numba_cache, log)
    deadline = time.monotonic() + 600
    while not list((out / "cache").glob("*.json")):  # a task finished: the workers are busy
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            raise RuntimeError(f"rip-gym compare ended or stalled before a task finished; {_tail(log)}")
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGINT)
    start = time.perf_counter()
    code = proc.wait()
    return time.perf_counter() - start, code


def main() -> None:
    print(f"machine: {machine_summary()}")
    with tempfile.TemporaryDirectory() as tmp:
        folder, cache = Path(tmp), Path(tmp) / "numba-cache"
        for label in ("first run (empty numba cache)", "later run (numba cache filled)"):
            wall, own = timed_run(folder / label.split()[0], cache)
            print(f"rip-gym compare, {label}: {wall:.1f} s from start to exit, the comparison {own:.1f} s")
        print(f"the comparison in-process (experiments.benchmark_eval's figure): {in_process(cache):.1f} s")
        seconds, code = ctrl_c(folder / "stop", cache)
        print(f"Ctrl-C once a task has finished: exited {seconds:.2f} s after SIGINT, status {code}")
    print(f"after: {machine_summary()}")


if __name__ == "__main__":
    main()
