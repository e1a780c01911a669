"""``rip-gym compare`` does not hide failures, serve stale results or outlive an interruption."""

import argparse
import os
import pathlib
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from rip_gym.cli import compare as compare_command
from rip_gym.cli.main import main
from rip_gym.evaluation import compare as cmp
from rip_gym.policies.base import Policy, ZeroPolicy
from terminal import default_sigint

SCENARIOS = "[nominal]\nmax_episode_steps = 60\n\n[coarse]\nmax_episode_steps = 60\nencoder_counts = 256\n"


class Broken(Policy):
    """Raises on its third step."""

    def reset(self):
        self.steps = 0

    def act(self, state):
        self.steps += 1
        if self.steps == 3:
            raise RuntimeError("the broken policy broke")
        return 0.0



@pytest.fixture()
def scenarios(tmp_path):
    path = tmp_path / "tiny.toml"
    path.write_text(SCENARIOS)
    return path


def compare_cli(*argv):
    parser = argparse.ArgumentParser()
    compare_command.configure(parser)
    return compare_command.run(parser.parse_args([*argv, "--no-progress", "--workers", "1"]))


def test_a_policy_that_raises_fails_with_its_error_and_exit_1(clean_registry, scenarios, tmp_path, capsys):
    clean_registry.register_policy("broken", Broken)
    code = compare_cli("--policies", "broken,zero", "--scenarios", str(scenarios), "--seeds", "1",
                       "--out", str(tmp_path / "out"))  # fmt: skip
    printed = capsys.readouterr().out
    assert code == 1
    assert "failed broken (nominal, coarse): RuntimeError: the broken policy broke (at " in printed
    assert __file__ in printed and "in act)" in printed
    assert "1 policies × 2 scenarios" in printed  # zero ran, broken did not


def test_a_run_that_cannot_start_overwrites_nothing(scenarios, tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "table.md").write_text("the earlier table\n")
    assert main(["compare", "--seed", "-1", "--out", str(out)]) == 2
    assert main(["compare", "--policies", "", "--out", str(out)]) == 2
    # nothing ran (td3 has no model here): nothing is written either; in this process, as what is
    # written does not depend on where the tasks were skipped (two workers would start for nothing)
    assert main(["compare", "--policies", "td3", "--scenarios", str(scenarios), "--seeds", "1",
                 "--out", str(out), "--no-progress", "--workers", "1"]) == 1  # fmt: skip
    assert (out / "table.md").read_text() == "the earlier table\n"
    assert sorted(p.name for p in out.iterdir()) == ["table.md"]
    err = capsys.readouterr().err
    assert "--seed: -1 is below 0" in err and "no policy names" in err and "nothing written" in err


def test_the_fingerprint_follows_the_policy_code_and_its_model_file(clean_registry, tmp_path, monkeypatch):
    package = tmp_path / "fp_plugin"
    package.mkdir()
    source = package / "__init__.py"
    model = tmp_path / "model.bin"
    model.write_bytes(b"weights 1")
    source.write_text(textwrap.dedent(f'''
        from rip_gym.policies.base import ZeroPolicy

        def factory(env):
            return ZeroPolicy(env)

        factory.data_files = ({str(model)!r},)
    '''))
    monkeypatch.syspath_prepend(str(tmp_path))
    clean_registry.register_policy("fp", "fp_plugin:factory")
    first = cmp.policy_fingerprint("fp")
    assert cmp.policy_fingerprint("fp") == first
    model.write_bytes(b"weights 2")
    second = cmp.policy_fingerprint("fp")
    source.write_text(source.read_text() + "\n# a change of code\n")
    third = cmp.policy_fingerprint("fp")
    assert len({first, second, third}) == 3
    assert cmp.policy_fingerprint("sac") != cmp.policy_fingerprint("ppo")  # each its own model file


def test_a_changed_model_file_is_not_served_from_the_cache(clean_registry, scenarios, tmp_path, monkeypatch):
    model = tmp_path / "model.bin"
    model.write_bytes(b"v1")

    def factory(env):
        return (Broken if model.read_bytes() == b"v2" else ZeroPolicy)(env)

    factory.data_files = (model,)
    clean_registry.register_policy("cached", factory)
    kwargs = {"workers": 1, "out": tmp_path / "out", "progress": False}
    first = cmp.compare(["cached"], {"a": {"max_episode_steps": 30}}, [0], **kwargs)
    assert first[0]["status"] == "ok"
    model.write_bytes(b"v2")  # as if models/sac.zip were replaced by another model
    second = cmp.compare(["cached"], {"a": {"max_episode_steps": 30}}, [0], **kwargs)
    assert second[0]["status"] == "failed"


