"""What the environments guarantee (issue 9): settings and actions are checked once, by
one rule, and refused with a ValueError that names what is allowed; a refused step changes
nothing; the vector envs follow the single env and Gymnasium's conventions; every env
copies and pickles; no setting lets a NaN or a runaway state reach an observation."""

import math

import gymnasium as gym
import numpy as np
import pytest

import rip_gym
from rip_gym.envs.env import RotaryInvertedPendulumEnv
from rip_gym.envs.vector import RotaryInvertedPendulumVectorEnv
from rip_gym.model.params import PRESETS, PendulumParams

ID = rip_gym.ENV_ID


# ---------------------------------------------------------- construction (item 5)


def test_the_env_class_itself_takes_max_episode_steps():
    env = RotaryInvertedPendulumEnv(max_episode_steps=5)
    env.reset(seed=0)
    assert [env.step(0.0)[3] for _ in range(5)] == [False] * 4 + [True]
    env.reset()
    assert not env.step(0.0)[3]
    for bad in (0, 2.5, True, "5"):
        with pytest.raises(ValueError, match="max_episode_steps must be an integer"):
            RotaryInvertedPendulumEnv(max_episode_steps=bad)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"obs_mode": ["trig"]}, r"obs_mode.*allowed"),
        ({"velocity_estimator": {"washout": 1}}, r"velocity_estimator.*allowed"),
        ({"render_mode": ["rgb_array"]}, r"render_mode.*allowed"),
        ({"params": 5}, r"params.*preset name"),
        ({"params": {"preset": 5}}, r"params.*preset name"),
        ({"params": {1: 0.1}}, r"params.*allowed"),
        ({"reward_weights": "upright"}, r"reward_weights.*mapping.*allowed"),
        ({"reward_weights": {"torque": True}}, r"reward_weights\['torque'\].*real number"),
        ({"params": {"m1": "0.1"}}, r"params.*m1='0.1'.*real number"),
        ({"params": {"m1": True}}, r"params.*m1=True.*real number"),
        ({"dt": "0.01"}, r"dt must be a real number"),
        ({"torque_limit": True}, r"torque_limit must be a real number"),
        ({"angle_noise": 10**400}, r"angle_noise must be a real number.*finite"),
        ({"encoder_counts": True}, r"encoder_counts must be an integer"),
        ({"randomize": "0.1"}, r"randomize must be None, a relative spread"),
        ({"randomize": {1: 0.1}}, r"randomize names unknown.*allowed"),
        ({"params": {"lc2": 1000.0}}, r"params.*lc2=1000 must be <= l2=0.162"),
        ({"params": {"lc1": 0.2}}, r"params.*lc1=0.2 must be <= l1=0.169"),
        ({"params": {"I33_1": 1.0}}, r"params.*I33_1=1 must be <= m1\*l1\*\*2"),
        ({"params": {"l2": 0.04}}, r"params.*lc2=0.0511 must be <= l2=0.04"),
        ({"randomize": 0.2}, r"randomize can draw impossible links.*lc1.*allowed: smaller spreads"),
    ],
)
def test_every_refused_setting_is_a_value_error_naming_the_keyword(kwargs, match):
    with pytest.raises(ValueError, match=match):
        RotaryInvertedPendulumEnv(**kwargs)
    with pytest.raises(ValueError, match=match):
        RotaryInvertedPendulumVectorEnv(2, **kwargs)


def test_numbers_are_real_numbers_everywhere_numpy_scalars_included():
    env = RotaryInvertedPendulumEnv(dt=np.float32(0.004), substeps=np.int64(2), params={"m1": np.float32(0.1)})
    assert env.dt == pytest.approx(0.004) and type(env.dt) is float
    assert env.params.m1 == pytest.approx(0.1) and type(env.params.m1) is float
    assert PendulumParams(m1=np.int64(1)).m1 == 1.0 and type(PendulumParams(m1=np.int64(1)).m1) is float
    with pytest.raises(ValueError, match="m1"):
        PendulumParams(m1="0.1")
    for bad in ({"autoreset_mode": ["NextStep"]}, {"max_episode_steps": 2.0}, {"num_envs": np.bool_(True)}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            RotaryInvertedPendulumVectorEnv(**({"num_envs": 2} | bad))


def test_geometry_of_the_presets_and_of_randomized_envs_is_possible():
    for p in PRESETS.values():
        assert 0 < p.lc1 <= p.l1 and 0 < p.lc2 <= p.l2
        assert p.I33_1 <= p.m1 * p.l1**2
        assert max(p.I11_2, p.I22_2, p.I33_2) <= p.m2 * p.l2**2
    assert PRESETS["default"].replace(lc2=0.162).lc2 == 0.162  # the bound itself is allowed
    env = RotaryInvertedPendulumEnv(randomize=0.1)
    for seed in range(20):
        env.reset(seed=seed)  # every draw inside the box is a possible link
