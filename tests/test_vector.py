"""The native vector env and its stable-baselines3 adapter."""

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import rip_gym
from rip_gym.envs.env import RotaryInvertedPendulumEnv
from rip_gym.envs.sb3 import SB3VecEnv
from rip_gym.envs.vector import RotaryInvertedPendulumVectorEnv

ID = rip_gym.ENV_ID


def test_make_vec_uses_the_native_vector_env():
    envs = gym.make_vec(ID, num_envs=3)
    assert isinstance(envs.unwrapped, RotaryInvertedPendulumVectorEnv)
    assert envs.unwrapped.max_episode_steps == 1000
    assert envs.observation_space.shape == (3, 6) and envs.action_space.shape == (3, 1)
    assert envs.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP


@pytest.mark.parametrize("num_envs", [4, 300])  # 300 runs the multi-threaded kernel
@pytest.mark.parametrize("kwargs", [{}, {"randomize": 0.1, "angle_noise": 1e-3, "obs_mode": "angles"}])
def test_sub_env_i_is_the_single_env_seeded_with_seed_plus_i(num_envs, kwargs):
    envs = gym.make_vec(ID, num_envs=num_envs, **kwargs)
    actions = np.random.default_rng(1).uniform(-1, 1, (120, num_envs, 1))
    obs_v, info_v = envs.reset(seed=100)
    traj = [(obs_v, info_v["state"])]
    for a in actions:
        obs_v, r, term, trunc, info_v = envs.step(a)
        traj.append((obs_v, info_v["state"]))
    for i in (0, num_envs - 1):
        env = gym.make(ID, **kwargs)
        obs, info = env.reset(seed=100 + i)
        np.testing.assert_array_equal(obs, traj[0][0][i])
        for t, a in enumerate(actions, start=1):
            obs, _, _, _, info = env.step(a[i])
            np.testing.assert_array_equal(obs, traj[t][0][i])
            np.testing.assert_array_equal(info["state"], traj[t][1][i])


def test_next_step_autoreset_as_gymnasium_specifies():
    envs = gym.make_vec(ID, num_envs=2, max_episode_steps=5)
    envs.reset(seed=0)
    for step in range(1, 6):
        obs, reward, term, trunc, info = envs.step(np.ones((2, 1)))
    assert trunc.all() and not term.any()
    ended_state = info["state"].copy()
    obs, reward, term, trunc, info = envs.step(np.ones((2, 1)))
    np.testing.assert_array_equal(reward, 0.0)
    assert not trunc.any() and not term.any()
    assert np.all(np.abs(info["state"][:, 1] + np.pi / 2) <= 0.05)  # a fresh hanging start
    assert not np.allclose(info["state"], ended_state)
    for _ in range(4):
        *_, trunc, _ = envs.step(np.ones((2, 1)))
    assert not trunc.any()
    assert envs.step(np.ones((2, 1)))[3].all()


def test_same_step_autoreset_reports_the_final_observation():
    envs = RotaryInvertedPendulumVectorEnv(2, max_episode_steps=3, autoreset_mode="SameStep")
    envs.reset(seed=0)
    for _ in range(2):
        envs.step(np.zeros((2, 1)))
    obs, reward, term, trunc, info = envs.step(np.zeros((2, 1)))
    assert trunc.all() and info["_final_obs"].all()
    assert not np.array_equal(info["final_obs"], obs)
    assert not np.array_equal(info["final_info"]["state"], info["state"])  # info is the new start's


@pytest.mark.parametrize("mode", ["NextStep", "SameStep"])
def test_an_autoreset_starts_as_the_single_env_reset_after_its_episode_bit_for_bit(mode):
    # Issue 16: the tests above checked info["state"] after an autoreset, not the observation.
    kwargs = {"angle_noise": 1e-3, "velocity_noise": 0.05, "randomize": 0.05, "torque_noise": 0.01}
    envs = RotaryInvertedPendulumVectorEnv(2, max_episode_steps=3, autoreset_mode=mode, **kwargs)
    singles = [RotaryInvertedPendulumEnv(max_episode_steps=3, **kwargs) for _ in range(2)]
    envs.reset(seed=10)
    for i, env in enumerate(singles):
        env.reset(seed=10 + i)
    ended = [False, False]  # NextStep: the single env resets at the vector env's next step
    resets = 0
    for a in np.random.default_rng(0).uniform(-1, 1, (10, 2, 1)):
        obs_v, reward_v, _, _, info_v = envs.step(a)
        for i, env in enumerate(singles):
            if ended[i]:
                (obs, info), reward, ended[i] = env.reset(), 0.0, False
                resets += 1
            else:
                obs, reward, terminated, truncated, info = env.step(a[i])
                ended[i] = terminated or truncated
            if ended[i] and mode == "SameStep":
                np.testing.assert_array_equal(info_v["final_obs"][i], obs)
                (obs, info), ended[i] = env.reset(), False
                resets += 1
            np.testing.assert_array_equal(obs_v[i], obs)
            np.testing.assert_array_equal(info_v["state"][i], info["state"])
            assert reward_v[i] == reward
    assert resets >= 4


