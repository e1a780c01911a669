"""What the environments guarantee (issue 9): settings and actions are checked once, by
one rule, and refused with a ValueError that names what is allowed; a refused step changes
nothing; the vector envs follow the single env and Gymnasium's conventions; every env
copies and pickles; no setting lets a NaN or a runaway state reach an observation."""


import warnings

import gymnasium as gym
import numpy as np
import pytest

import rip_gym
from rip_gym.envs.common import RunawayWarning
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
    env = RotaryInvertedPendulumEnv(
        dt=np.float32(0.004), substeps=np.int64(2), params={"m1": np.float32(0.1)}
    )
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


# ---------------------------------------------------------------- actions (item 6)

torch = pytest.importorskip("torch")

REFUSED_ACTIONS = [
    "0.5",
    b"1",
    np.datetime64("2020-01-01"),
    np.timedelta64(1, "s"),
    True,
    np.bool_(False),
    np.array([True]),
    np.ma.masked_array([0.5], mask=[True]),
    np.ma.masked_array([0.5], mask=[False]),
    np.array([0.5], dtype=object),
    np.array([0.5 + 0.0j]),
    0.5 + 0.0j,
    np.complex128(0.5),
    ["0.5"],
    None,
    {"torque": 0.5},
    torch.tensor([0.5], requires_grad=True),
]


@pytest.mark.parametrize(
    "action", REFUSED_ACTIONS, ids=lambda a: type(a).__name__ + repr(getattr(a, "dtype", ""))
)
def test_only_real_numbers_are_actions_and_a_refused_one_changes_nothing(action):
    env = gym.make(ID, torque_noise=0.02, angle_noise=1e-3, velocity_noise=0.05)
    twin = gym.make(ID, torque_noise=0.02, angle_noise=1e-3, velocity_noise=0.05)
    env.reset(seed=4)
    twin.reset(seed=4)
    before = env.unwrapped.sim.W.copy()
    with pytest.raises(ValueError, match=r"action must be real numbers of shape \(1,\) or \(\).*\[-1, 1\]"):
        env.step(action)
    np.testing.assert_array_equal(env.unwrapped.sim.W, before)
    np.testing.assert_array_equal(env.step(0.3)[0], twin.step(0.3)[0])


@pytest.mark.parametrize("bad", [np.nan, np.inf, 10**400, -(10**400)], ids=["nan", "inf", "1e400", "-1e400"])
def test_a_non_finite_action_leaves_the_generator_as_it_was(bad):
    # Issue 9: the NaN was refused but the noise had been drawn, so the next
    # observation differed from a twin's by up to 3.45.
    kwargs = {"torque_noise": 0.05, "angle_noise": 1e-3, "velocity_noise": 0.1, "randomize": 0.05}
    env, twin = gym.make(ID, **kwargs), gym.make(ID, **kwargs)
    env.reset(seed=2)
    twin.reset(seed=2)
    with pytest.raises(ValueError, match="action must be finite"):
        env.step(np.array([bad]) if isinstance(bad, float) else bad)
    for _ in range(20):
        a, b = env.step(0.7), twin.step(0.7)
        np.testing.assert_array_equal(a[0], b[0])
        assert a[1] == b[1]
    venv = RotaryInvertedPendulumVectorEnv(300, torque_noise=0.05)  # the two-thread kernel
    vtwin = RotaryInvertedPendulumVectorEnv(300, torque_noise=0.05)
    venv.reset(seed=1)
    vtwin.reset(seed=1)
    actions = np.zeros((300, 1))
    actions[7] = np.nan
    with pytest.raises(ValueError, match="sub-environment 7"):
        venv.step(actions)
    np.testing.assert_array_equal(venv.step(np.zeros((300, 1)))[0], vtwin.step(np.zeros((300, 1)))[0])


def test_a_refused_start_state_leaves_the_generator_as_it_was():
    env, twin = gym.make(ID, randomize=0.05, angle_noise=1e-3), gym.make(ID, randomize=0.05, angle_noise=1e-3)
    env.reset(seed=3)
    twin.reset(seed=3)
    with pytest.raises(ValueError, match="options\\['state'\\]"):
        env.reset(options={"state": (0.0, np.nan, 0.0, 0.0)})
    np.testing.assert_array_equal(env.reset()[0], twin.reset()[0])


