"""Property-based: whatever keywords and actions a user passes, the env either refuses
them with a ValueError that names what is allowed, or gives finite observations inside
its observation space and finite rewards (issue 9)."""

import warnings

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rip_gym.envs.env import RotaryInvertedPendulumEnv
from rip_gym.model.params import PRESETS, PendulumParams
from rip_gym.sim.simulator import REWARD_WEIGHTS

JUNK = st.one_of(
    st.none(),
    st.booleans(),
    st.text(max_size=3),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-(10**400), 10**400),
    st.lists(st.floats(-1, 1), max_size=2),
    st.complex_numbers(max_magnitude=2),
)


def _floats(lo, hi):
    return st.floats(lo, hi, allow_nan=False)


FIELDS = list(PendulumParams.field_names())
KEYWORDS = {
    "params": (
        st.one_of(
            st.sampled_from([None, *PRESETS, "nope"]),
            st.dictionaries(st.sampled_from(FIELDS), _floats(-0.01, 0.3), max_size=2),
        )
    ),
    "dt": (_floats(1e-4, 0.03)),
    "substeps": (st.integers(-1, 6)),
    "torque_limit": (_floats(0.0, 50.0)),
    "encoder_counts": (st.one_of(st.none(), st.integers(0, 4096), st.tuples(st.integers(1, 64), st.none()))),
    "velocity_estimator": (st.sampled_from(["washout", "euler", "exact", "kalman"])),
    "washout_cutoff": (_floats(0.0, 1e3)),
    "angle_noise": (_floats(0.0, 4.0)),
    "velocity_noise": (_floats(0.0, 1e3)),
    "randomize": (
        st.one_of(
            st.none(),
            _floats(0.0, 0.15),
            st.dictionaries(st.sampled_from(FIELDS), _floats(0, 0.5), max_size=2),
        )
    ),
    "obs_mode": (st.sampled_from(["trig", "angles", "pixels"])),
    "reward_weights": (
        st.dictionaries(st.sampled_from([*REWARD_WEIGHTS, "speed"]), _floats(-10, 10), max_size=2)
    ),
    "arm_limit": (st.one_of(st.none(), _floats(0.0, 10.0))),
    "torque_bias": (_floats(-1e3, 1e3)),
    "torque_noise": (_floats(0.0, 10.0)),
    "max_episode_steps": (st.one_of(st.none(), st.integers(0, 5))),
}


@st.composite
def env_keywords(draw):
    """Plausible values (some still out of range) for some keywords, and at times junk for one."""
    kwargs = draw(st.fixed_dictionaries({}, optional=KEYWORDS))
    if draw(st.booleans()):
        kwargs[draw(st.sampled_from(list(KEYWORDS)))] = draw(JUNK)
    return kwargs


ACTIONS = st.one_of(
    _floats(-3, 3),
    st.floats(allow_nan=True, allow_infinity=True),
    st.builds(
        lambda v, dtype: np.array([v], dtype=dtype),
        _floats(-2, 2),
        st.sampled_from([np.float32, np.float64, np.int8]),
    ),
    st.builds(np.array, st.lists(_floats(-2, 2), max_size=2)),
    JUNK,
)


def _assert_names_what_is_allowed(err, names):
    msg = str(err)
    assert any(name in msg for name in names), msg
    assert "allowed" in msg or "must be" in msg, msg


def _assert_observation(env, obs):
    assert np.all(np.isfinite(obs)) and env.observation_space.contains(obs), obs


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(kwargs=env_keywords(), actions=st.lists(ACTIONS, max_size=8), seed=st.integers(0, 2**32 - 1))
def test_any_keywords_and_actions_give_observations_in_the_space_or_a_value_error(kwargs, actions, seed):
    try:
        env = RotaryInvertedPendulumEnv(**kwargs)
    except ValueError as err:
        _assert_names_what_is_allowed(err, kwargs)
        return
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a runaway warns; that it ends the episode is checked below
        try:
            obs, _ = env.reset(seed=seed)
        except ValueError as err:  # a randomized draw that is not physical
            _assert_names_what_is_allowed(err, ["randomize"])
            return
        _assert_observation(env, obs)
        for action in actions:
            try:
                obs, reward, terminated, truncated, info = env.step(action)
            except ValueError as err:
                _assert_names_what_is_allowed(err, ["action"])
                continue
            _assert_observation(env, obs)
            assert np.isfinite(reward) and np.all(np.isfinite(info["state"]))
            if terminated or truncated:
                _assert_observation(env, env.reset()[0])
