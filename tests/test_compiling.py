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