ACCEPTED = [
    (0.5, 0.5),
    (1, 1.0),
    (np.float32(0.5), 0.5),
    (np.float16(0.5), 0.5),
    (np.int64(-1), -1.0),
    (np.uint8(1), 1.0),
    (np.array(0.5), 0.5),
    (np.array([0.5], dtype=np.float32), 0.5),
    (np.array([2], dtype=np.int32), 1.0),  # saturates
    ([0.5], 0.5),
    (torch.tensor([0.5]), 0.5),
    (torch.tensor(0.5, dtype=torch.float64), 0.5),
    (torch.tensor([0.5], requires_grad=True).detach(), 0.5),
]


@pytest.mark.parametrize("action, value", ACCEPTED, ids=lambda a: type(a).__name__)
def test_real_number_actions_of_every_kind_are_the_same_action(action, value):
    env, ref = gym.make(ID), gym.make(ID)
    env.reset(seed=5)
    ref.reset(seed=5)
    np.testing.assert_array_equal(env.step(action)[0], ref.step(np.array([value], dtype=np.float32))[0])


def test_vector_actions_take_n_or_n_by_1_of_real_numbers():
    envs, ref = RotaryInvertedPendulumVectorEnv(3), RotaryInvertedPendulumVectorEnv(3)
    envs.reset(seed=0)
    ref.reset(seed=0)
    for action in (np.full(3, 0.5), [0.5, 0.5, 0.5], torch.full((3, 1), 0.5)):
        np.testing.assert_array_equal(envs.step(action)[0], ref.step(np.full((3, 1), 0.5))[0])
    for bad in (
        np.full(3, True),
        np.full((3, 1), "0.5"),
        np.full(3, 0.5 + 1j),
        torch.zeros((3, 1), requires_grad=True),
    ):
        with pytest.raises(ValueError, match=r"action must be real numbers of shape \(3, 1\) or \(3,\)"):
            envs.step(bad)


# ---------------------------------------------------- vector env = single env (item 2)

EVERY_OPTION = {
    "torque_noise": 0.01,
    "angle_noise": 1e-3,
    "velocity_noise": 0.05,
    "torque_bias": 0.01,
    "randomize": 0.05,
    "encoder_counts": 512,
    "arm_limit": 0.4,
}


@pytest.mark.parametrize("mode", ["NextStep", "SameStep"])
def test_native_vector_env_is_the_sync_vector_env_across_autoresets_bit_for_bit(mode):
    # Issue 9: with noise on, the observations parted at the first autoreset (noise
    # was drawn for sub-envs about to be reset). Episodes of 3 steps, and the arm
    # limit ends some earlier, so there are many autoresets of both kinds.
    native = gym.make_vec(
        ID,
        3,
        vectorization_mode="vector_entry_point",
        max_episode_steps=3,
        autoreset_mode=mode,
        **EVERY_OPTION,
    )
    sync = gym.make_vec(
        ID,
        3,
        vectorization_mode="sync",
        max_episode_steps=3,
        vector_kwargs={"autoreset_mode": gym.vector.AutoresetMode(mode)},
        **EVERY_OPTION,
    )
    a, b = native.reset(seed=0), sync.reset(seed=0)
    np.testing.assert_array_equal(a[0], b[0])
    actions = np.random.default_rng(0).uniform(-1, 1, (40, 3, 1))
    actions[::5] = 1.0  # the arm limit is reached now and then
    ends = 0
    for act in actions:
        a, b = native.step(act), sync.step(act)
        for x, y in zip(a[:4], b[:4]):
            np.testing.assert_array_equal(x, y)
        _assert_same_info(a[4], b[4])
        if mode == "SameStep" and (a[2] | a[3]).any():
            done = a[4]["_final_obs"]
            np.testing.assert_array_equal(done, b[4]["_final_obs"])
            np.testing.assert_array_equal(a[4]["final_obs"][done], np.stack(list(b[4]["final_obs"][done])))
        ends += int((a[2] | a[3]).sum())
    assert ends > 20 and np.asarray(a[2]).dtype == bool


def _assert_same_info(native, sync):
    """Infos equal key by key, masks included (item 7), final observations aside (an
    object array of rows in Gymnasium's sync env, compared by the caller)."""
    assert set(native) == set(sync)
    for key, value in native.items():
        if key == "final_obs":
            continue
        if isinstance(value, dict):
            _assert_same_info(value, sync[key])
        else:
            np.testing.assert_array_equal(value, sync[key], err_msg=key)


