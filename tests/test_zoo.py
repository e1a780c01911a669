"""The hyperparameter files in rl_zoo3's format: what ``rip-gym train`` reads, and what rl_zoo3 trains with.

The expectations are read from the files with PyYAML, not from the loader under test.
"""

import json
import pathlib
import subprocess
import sys

import pytest
import yaml

import rip_gym
from rip_gym.cli.main import main
from rip_gym.policies.trained import ALGORITHMS
from rip_gym.training import hyperparameters as hp

# rl_zoo3's keys that are no keyword of the SB3 class
ZOO_ONLY = {"n_timesteps", "n_envs", "policy", "noise_type", "noise_std"}


def zoo_entry(algo: str) -> dict:
    """The file's hyperparameters of `algo` on the default env, as rl_zoo3 reads them."""
    return yaml.safe_load(hp.hyperparameter_file(algo).read_text(encoding="utf-8"))[rip_gym.ENV_ID]


@pytest.mark.parametrize("algo", ALGORITHMS)
def test_rip_gym_train_gets_the_files_values(algo):
    entry = zoo_entry(algo)
    kwargs = hp.sb3_kwargs(hp.hyperparameters(algo))
    noise = entry.get("noise_type")
    assert set(kwargs) == set(entry) - ZOO_ONLY | ({"action_noise"} if noise else set())
    given = {k: v for k, v in kwargs.items() if k != "action_noise"}
    assert given == {k: entry[k] for k in set(entry) - ZOO_ONLY}
    if noise:
        assert noise == "normal" and type(kwargs["action_noise"]).__name__ == "NormalActionNoise"
        assert kwargs["action_noise"]._mu.tolist() == [0.0]
        assert kwargs["action_noise"]._sigma.tolist() == [entry["noise_std"]]
    assert entry["policy"] == "MlpPolicy"
    assert (hp.NUM_ENVS[algo], hp.TOTAL_STEPS[algo]) == (entry["n_envs"], entry["n_timesteps"])
    assert all(type(n) is int for n in (hp.NUM_ENVS[algo], hp.TOTAL_STEPS[algo]))
    # every registered version of the simulated env has the same
    file = yaml.safe_load(hp.hyperparameter_file(algo).read_text(encoding="utf-8"))
    assert set(file) == set(rip_gym.ENV_VERSIONS) and all(file[v] == entry for v in file)


def test_well_known_values_are_what_they_were():
    sac, td3, ppo = (hp.hyperparameters(a) for a in ("sac", "td3", "ppo"))
    assert (sac["learning_rate"], sac["buffer_size"], sac["learning_starts"]) == (3e-4, 200_000, 5000)
    assert sac["ent_coef"] == "auto" and sac["batch_size"] == 256
    assert sac["policy_kwargs"] == {"net_arch": [64, 64]} and sac["gradient_steps"] == 2
    assert td3["learning_rate"] == 1e-3 and td3["action_noise"] == 0.1
    assert td3["policy_kwargs"] == {"net_arch": [256, 256]}
    assert (ppo["n_steps"], ppo["batch_size"], ppo["clip_range"], ppo["ent_coef"]) == (256, 512, 0.2, 0.0)
    assert hp.NUM_ENVS == {"sac": 4, "td3": 4, "ppo": 32}
    assert hp.TOTAL_STEPS == {"sac": 200_000, "td3": 200_000, "ppo": 2_000_000}


def test_the_file_of_an_unknown_algorithm_is_refused_listing_the_allowed():
    with pytest.raises(ValueError, match=r"unknown algorithm 'a2c'; allowed: \['ppo', 'sac', 'td3'\]"):
        hp.hyperparameter_file("a2c")


def test_hp_file_prints_the_path(capsys):
    assert main(["train", "td3", "--hp-file"]) == 0
    path = pathlib.Path(capsys.readouterr().out.strip())
    assert path == hp.hyperparameter_file("td3") and path.name == "td3.yml" and path.is_file()
    assert main(["train", "a2c", "--hp-file"]) == 2
    assert "allowed: ['ppo', 'sac', 'td3']" in capsys.readouterr().err


