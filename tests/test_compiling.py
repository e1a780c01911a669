"""The first run's notice that numba compiles: once on a cold cache, never on a warm one.

Each run is a fresh interpreter with ``NUMBA_CACHE_DIR`` a temporary folder, so the first
finds no cached kernel and the second finds what the first wrote. One small kernel
(``rip_gym.model.angles.wrap_k``), compiled for a float and for an array: two compilations.
"""

import os
import subprocess
import sys

from published import ROOT

from rip_gym.compiling import NOTICE

WRAP_TWICE = "from rip_gym.model.angles import wrap; import numpy as np; print(wrap(4.0), wrap(np.ones(2)))"


def run_with_cache(folder) -> subprocess.CompletedProcess:
    env = {**os.environ, "NUMBA_CACHE_DIR": str(folder)}
    return subprocess.run(
        [sys.executable, "-c", WRAP_TWICE], cwd=ROOT, env=env, capture_output=True, text=True, timeout=300
    )


def test_a_cold_cache_says_compiling_once_and_a_warm_one_says_nothing(tmp_path):
    cold = run_with_cache(tmp_path)
    assert cold.returncode == 0, cold.stderr
    assert cold.stderr.count(NOTICE) == 1 and "first run only" in NOTICE
    assert any(tmp_path.rglob("*.nbi")), "the cold run wrote no cache index"
    warm = run_with_cache(tmp_path)
    assert warm.returncode == 0, warm.stderr
    assert NOTICE not in warm.stderr
    assert warm.stdout == cold.stdout  # the same answers, loaded rather than compiled


HELPER = "import numba\n\n\n@numba.njit(inline='always')\ndef step(x):\n    return x + {}\n"
KERNEL = "import numba\n\nfrom kernels.helper import step\n\n\n@numba.njit(cache=True)\ndef kernel(x):\n    return step(x)\n"
RUN = ("import pathlib, sys; sys.path.insert(0, sys.argv[1]); from rip_gym.compiling import refresh_stale_kernels\n"
       "if sys.argv[2] == 'refresh': refresh_stale_kernels([pathlib.Path(sys.argv[1]) / 'kernels'])\n"
       "from kernels.kernel import kernel; print(kernel(1.0))")  # fmt: skip


def test_a_kernel_is_compiled_afresh_when_a_module_it_inlines_changed(tmp_path):
    """numba's cache keys a kernel on its own module only: changed, the module it inlines leaves
    the cached kernel running the old code, unless refresh_stale_kernels sees the change."""
    package = tmp_path / "kernels"
    package.mkdir()
    (package / "__init__.py").write_text("")
    (package / "helper.py").write_text(HELPER.format("1.0"))
    (package / "kernel.py").write_text(KERNEL)
    (package / "plain.py").write_text("X = 1\n")

    def run(how):
        done = subprocess.run([sys.executable, "-c", RUN, str(tmp_path), how], cwd=ROOT, capture_output=True,
                              text=True, timeout=300, env={k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"})  # fmt: skip
        assert done.returncode == 0, done.stderr
        return float(done.stdout)

    assert run("refresh") == 2.0
    (package / "helper.py").write_text(HELPER.format("2.0"))
    assert run("plain") == 2.0  # numba alone: the cached kernel, stale
    assert run("refresh") == 3.0
    assert run("refresh") == 3.0 and not any(p.stat().st_size == 0 for p in package.rglob("*.nbi"))


def test_refresh_touches_only_kernel_modules_and_only_when_one_changed(tmp_path):
    from rip_gym.compiling import refresh_stale_kernels

    (tmp_path / "k.py").write_text("import numba\n")
    (tmp_path / "plain.py").write_text("X = 1\n")
    stamp = tmp_path / "stamp.json"
    assert refresh_stale_kernels([tmp_path], stamp) == [tmp_path / "k.py"]  # no stamp yet: unknown, so all
    assert refresh_stale_kernels([tmp_path], stamp) == []
    (tmp_path / "plain.py").write_text("X = 2\n")
    os.utime(tmp_path / "k.py")  # a checkout's new time, the same content
    assert refresh_stale_kernels([tmp_path], stamp) == []
    (tmp_path / "k.py").write_text("import numba  # changed\n")
    assert refresh_stale_kernels([tmp_path], stamp) == [tmp_path / "k.py"]