# ------------------------------------------------------- copying and pickling (item 4)


def _copies(obj):
    import copy
    import pickle

    import cloudpickle

    return [copy.deepcopy(obj), pickle.loads(pickle.dumps(obj)), cloudpickle.loads(cloudpickle.dumps(obj))]


def test_the_env_copies_and_pickles_in_every_state_and_copies_go_on_alike():
    # Issue 9: deepcopy failed after render() (the renderer kept pygame's modules).
    env = gym.make(ID, render_mode="rgb_array", torque_noise=0.02)
    fresh = _copies(env)  # before any reset
    first = env.reset(seed=0)[0]
    for copy_ in fresh:
        np.testing.assert_array_equal(copy_.reset(seed=0)[0], first)
    env.step(0.4)
    frame = env.render()
    copies = _copies(env)
    after = env.step(0.2)[0]
    for copy_ in copies:
        np.testing.assert_array_equal(copy_.render(), frame)  # a renderer made anew: the same pixels
        np.testing.assert_array_equal(copy_.step(0.2)[0], after)


@pytest.mark.parametrize("make", [lambda: _native(300), lambda: _sb3(300)], ids=["native", "sb3"])
def test_vector_envs_of_two_threads_copy_and_pickle_after_stepping(make):
    # Issue 9: from 256 sub-envs on, the thread pool made after the first step
    # stopped deepcopy and cloudpickle, of the native vector env and of SB3VecEnv.
    envs = make()
    envs.reset()
    zeros = np.zeros((300, 1), dtype=np.float32)
    envs.step(zeros)
    copies = _copies(envs)
    after = envs.step(zeros)[0]
    for copy_ in copies:
        np.testing.assert_array_equal(copy_.step(zeros)[0], after)
    _copies(copies[0])  # a copy that has stepped copies too


def _native(n):
    envs = RotaryInvertedPendulumVectorEnv(n, torque_noise=0.01)
    envs.reset(seed=0)
    return envs


def _sb3(n):
    from rip_gym.envs.sb3 import SB3VecEnv

    venv = SB3VecEnv(n, torque_noise=0.01)
    venv.seed(0)
    return venv


# ------------------------------------------------------------ vector conventions (item 7)


def test_native_vector_info_carries_the_masks_of_gymnasiums_convention():
    envs = RotaryInvertedPendulumVectorEnv(2, max_episode_steps=2, autoreset_mode="SameStep")
    _, info = envs.reset(seed=0)
    assert (
        set(info) == {"state", "_state", "torque", "_torque"}
        and info["_state"].all()
        and info["_torque"].all()
    )
    envs.step(np.zeros((2, 1)))
    info = envs.step(np.zeros((2, 1)))[4]
    assert info["_final_info"].all() and info["final_info"]["_state"].all()


def test_sb3_infos_hold_state_and_torque_the_last_steps_at_an_episode_end():
    from rip_gym.envs.sb3 import SB3VecEnv

    venv = SB3VecEnv(
        2, max_episode_steps=3, encoder_counts=None, velocity_estimator="exact", obs_mode="angles"
    )
    venv.seed(0)
    venv.reset()
    for t in range(3):
        obs, _, dones, infos = venv.step(np.full((2, 1), 0.5, np.float32))
        for i in range(2):
            assert infos[i]["torque"] == pytest.approx(0.225)
            seen = infos[i]["terminal_observation"] if dones[i] else obs[i]
            np.testing.assert_allclose(
                seen[1:], infos[i]["state"][1:], atol=1e-6
            )  # exact sensing: obs = state
    assert dones.all()


def test_sb3_env_method_and_set_attr_honour_indices():
    from rip_gym.envs.sb3 import SB3VecEnv

    venv = SB3VecEnv(3)
    venv.seed(0)
    venv.reset()
    before = venv.step(np.full((3, 1), 0.8, np.float32))[0]
    ((obs1, info1),) = venv.env_method("reset", seed=5, indices=[1])
    single_obs, single_info = gym.make(ID).reset(seed=5)
    np.testing.assert_array_equal(obs1, single_obs)
    np.testing.assert_array_equal(info1["state"], single_info["state"])
    after = venv.step(np.zeros((3, 1), np.float32))[0]
    ref = SB3VecEnv(3)
    ref.seed(0)
    ref.reset()
    ref.step(np.full((3, 1), 0.8, np.float32))
    np.testing.assert_array_equal(
        after[[0, 2]], ref.step(np.zeros((3, 1), np.float32))[0][[0, 2]]
    )  # only 1 was reset
    assert not np.array_equal(after[1], before[1])
    venv.set_attr("render_mode", None, indices=[0, 1, 2])
    for call in (
        lambda: venv.set_attr("render_mode", None, indices=[0]),
        lambda: venv.env_method("close", indices=[2]),
    ):
        with pytest.raises(ValueError, match=r"indices must be None or all of range\(3\).*allowed.*reset"):
            call()