# --- interruption --------------------------------------------------------------------------


def children(pid):
    """PIDs of the live descendants of `pid` (Linux /proc)."""
    found, todo = [], [pid]
    while todo:
        p = todo.pop()
        for task in pathlib.Path(f"/proc/{p}/task").glob("*"):
            try:
                kids = [int(c) for c in (task / "children").read_text().split()]
            except OSError:
                continue
            found += kids
            todo += kids
    return found


def alive(pid):
    try:
        state = pathlib.Path(f"/proc/{pid}/stat").read_text().split()[2]
    except OSError:
        return False
    return state != "Z"


def gone(pids, within):
    """Whether every process of `pids` has ended within `within` seconds."""
    deadline = time.monotonic() + within
    while any(alive(pid) for pid in pids):
        if time.monotonic() > deadline:
            return False
        time.sleep(0.05)
    return True


# A policy that makes a progress bar, as ILC's learning does in compare's workers: tqdm's
# lock is then a named semaphore of the worker, which a worker killed outright leaks.
WITH_A_BAR = """
from tqdm import tqdm
from rip_gym.policies.base import ZeroPolicy
from rip_gym.policies.registry import register_policy


def with_a_bar(env):
    with tqdm(total=1, disable=True):
        return ZeroPolicy(env)


register_policy("bar", with_a_bar)
"""


def start_compare(tmp_path, wait_for_a_task=True):
    (tmp_path / "long.toml").write_text("[a]\nmax_episode_steps = 1000\n\n[b]\n\n[c]\n\n[d]\n\n[e]\n\n[f]\n")
    (tmp_path / "with_a_bar.py").write_text(WITH_A_BAR)
    argv = [sys.executable, "-m", "rip_gym.cli.main", "--import", "with_a_bar", "compare", "--policies",
            "bar,energy,lqr", "--seeds", "6", "--scenarios", "long.toml", "--workers", "2", "--out", "out",
            "--no-progress"]  # fmt: skip
    # A shell that starts the tests in the background (`pytest &`) makes them ignore
    # SIGINT, and the child would inherit that: start it as from a terminal.
    proc = subprocess.Popen(argv, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, preexec_fn=default_sigint)  # fmt: skip
    deadline = time.monotonic() + 120
    cache = tmp_path / "out" / "cache"
    # a task finished (not only being written): the workers are busy
    while wait_for_a_task and not list(cache.glob("*.json")):
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.05)
    return proc


def test_ctrl_c_stops_within_2_s_keeping_the_finished_tasks(tmp_path):
    proc = start_compare(tmp_path)
    workers = children(proc.pid)
    assert workers
    os.killpg(proc.pid, signal.SIGINT)  # what a terminal sends to the whole group
    start = time.monotonic()
    _, err = proc.communicate(timeout=30)
    assert time.monotonic() - start < 2.0
    assert proc.returncode == 130 and "Traceback" not in err and "interrupted" in err
    assert "leaked" not in err  # the resource tracker's "leaked semaphore objects" of killed workers
    assert list((tmp_path / "out" / "cache").glob("*.json"))
    assert gone(workers, within=2.0)


def test_a_worker_ignores_ctrl_c_while_it_starts(tmp_path):
    proc = start_compare(tmp_path, wait_for_a_task=False)
    deadline = time.monotonic() + 60
    while len(workers := [pid for pid in children(proc.pid) if "spawn_main" in cmdline(pid)]) < 2:
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.01)
    time.sleep(0.3)  # their Python is up, importing what the jobs need
    for pid in workers:
        os.kill(pid, signal.SIGINT)  # a Ctrl-C that reached them before they could ignore it
    cache = tmp_path / "out" / "cache"
    while not list(cache.glob("*.json")):  # they work on
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 130 and "Traceback" not in err and "KeyboardInterrupt" not in err, err


def cmdline(pid):
    try:
        return pathlib.Path(f"/proc/{pid}/cmdline").read_text()
    except OSError:
        return ""


def test_no_worker_outlives_a_killed_parent(tmp_path):
    proc = start_compare(tmp_path)
    workers = children(proc.pid)
    assert workers
    try:
        kill_and_watch(proc, workers)
    finally:
        for pid in workers:  # a survivor must not outlive the test either
            if alive(pid):
                os.kill(pid, signal.SIGKILL)


def kill_and_watch(proc, workers):
    proc.kill()  # SIGKILL: the parent cannot clean up
    proc.wait()  # not communicate(): a surviving worker would hold the pipes open
    assert gone(workers, within=5.0)
