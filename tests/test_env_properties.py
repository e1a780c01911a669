"""Property-based: whatever keywords and actions a user passes, the env either refuses
them with a ValueError that names what is allowed, or gives finite observations inside
its observation space and finite rewards (issue 9)."""

import warnings

import numpy as np
import pytest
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


def _made(kwargs, names):
    """The env of `kwargs`, or None if it refuses them with a ValueError naming one of `names`."""
    try:
        return RotaryInvertedPendulumEnv(**kwargs)
    except ValueError as err:
        _assert_names_what_is_allowed(err, names)
        return None


def _assert_step_is_finite(env, action):
    """A step whose observation is finite and in the space, whose reward and state are
    finite, and after which a reset that ends the episode is too."""
    obs, reward, terminated, truncated, info = env.step(action)
    _assert_observation(env, obs)
    assert np.isfinite(reward) and np.all(np.isfinite(info["state"])), reward
    if terminated or truncated:
        _assert_observation(env, env.reset()[0])


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(kwargs=env_keywords(), actions=st.lists(ACTIONS, max_size=8), seed=st.integers(0, 2**32 - 1))
def test_any_keywords_and_actions_give_observations_in_the_space_or_a_value_error(kwargs, actions, seed):
    env = _made(kwargs, kwargs)
    if env is None:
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
                _assert_step_is_finite(env, action)
            except ValueError as err:
                _assert_names_what_is_allowed(err, ["action"])


# Issue 16: huge parameters and counts raised OverflowError or LinAlgError, huge reward
# weights gave NaN rewards. Every numeric keyword, reward weight and plant parameter, at
# every extreme of float64 (and ints beyond int64), alone: a ValueError naming it, or an
# env whose observations are finite and in the space, and whose rewards are finite.
TINY_TO_HUGE = [5e-324, 1e-300, 1e-13, 1e-9, 1e12, 1e13, 1e200, 1e300, 1.7976931348623157e308]
EXTREME_FLOATS = [0.0, *TINY_TO_HUGE, *(-v for v in TINY_TO_HUGE)]
EXTREME_INTS = [0, -1, 2**63 - 1, 2**63, 10**20, 10**400, -(10**400)]
NUMERIC = {
    "dt": EXTREME_FLOATS,
    "substeps": [0, -1, 2**63, 10**20, 10**400],  # a valid huge one would step for years
    "torque_limit": EXTREME_FLOATS,
    "encoder_counts": EXTREME_INTS + [(1, 2**63 - 1), (2**63, 1)],
    "washout_cutoff": EXTREME_FLOATS,
    "angle_noise": EXTREME_FLOATS,
    "velocity_noise": EXTREME_FLOATS,
    "randomize": EXTREME_FLOATS,
    "arm_limit": EXTREME_FLOATS,
    "torque_bias": EXTREME_FLOATS,
    "torque_noise": EXTREME_FLOATS,
    "max_episode_steps": EXTREME_INTS,
    **{f"reward_weights.{n}": EXTREME_FLOATS for n in REWARD_WEIGHTS},
    **{f"params.{n}": EXTREME_FLOATS for n in FIELDS},
}


def _keywords(name, value):
    if "." not in name:
        return {name: value}
    keyword, key = name.split(".")
    return {keyword: {key: value}}


def _refused_or_finite(kwargs, names):
    """Either the env refuses `kwargs` with a ValueError naming one of `names`, or its
    observations are finite and in the space, and its rewards finite."""
    env = _made(kwargs, names)
    if env is None:
        return
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a runaway warns
        obs, _ = env.reset(seed=0)
        _assert_observation(env, obs)
        for action in (1.0, -1.0, 0.5):
            _assert_step_is_finite(env, action)


@pytest.mark.parametrize("name", list(NUMERIC))
def test_every_numeric_setting_at_the_extremes_of_float64_is_refused_or_gives_finite_steps(name):
    for value in NUMERIC[name]:
        _refused_or_finite(_keywords(name, value), name.split("."))


# Units of the parameters, as powers of (kg, m): the scaled sets stay possible links.
UNITS = {n: (1, 0) for n in ("m1", "m2")} | {n: (0, 1) for n in ("l1", "lc1", "l2", "lc2")}
UNITS |= {n: (1, 2) for n in FIELDS if n.startswith("I")}
EXPONENTS = st.floats(-12, 12)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(kg=EXPONENTS, m=EXPONENTS, g=EXPONENTS, friction=EXPONENTS)
def test_parameters_scaled_anywhere_in_their_range_are_refused_or_give_finite_steps(kg, m, g, friction):
    # The default rig in other units of mass and length, with other gravity and friction:
    # the parameters together at the ends of their range (beyond: refused).
    scale = {n: 10.0 ** (a * kg + b * m) for n, (a, b) in UNITS.items()}
    scale |= {"g": 10.0**g} | {n: 10.0**friction for n in FIELDS if n.startswith("F") or n == "Ks1"}
    params = {n: v * scale[n] for n, v in PRESETS["default"].as_dict().items()}
    _refused_or_finite({"params": params}, ["params"])