# ------------------------------------------------- the RK4 substep and the guard (item 1)


@pytest.mark.parametrize(
    "kwargs, substeps",
    [
        ({"dt": 0.1, "substeps": 1}, 20),
        ({"dt": 0.046875, "substeps": 1, "params": {"Fv1": 0.005}}, 10),
        ({"dt": 0.2}, 39),
        ({"dt": 1}, 194),
        ({"dt": 0.005, "params": {"Fv2": 1.0}}, 47),  # a stiff pendulum bearing
    ],
)
def test_a_substep_beyond_the_rk4_bound_is_refused_naming_it(kwargs, substeps):
    # Issue 9: dt=0.1, substeps=1 gave a reward of -8.9e8 and then NaN observations.
    with pytest.raises(
        ValueError, match=rf"largest allowed, [0-9.e-]+ s.*allowed: substeps >= {substeps} for dt="
    ):
        gym.make(ID, **kwargs)
    gym.make(ID, **(kwargs | {"substeps": substeps}))  # and the number it names is enough


def test_the_default_and_the_papers_periods_stay_allowed():
    from rip_gym.sim.plant import max_substep

    assert max_substep(PRESETS["default"], 100.0) == pytest.approx(0.00516, abs=1e-5)
    assert max_substep(PRESETS["jung_wen_2003_printed"], 100.0) == pytest.approx(0.00487, abs=1e-5)
    for dt in (0.004, 0.005, 0.006, 0.01):
        gym.make(ID, dt=dt)
        gym.make(ID, dt=dt, params="jung_wen_2003_printed", substeps=3)
    with pytest.raises(ValueError, match=r"randomize can draw parameters that need an RK4 substep"):
        gym.make(ID, dt=0.01, randomize=0.1)


@pytest.mark.parametrize("params", [{}, {"Fv1": 0.11409}, {"Fv1": 0.0, "m2": 0.08}, {"Fv2": 0.01}])
def test_at_the_largest_substep_rk4_follows_a_fine_reference(params):
    # Accuracy, not only stability: one substep of h_max from states across the
    # speed range agrees with 64 substeps to 2% of the range in speed and 0.02 rad
    # (a substep moves up to 0.5 rad at the range's edge), and a 0.5 s
    # bang-bang swing (shorter than the chaos needs to part them) to 0.1 rad.
    from rip_gym.model.params import get_params
    from rip_gym.sim.plant import max_substep, simulate

    p = get_params(params | {"Fc1": 0.0})
    h = max_substep(p, 100.0)
    rng = np.random.default_rng(0)
    for _ in range(200):
        s = np.r_[0.0, rng.uniform(-np.pi, np.pi), rng.uniform(-100, 100, 2)]
        u = rng.uniform(-0.45, 0.45, 1)
        err = simulate(s, u, p, h, 1)[-1] - simulate(s, u, p, h, 64)[-1]
        assert np.abs(err[2:]).max() < 2.0 and np.abs(err[:2]).max() < 0.02
    u = 0.45 * np.sign(np.sin(np.arange(100) * h * 12.9))
    s0 = np.array([0.0, -np.pi / 2 + 0.3, 0.0, 0.0])
    np.testing.assert_allclose(simulate(s0, u, p, h, 1)[:, :2], simulate(s0, u, p, h, 64)[:, :2], atol=0.1)


