"""Controllers as plugins: found by entry points or ``--import``, in every command, workers included.

A plugin here is a real distribution on ``sys.path`` (a ``dist-info`` folder with its
``entry_points.txt``, what ``pip install`` writes), so ``importlib.metadata`` finds it
as it finds ``nmpc`` and ``ilc``; each command runs in a fresh interpreter.
"""

import json
import os
import subprocess
import sys
import textwrap

import pytest

from rip_gym.cli.main import COMMANDS

PLUGIN = '''
"""A user's policy and command, shipped as a package of its own."""
from rip_gym.policies.base import Policy


class MinePolicy(Policy):
    """Pushes the arm with a constant torque (N·m)."""

    def __init__(self, env, torque=0.05):
        super().__init__(env)
        self.torque = torque

    def act(self, state):
        return self.torque


def configure(parser):
    parser.description = "say hello"
    parser.add_argument("--name", default="world")
    parser.set_defaults(run=lambda args: print(f"hello {args.name}") or 0)
'''
LOOSE = '''
"""A module that is not installed, loaded by --import: it registers on import."""
from rip_gym.policies.registry import register_policy

register_policy("loose", "rip_gym.policies.base:ZeroPolicy")
'''
SCENARIOS = '[nominal]\nmax_episode_steps = 150\n\n[coarse]\nmax_episode_steps = 150\nencoder_counts = 256\n'


@pytest.fixture(scope="module")
def plugin_path(tmp_path_factory):
    root = tmp_path_factory.mktemp("plugins")
    (root / "mine_plugin").mkdir()
    (root / "mine_plugin" / "__init__.py").write_text(textwrap.dedent(PLUGIN))
    info = root / "mine_plugin-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: mine-plugin\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(
        "[rip_gym.policies]\nmine = mine_plugin:MinePolicy\n\n[rip_gym.commands]\nhello = mine_plugin:configure\n"
    )
    (root / "loose_module.py").write_text(textwrap.dedent(LOOSE))
    (root / "scenarios.toml").write_text(SCENARIOS)
    return root


def rip_gym(args, path, **env):
    environ = {**os.environ, "PYTHONPATH": os.pathsep.join([str(path), os.environ.get("PYTHONPATH", "")]), **env}
    code = "import sys; from rip_gym.cli.main import main; sys.exit(main(sys.argv[1:]))"
    return subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, env=environ, cwd=path)


def test_an_installed_plugin_policy_is_in_evaluate_and_in_the_help(plugin_path):
    out = rip_gym(["evaluate", "mine", "--seeds", "2", "--env", "max_episode_steps=50"], plugin_path)
    assert out.returncode == 0, out.stderr
    assert "policy mine, 2 episode(s)" in out.stdout
    listed = rip_gym(["evaluate", "--help"], plugin_path)
    assert "mine" in listed.stdout and "nmpc" in listed.stdout


@pytest.fixture(scope="module")
def plugin_compare(plugin_path):
    """One ``compare`` in workers of every kind of plugin (a worker's start is what costs, 2-3 s of CPU
    each): the installed plugin's ``mine``, ``loose`` of a module named by ``$RIP_GYM_PLUGINS``,
    ``push`` of one given to ``--import`` that registers it by name, and ``here`` of one that only
    the current folder holds, run by the ``rip-gym`` script (``python -c`` would search "" itself).
    Each is a policy of its own, so each check below still fails on its own bug."""
    here = plugin_path / "here"
    here.mkdir()
    (here / "my_module.py").write_text(PUSH.format(name="here", entry="push"))
    (here / "scenarios.toml").write_text(SCENARIOS)
    (plugin_path / "by_name.py").write_text(PUSH.format(name="push", entry='"by_name:push"'))  # the README's other form
    script = os.path.join(os.path.dirname(sys.executable), "rip-gym")
    # no empty entry: it would put the current folder on sys.path, as python -c does
    path = os.pathsep.join(filter(None, [str(plugin_path), os.environ.get("PYTHONPATH")]))
    argv = ["--import", "by_name", "--import", "my_module", "compare", "--policies", "mine,loose,push,here",
            "--workers", "2", "--seeds", "2", "--no-progress", "--scenarios", "scenarios.toml", "--out", "out"]  # fmt: skip
    environ = {**os.environ, "PYTHONPATH": path, "RIP_GYM_PLUGINS": "loose_module"}
    return subprocess.run([script, *argv], capture_output=True, text=True, cwd=here, env=environ)