def test_rl_zoo3_trains_sac_with_the_file(tmp_path):
    pytest.importorskip("rl_zoo3")
    from stable_baselines3 import SAC

    file, entry = hp.hyperparameter_file("sac"), zoo_entry("sac")
    # 300 steps of 4 envs, updates from step 100 on; no evaluation env
    argv = [sys.executable, "-m", "rl_zoo3.train", "--algo", "sac", "--env", rip_gym.ENV_ID,
            "--gym-packages", "rip_gym", "--conf-file", str(file), "-n", "300", "--hyperparams",
            "learning_starts:100", "-f", str(tmp_path), "--seed", "0", "--device", "cpu",
            "--num-threads", "1", "--eval-freq", "-1"]  # fmt: skip
    done = subprocess.run(argv, cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    (run,) = (tmp_path / "sac").iterdir()
    # rl_zoo3 writes an OrderedDict, which only its own loader reads back (as its enjoy.py does)
    config = yaml.load((run / rip_gym.ENV_ID / "config.yml").read_text(), Loader=yaml.UnsafeLoader)
    assert config == {**entry, "learning_starts": 100, "policy_kwargs": config["policy_kwargs"]}
    # SB3 adds use_sde to the policy_kwargs it is given
    assert config["policy_kwargs"] == {**entry["policy_kwargs"], "use_sde": False}
    model = SAC.load(run / f"{rip_gym.ENV_ID}.zip", device="cpu")
    assert model.num_timesteps == 300 and model._n_updates > 0 and model.n_envs == entry["n_envs"]
    assert model.lr_schedule(1.0) == entry["learning_rate"]
    assert (model.buffer_size, model.batch_size, model.gradient_steps) == (200_000, 256, 2)
    widths = [layer.out_features for layer in model.actor.latent_pi if hasattr(layer, "out_features")]
    assert widths == entry["policy_kwargs"]["net_arch"] == [64, 64]


# What rl_zoo3.train does before it learns, for TD3 and PPO: read the file, make the envs, the
# noise and the model. In a process of its own, as importing rl_zoo3 patches gymnasium's TimeLimit.
BUILD = """
import argparse, json, sys
import rip_gym  # what --gym-packages rip_gym does
from rl_zoo3.exp_manager import ExperimentManager
seen = {}
for algo, conf in zip(("td3", "ppo"), sys.argv[2:]):
    manager = ExperimentManager(argparse.Namespace(), algo, "RotaryInvertedPendulum-v1", sys.argv[1],
                                eval_freq=-1, seed=0, verbose=0, device="cpu", config=conf)
    model, saved = manager.setup_experiment()
    model.env.close()
    noise = getattr(model, "action_noise", None)
    seen[algo] = {"saved": dict(saved), "n_envs": model.n_envs, "n_timesteps": manager.n_timesteps,
                  "learning_rate": model.lr_schedule(1.0), "gamma": model.gamma,
                  "net_arch": model.policy_kwargs["net_arch"],
                  "noise": None if noise is None else [type(noise).__name__, noise._sigma.tolist()],
                  **{k: getattr(model, k) for k in ("buffer_size", "learning_starts", "gradient_steps",
                                                     "n_steps", "batch_size", "n_epochs", "ent_coef",
                                                     "gae_lambda") if hasattr(model, k)}}
    if algo == "ppo":
        seen[algo]["clip_range"] = model.clip_range(1.0)
print(json.dumps(seen))
"""


def test_rl_zoo3_builds_td3_and_ppo_from_the_files(tmp_path):
    pytest.importorskip("rl_zoo3")
    files = [str(hp.hyperparameter_file(a)) for a in ("td3", "ppo")]
    argv = [sys.executable, "-c", BUILD, str(tmp_path), *files]
    done = subprocess.run(argv, cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    seen = json.loads(done.stdout.strip().splitlines()[-1])
    for algo, built in seen.items():
        entry = zoo_entry(algo)
        assert built["saved"] == {**entry, "policy_kwargs": built["saved"]["policy_kwargs"]}
        assert (built["n_envs"], built["n_timesteps"]) == (entry["n_envs"], entry["n_timesteps"])
        assert (built["learning_rate"], built["gamma"]) == (entry["learning_rate"], entry["gamma"])
        assert built["net_arch"] == entry["policy_kwargs"]["net_arch"]
    td3, ppo = seen["td3"], seen["ppo"]
    assert td3["noise"] == ["NormalActionNoise", [zoo_entry("td3")["noise_std"]]]
    assert td3["noise"][1] == [0.1]
    assert (td3["buffer_size"], td3["learning_starts"], td3["gradient_steps"]) == (200_000, 5000, 2)
    assert (ppo["n_steps"], ppo["batch_size"], ppo["n_epochs"]) == (256, 512, 10)
    assert (ppo["clip_range"], ppo["ent_coef"], ppo["gae_lambda"], ppo["noise"]) == (0.2, 0.0, 0.95, None)