@pytest.mark.parametrize(
    "kwargs", [{"params": {"Fv1": 0.0}, "torque_limit": 2.0}, {"torque_bias": 1e6}, {"torque_limit": 1e300}]
)
def test_a_runaway_step_is_not_taken_and_ends_the_episode(kwargs):
    env = gym.make(ID, **kwargs)
    env.reset(seed=0)
    with pytest.warns(RunawayWarning, match="ran away") as caught:
        for _ in range(3000):
            before = env.unwrapped.sim.W.copy()
            obs, reward, terminated, _, info = env.step(1.0)
            assert env.observation_space.contains(obs) and np.isfinite(reward)
            if terminated:
                break
            assert "runaway" not in info
    assert terminated and info["runaway"] is True
    assert "\x1b" not in str(caught[0].message)  # no terminal colours: stderr may be a log file
    np.testing.assert_array_equal(info["state"], before[0, 8:12])  # held where the step began
    assert np.abs(info["state"][2:]).max() <= 100.0


def _run_away(envs):
    """Step sub-env 0 at full torque, sub-env 1 at none, until one ends; the last step's info."""
    envs.reset(seed=0)
    for _ in range(200):
        obs, _, terminated, truncated, info = envs.step(np.array([[1.0], [0.0]]))
        assert np.all(np.isfinite(obs)) and envs.single_observation_space.contains(obs[0])
        if terminated.any():
            assert terminated.tolist() == [True, False]
            return info
        assert "runaway" not in info
    raise AssertionError("sub-env 0 did not run away")


@pytest.mark.filterwarnings("error")  # the vector env marks runaways in info; it does not warn
@pytest.mark.parametrize("mode", ["NextStep", "SameStep"])
def test_a_runaway_sub_env_ends_alone_in_the_vector_env_as_in_gymnasiums(mode):
    kwargs = {"params": {"Fv1": 0.0}, "torque_limit": 2.0}
    envs = RotaryInvertedPendulumVectorEnv(2, autoreset_mode=mode, **kwargs)
    info = _run_away(envs)
    marked = info["final_info"] if mode == "SameStep" else info
    assert marked["runaway"].tolist() == marked["_runaway"].tolist() == [True, False]
    if mode == "NextStep":
        assert "runaway" not in envs.step(np.zeros((2, 1)))[4]  # the reset step
    singles = gym.vector.SyncVectorEnv(
        [lambda: RotaryInvertedPendulumEnv(max_episode_steps=1000, **kwargs)] * 2, autoreset_mode=mode
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RunawayWarning)  # the single env's, for interactive users
        theirs = _run_away(singles)
    theirs = theirs["final_info"] if mode == "SameStep" else theirs
    for key in ("runaway", "_runaway"):
        np.testing.assert_array_equal(marked[key], theirs[key])


@pytest.mark.filterwarnings("error")
def test_sb3_vec_env_marks_the_runaway_sub_env_in_its_info():
    sb3 = pytest.importorskip("rip_gym.envs.sb3")
    envs = sb3.SB3VecEnv(2, params={"Fv1": 0.0}, torque_limit=2.0)
    envs.reset()
    for _ in range(200):
        _, _, dones, infos = envs.step(np.array([[1.0], [0.0]]))
        if dones.any():
            break
    assert dones.tolist() == [True, False] and infos[0]["runaway"] is True and "runaway" not in infos[1]


def test_start_states_outside_the_guards_ranges_are_refused():
    env = gym.make(ID)
    for state in ((0.0, 0.0, 101.0, 0.0), (2e8, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0, "1"), (np.nan, 0, 0, 0)):
        with pytest.raises(ValueError, match=r"options\['state'\].*within ±100 rad/s"):
            env.reset(seed=0, options={"state": state})


# --------------------------------- what Gymnasium's and SB3's checks found (issue 16, item 6)


def _spaces(env):
    if hasattr(env, "single_action_space"):
        single = [env.single_action_space, env.single_observation_space]
        return [*single, env.action_space, env.observation_space]
    return [env.action_space, env.observation_space]


@pytest.mark.parametrize(
    "make",
    [lambda: gym.make(ID).unwrapped, lambda: RotaryInvertedPendulumVectorEnv(2)],
    ids=["single", "vector"],
)
def test_every_env_has_spaces_of_its_own_so_seeding_one_seeds_no_other(make):
    # Issue 16: every env shared one action space, so seeding one env's seeded all.
    first, second = make(), make()
    for a, b in zip(_spaces(first), _spaces(second)):
        assert a is not b
        b.seed(1)
        before = b.sample()
        b.seed(1)
        a.seed(2)  # seeding and sampling one env's space ...
        a.sample()
        np.testing.assert_array_equal(b.sample(), before)  # ... leaves another's stream alone