def test_reset_mask_and_per_env_state_options():
    envs = RotaryInvertedPendulumVectorEnv(3, encoder_counts=None, velocity_estimator="exact", obs_mode="angles")
    envs.reset(seed=0)
    envs.step(np.ones((3, 1)))
    states = np.array([[0.0, 0.1, 0.0, 0.0], [0.0, 0.2, 0.0, 0.0], [0.0, 0.3, 0.0, 0.0]])
    obs, _ = envs.reset(options={"state": states, "reset_mask": np.array([True, False, True])})
    np.testing.assert_allclose(obs[[0, 2], 1], [0.1, 0.3], atol=1e-7)
    assert obs[1, 1] != pytest.approx(0.2)


def test_vector_bad_input_raises():
    envs = RotaryInvertedPendulumVectorEnv(4)
    with pytest.raises(RuntimeError, match="reset"):
        envs.step(np.zeros((4, 1)))
    envs.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(4, 1\)"):
        envs.step(np.zeros((3, 1)))
    bad = np.zeros((4, 1))
    bad[2] = np.nan
    before = envs.sim.W.copy()
    with pytest.raises(ValueError, match="sub-environment 2"):
        envs.step(bad)
    np.testing.assert_array_equal(envs.sim.W, before)
    with pytest.raises(ValueError, match="a list of 4 of them"):
        envs.reset(seed=[1, 2])
    for kwargs, match in [({"max_episode_steps": 0}, "max_episode_steps"), ({"autoreset_mode": "x"}, "allowed")]:
        with pytest.raises(ValueError, match=match):
            RotaryInvertedPendulumVectorEnv(2, **kwargs)
    with pytest.raises(ValueError, match="num_envs"):
        RotaryInvertedPendulumVectorEnv(0)


def test_vector_render_gives_one_frame_per_sub_env():
    envs = RotaryInvertedPendulumVectorEnv(2, render_mode="rgb_array")
    envs.reset(seed=0)
    frames = envs.render()
    assert len(frames) == 2 and frames[0].dtype == np.uint8


def test_sb3_adapter_follows_the_vecenv_contract():
    venv = SB3VecEnv(3, max_episode_steps=4)
    venv.seed(7)
    obs = venv.reset()
    assert obs.shape == (3, 6) and obs.dtype == np.float32
    for _ in range(3):
        obs, rewards, dones, infos = venv.step(np.zeros((3, 1), np.float32))
        assert not dones.any() and [set(info) for info in infos] == [{"state", "torque", "TimeLimit.truncated"}] * 3
        assert not any(info["TimeLimit.truncated"] for info in infos)
    obs, rewards, dones, infos = venv.step(np.zeros((3, 1), np.float32))
    assert dones.all() and rewards.dtype == np.float32
    for i in range(3):
        assert infos[i]["TimeLimit.truncated"] is True
        assert infos[i]["terminal_observation"].shape == (6,)
        assert not np.array_equal(infos[i]["terminal_observation"], obs[i])
    venv.seed(7)
    again = venv.reset()
    first = SB3VecEnv(3, max_episode_steps=4)
    first.seed(7)
    np.testing.assert_array_equal(again, first.reset())
    assert venv.get_attr("dt") == [0.005] * 3 and venv.env_is_wrapped(gym.Wrapper) == [False] * 3


def test_sb3_adapter_is_dummy_vec_env_in_options_reset_infos_and_metadata():
    # Issue 16: set_options was ignored, reset_infos never filled, metadata had no render_fps.
    from stable_baselines3.common.vec_env import DummyVecEnv

    kwargs = {"max_episode_steps": 2, "dt": 0.004, "angle_noise": 1e-3}
    ours = SB3VecEnv(3, **kwargs)
    theirs = DummyVecEnv([lambda: gym.make(ID, **kwargs)] * 3)
    assert ours.metadata["render_fps"] == theirs.metadata["render_fps"] == 250
    actions = np.random.default_rng(0).uniform(-1, 1, (5, 3, 1)).astype(np.float32)
    for venv in (ours, theirs):
        venv.seed(4)
        venv.set_options([{}, {"state": [0.1, 0.2, 0.3, 0.4]}, {}])
    for resets in range(2):  # the second reset without options: they apply once
        np.testing.assert_array_equal(ours.reset(), theirs.reset())
        _assert_same_infos(ours.reset_infos, theirs.reset_infos)
        for a in actions:
            for x, y in zip(ours.step(a), theirs.step(a)):
                if isinstance(x, list):  # TimeLimit.truncated on every step, the terminal observations
                    _assert_same_infos(x, y)
                else:
                    np.testing.assert_array_equal(x, y)
            _assert_same_infos(ours.reset_infos, theirs.reset_infos)  # filled at each episode's end
    assert abs(ours.reset_infos[1]["state"][1] + np.pi / 2) <= 0.05  # a drawn start, not the option's
    for name in ("dt", "torque_limit"):
        assert ours.env_method("get_wrapper_attr", name) == theirs.env_method("get_wrapper_attr", name)
    assert ours.env_method("get_wrapper_attr", "dt", indices=[1]) == [0.004]


def _assert_same_infos(ours, theirs):
    for a, b in zip(ours, theirs, strict=True):
        assert set(a) == set(b)
        for key in a:
            np.testing.assert_array_equal(a[key], b[key], err_msg=key)


def test_sb3_trains_on_the_adapter():
    from stable_baselines3 import PPO

    venv = SB3VecEnv(4, max_episode_steps=50)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        model = PPO("MlpPolicy", venv, n_steps=32, batch_size=64, n_epochs=1, seed=0, device="cpu")
        model.learn(256)
    action, _ = model.predict(venv.reset(), deterministic=True)
    assert action.shape == (4, 1)
