"""Layer 1: rip-gym: the rotary inverted (Furuta) pendulum of Jung & Wen (2003) as a Gymnasium benchmark.

``import rip_gym`` registers ``RotaryInvertedPendulum-v1`` (single env) with its native
vector env, so ``gym.make("RotaryInvertedPendulum-v1")`` and
``gym.make_vec("RotaryInvertedPendulum-v1", num_envs=N)`` work; without the import,
``gym.make("rip_gym:RotaryInvertedPendulum-v1")`` imports it.

``RotaryInvertedPendulumRig-v1`` is a real rig (or the emulated one) behind the same spaces:
``gym.make("RotaryInvertedPendulumRig-v1", device="socket://127.0.0.1:5555")``
([`rip_gym.rig.env.RigEnv`][]).

``RotaryInvertedPendulum-v0`` is the same env with the settings before the calibration
study (``experiments.calibrate``): a washout cutoff of 100 rad/s instead of 200, so that
results measured on it stay reproducible.

``RotaryInvertedPendulumQube-v0`` is Quanser's QUBE-Servo 2: its preset, its voltage drive and
its 2048-count encoders (`QUBE_SETTINGS`, the keywords that give it on any env or ``--env``).
"""

from gymnasium.envs.registration import register, registry

from rip_gym.model.params import PRESETS, PendulumParams, get_params

__all__ = [
    "ENV_ID",
    "ENV_VERSIONS",
    "QUBE_ENV_ID",
    "QUBE_SETTINGS",
    "RIG_ENV_ID",
    "PRESETS",
    "PendulumParams",
    "get_params",
]
__version__ = "0.1.0"

ENV_ID = "RotaryInvertedPendulum-v1"
#: Every registered version and its settings over the env's defaults.
ENV_VERSIONS = {ENV_ID: {}, "RotaryInvertedPendulum-v0": {"washout_cutoff": 100.0}}

#: Quanser's QUBE-Servo 2, the rig's settings over the env's defaults.
QUBE_ENV_ID = "RotaryInvertedPendulumQube-v0"
QUBE_SETTINGS = {"params": "qube-servo-2", "motor": "qube-servo-2", "encoder_counts": 2048}

#: A real rig (or the emulated one) behind the same spaces, sensing and reward: ``device=URL``.
RIG_ENV_ID = "RotaryInvertedPendulumRig-v1"

for _id, _kwargs in {**ENV_VERSIONS, QUBE_ENV_ID: QUBE_SETTINGS}.items():
    if _id not in registry:
        register(
            id=_id,
            entry_point="rip_gym.envs.env:RotaryInvertedPendulumEnv",
            vector_entry_point="rip_gym.envs.vector:RotaryInvertedPendulumVectorEnv",
            max_episode_steps=1000,
            kwargs=dict(_kwargs),  # the registry's own copy: a caller's edit of ours changes no env
        )
if RIG_ENV_ID not in registry:
    # nondeterministic: a rig's step is not a function of the seed (check_env knows then)
    register(
        id=RIG_ENV_ID, entry_point="rip_gym.rig.env:RigEnv", max_episode_steps=1000, nondeterministic=True
    )