def test_a_refused_seeded_reset_leaves_the_generator_as_it_was():
    # Issue 16: the options were checked after the generator had been reseeded.
    env, twin = gym.make(ID, angle_noise=1e-3), gym.make(ID, angle_noise=1e-3)
    env.reset(seed=3)
    twin.reset(seed=3)
    with pytest.raises(ValueError, match=r"options\['state'\]"):
        env.reset(seed=5, options={"state": [np.nan, 0, 0, 0]})
    with pytest.raises(ValueError, match="options must be None or a mapping"):
        env.reset(seed=5, options=[0.0])
    np.testing.assert_array_equal(env.reset()[0], twin.reset()[0])


@pytest.mark.parametrize("seed", [0.5, -1, True, "1", np.float64(2.0), np.timedelta64(1, "s")], ids=repr)
def test_a_seed_is_a_non_negative_integer_in_the_single_and_the_vector_env(seed):
    # Issue 16: the single env raised Gymnasium's error.Error, the vector env a TypeError.
    single, vector = gym.make(ID), RotaryInvertedPendulumVectorEnv(2)
    for env, bad in ((single, seed), (vector, seed), (vector, [1, seed])):
        env.reset(seed=1)
        before = env.unwrapped.sim.W.copy()
        with pytest.raises(ValueError, match=r"seed must be None or an integer >= 0"):
            env.reset(seed=bad)
        np.testing.assert_array_equal(env.unwrapped.sim.W, before)
    np.testing.assert_array_equal(single.reset(seed=np.uint8(7))[0], gym.make(ID).reset(seed=7)[0])


def test_the_vector_env_refuses_options_that_are_not_a_mapping():
    envs = RotaryInvertedPendulumVectorEnv(2)
    with pytest.raises(ValueError, match=r"options must be None or a mapping.*'state', 'reset_mask'"):
        envs.reset(seed=0, options=[0.0])
    with pytest.raises(ValueError, match=r"options\['state'\] must be one \(4,\) start or 2 of them"):
        envs.reset(seed=0, options={"state": 0.5})


def test_reward_weights_are_bounded_so_that_every_reward_is_finite():
    # Issue 16: weights near 1e308 gave NaN and -inf rewards. At the bound, every term
    # at its largest and all of one sign: a start at the speed limit, whose steps run away
    # (and are not taken), gives the largest reward there is, finite.
    from rip_gym.sim.simulator import MAX_REWARD_WEIGHT as W

    weights = {"upright": -W, "arm_angle": W, "arm_velocity": W, "pendulum_velocity": W, "torque": W}
    env = gym.make(ID, reward_weights=weights, arm_limit=10.0)
    env.reset(seed=0, options={"state": (np.pi, np.pi / 2, 100.0, -100.0)})
    with pytest.warns(UserWarning, match="ran away"):
        reward = env.step(1.0)[1]
    assert np.isfinite(reward) and reward < -2e304
    for name in weights:
        for bad in (1.0001 * W, -1.0001 * W, 1e308):
            with pytest.raises(ValueError, match=rf"reward_weights\['{name}'\].*>= -1e\+300 and <= 1e\+300"):
                gym.make(ID, reward_weights={name: bad})


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"params": {"l1": 1e200}}, r"params.*l1=1e\+200 must be within ±1e\+12"),
        ({"params": {"m2": 1e300}}, r"params.*m2=1e\+300 must be within ±1e\+12"),
        ({"params": {"I23_2": -1e13}}, r"params.*I23_2=-1e\+13 must be within ±1e\+12"),
        ({"encoder_counts": 10**20}, r"encoder_counts must be an integer.*<= 9223372036854775807"),
        ({"encoder_counts": (1024, 2**63)}, r"encoder_counts must be an integer.*<= 9223372036854775807"),
        ({"substeps": 10**20}, r"substeps must be an integer.*<= 9223372036854775807"),
        ({"dt": 5e-324}, r"dt must be a real number.*>= 1e-09 and <= 1e\+06"),
        ({"randomize": {"m1": 0.5}, "params": {"m1": 1e12}}, r"randomize can draw.*m1=1.5e\+12 must be"),
    ],
)
def test_huge_and_tiny_settings_are_value_errors_naming_what_is_allowed(kwargs, match):
    # Issue 16: OverflowError, LinAlgError.
    with pytest.raises(ValueError, match=match):
        RotaryInvertedPendulumEnv(**kwargs)