def test_an_installed_plugin_policy_runs_in_compare_workers(plugin_path, plugin_compare):
    assert plugin_compare.returncode == 0, plugin_compare.stderr
    assert "| mine | nominal |" in plugin_compare.stdout and "| mine | coarse |" in plugin_compare.stdout
    results = json.loads((plugin_path / "here" / "out" / "results.json").read_text())["results"]
    assert {(r["policy"], r["status"]) for r in results} == {(p, "ok") for p in ("mine", "loose", "push", "here")}


def test_a_plugin_command_is_listed_and_runs(plugin_path):
    assert "hello" in rip_gym(["--help"], plugin_path).stdout
    out = rip_gym(["hello", "--name", "rig"], plugin_path)
    assert out.returncode == 0 and out.stdout.strip() == "hello rig"


def test_import_loads_a_module_that_is_not_installed_for_every_worker(plugin_compare):
    # loose_module by $RIP_GYM_PLUGINS here, by_name by --import in the test of it below
    assert plugin_compare.returncode == 0, plugin_compare.stderr
    assert "| loose | nominal |" in plugin_compare.stdout and "| loose | coarse |" in plugin_compare.stdout


def test_an_unimportable_plugin_module_is_a_clear_error(plugin_path):
    out = rip_gym(["--import", "no_such_module", "evaluate", "zero"], plugin_path)
    assert out.returncode == 2
    assert "no_such_module" in out.stderr and "--import" in out.stderr and "Traceback" not in out.stderr


def test_a_script_registration_reaches_the_compare_workers(tmp_path):
    script = tmp_path / "script.py"
    script.write_text(textwrap.dedent('''
        from rip_gym.evaluation.compare import compare
        from rip_gym.policies.base import ZeroPolicy
        from rip_gym.policies.registry import register_policy


        def scripted(env):
            return ZeroPolicy(env)


        if __name__ == "__main__":
            register_policy("scripted", scripted)
            register_policy("by-string", "rip_gym.policies.base:ZeroPolicy")
            scenarios = {"a": {"max_episode_steps": 20}, "b": {"max_episode_steps": 30}}
            results = compare(["scripted", "by-string"], scenarios, [0, 1], workers=2, out=None, progress=False)
            print(sorted((r["policy"], r["scenario"], r["status"]) for r in results))
    '''))  # fmt: skip
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    statuses = [(p, s, "ok") for p in ("by-string", "scripted") for s in ("a", "b")]
    assert out.stdout.strip() == str(statuses)


def test_a_registration_workers_cannot_import_is_refused_before_any_work(clean_registry):
    from rip_gym.evaluation.compare import compare

    clean_registry.register_policy("lambda", lambda env: None)
    with pytest.raises(ValueError, match="'lambda'.*worker processes cannot import.*module:attr"):
        compare(["zero"], {"a": {}}, [0], workers=2, out=None, progress=False)


def test_no_command_but_a_plugins_own_imports_a_plugin():
    code = textwrap.dedent(f'''
        import sys
        import gymnasium as gym
        import numpy as np
        from rip_gym.cli.main import main
        for argv in [["--help"], *[[name, "--help"] for name in {sorted(COMMANDS)!r}]]:
            try:
                main(argv)
            except SystemExit:
                pass
        import rip_gym
        env = gym.make(rip_gym.ENV_ID)
        env.reset(seed=0)
        env.step(np.zeros(1, dtype=np.float32))
        print(sorted(m for m in sys.modules if m.split(".")[0] in ("nmpc", "ilc")))
    ''')
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.splitlines()[-1] == "[]"
    assert {"simulate", "evaluate", "compare", "train"} <= set(COMMANDS)


def test_compare_takes_every_controller_by_default_but_not_the_excitation():
    from rip_gym.policies.registry import policy_names

    assert "excite" in policy_names() and "excite" not in policy_names(controllers=True)
    assert {"nmpc", "energy", "lqr", "zero"} <= set(policy_names(controllers=True))


PUSH = '''
from rip_gym.policies.base import ZeroPolicy
from rip_gym.policies.registry import register_policy


def push(env):
    return ZeroPolicy(env)


register_policy("{name}", {entry})
'''


def test_the_script_imports_a_module_of_the_current_folder_for_every_worker(plugin_compare):
    assert plugin_compare.returncode == 0, plugin_compare.stderr
    assert "| here | nominal |" in plugin_compare.stdout and "| here | coarse |" in plugin_compare.stdout


def test_a_module_that_registers_by_name_runs_in_the_workers_that_import_it_again(plugin_compare):
    assert plugin_compare.returncode == 0, plugin_compare.stdout + plugin_compare.stderr
    assert "| push | nominal |" in plugin_compare.stdout and "| push | coarse |" in plugin_compare.stdout
