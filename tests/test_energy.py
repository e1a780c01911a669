"""The energy-based swing-up: its energy, the sign logic of the pumping, and the hybrid."""

import json

import gymnasium as gym
import numpy as np
import pytest

import rip_gym  # noqa: F401  (registers the env)
from rip_gym.cli.main import main
from rip_gym.model.angles import wrap
from rip_gym.model.dynamics import energy, mass_matrix
from rip_gym.model.params import get_params
from rip_gym.policies import HybridPolicy, make_policy
from rip_gym.model.dynamics import pendulum_energy, pumping_direction
from rip_gym.policies.energy import EnergySwingUp

P = get_params()
MGL = P.m2 * P.g * P.lc2
UP, DOWN = np.pi / 2, -np.pi / 2


@pytest.fixture
def env():
    env = gym.make("RotaryInvertedPendulum-v1")
    yield env
    env.close()


def test_energy_is_zero_upright_and_minus_two_mgl_hanging():
    assert pendulum_energy(UP, 0.0, P) == pytest.approx(0.0, abs=1e-15)
    assert pendulum_energy(DOWN, 0.0, P) == pytest.approx(-2 * MGL)
    assert pendulum_energy(UP - 2 * np.pi, 0.0, P) == pytest.approx(0.0, abs=1e-15)  # windings


def test_energy_is_the_models_with_the_arm_at_rest():
    # dynamics.energy has its zero at the horizontal; ours at the top, MGL higher.
    for th2, w2 in [(0.3, 2.0), (-2.0, -7.0), (UP, 12.0)]:
        assert pendulum_energy(th2, w2, P) == pytest.approx(energy([0.0, th2, 0.0, w2], P) - MGL)


def _acceleration(state, u):
    """θ̈ from M θ̈ = B u − C θ̇ − F − G, with C from the Hamiltonian form (dynamics.rhs)."""
    th2, w = state[1], np.asarray(state[2:])
    M = mass_matrix(th2, P)
    h = 1e-6
    dM = (mass_matrix(th2 + h, P) - mass_matrix(th2 - h, P)) / (2 * h)
    # ṗ = (u − Fv1 θ̇1, ½ θ̇ᵀ ∂M θ̇ − MGL cos θ2 − Fv2 θ̇2) and ṗ = M θ̈ + Ṁ θ̇.
    pdot = np.array([u - P.Fv1 * w[0], 0.5 * w @ dM @ w - MGL * np.cos(th2) - P.Fv2 * w[1]])
    return np.linalg.solve(M, pdot - dM * w[1] @ w)


@pytest.mark.parametrize("state", [(0.0, -1.2, 3.0, 5.0), (1.0, 2.5, -8.0, 2.0), (0.0, 0.4, 0.0, -9.0)])
def test_energy_rate_is_the_documented_power(state):
    """dE/dt = b θ̈1 θ̇2 sin θ2 + ½ ∂m11/∂θ2 θ̇1² θ̇2 − Fv2 θ̇2², b = m2 l1 lc2."""
    _, th2, w1, w2 = state
    a1, a2 = _acceleration(state, u=0.2)
    m22 = P.m2 * P.lc2**2 + P.I11_2
    direct = m22 * w2 * a2 + MGL * np.cos(th2) * w2
    h = 1e-6
    dm11 = (mass_matrix(th2 + h, P)[0, 0] - mass_matrix(th2 - h, P)[0, 0]) / (2 * h)
    b = P.m2 * P.l1 * P.lc2
    documented = b * a1 * w2 * np.sin(th2) + 0.5 * dm11 * w1**2 * w2 - P.Fv2 * w2**2
    assert documented == pytest.approx(direct, rel=1e-6)


@pytest.mark.parametrize(
    "th2, w2, expected",
    [
        (0.5, 1.0, 1.0),
        (0.5, -1.0, -1.0),
        (-0.5, 1.0, -1.0),
        (-0.5, -1.0, 1.0),
        (DOWN, 0.0, 1.0),
        (0.0, 3.0, 1.0),
    ],
)
def test_pumping_direction_is_the_sign_of_rate_times_sine(th2, w2, expected):
    assert pumping_direction(th2, w2) == expected


def test_below_the_top_energy_the_torque_pumps_and_above_it_brakes(env):
    policy = EnergySwingUp(env)
    # Below the pendulum's horizontal, swinging: E < 0, so u follows sgn(θ̇2 sin θ2).
    for w2 in (4.0, -4.0):
        u = policy.act(np.array([0.0, -1.0, 0.0, w2]))
        assert np.sign(u) == pumping_direction(-1.0, w2) and abs(u) == pytest.approx(0.45)
    # Too fast through the top (E > 0): the opposite sign, braking.
    for w2 in (10.0, -10.0):
        assert np.sign(policy.act(np.array([0.0, 1.0, 0.0, w2]))) == -pumping_direction(1.0, w2)


def test_hanging_at_rest_is_kicked_and_upright_at_rest_is_left(env):
    policy = EnergySwingUp(env)
    assert policy.act(np.array([0.0, DOWN, 0.0, 0.0])) == pytest.approx(0.45)
    assert policy.act(np.array([0.0, UP, 0.0, 0.0])) == pytest.approx(0.0, abs=1e-12)


def test_torque_is_saturated_and_linear_near_the_top(env):
    policy = EnergySwingUp(env, gain=100.0, saturation=0.3)
    assert abs(policy.act(np.array([0.0, DOWN, 0.0, 1.0]))) == pytest.approx(0.3)
    th2, w2 = UP - 0.2, 1.0  # E = −0.38 mJ: inside the linear zone, u_max/k = 3 mJ
    expected = 100.0 * -pendulum_energy(th2, w2, P) * pumping_direction(th2, w2)
    assert policy.act(np.array([0.0, th2, 0.0, w2])) == pytest.approx(expected)


def test_arm_damping_opposes_the_arm(env):
    policy = EnergySwingUp(env, arm_damping=0.01)
    assert policy.act(np.array([0.0, UP, 5.0, 0.0])) == pytest.approx(-0.05)


@pytest.mark.parametrize(
    "kwargs", [{"gain": 0.0}, {"gain": float("nan")}, {"arm_damping": -1.0}, {"saturation": 0.0}]
)
def test_bad_gains_raise(env, kwargs):
    with pytest.raises(ValueError):
        EnergySwingUp(env, **kwargs)


def test_arm_travel_adds_a_critically_damped_spring_full_torque_at_the_travel(env):
    policy = EnergySwingUp(env, arm_travel=1.5)
    th1, w1 = 0.4, -2.0
    c = 0.45 / 1.5
    d = 2 * np.sqrt(c * mass_matrix(DOWN, P)[0, 0])  # the arm's inertia, the pendulum hanging
    # upright at rest: E = E_up, so the pumping adds nothing and the arm term is the torque
    assert policy.act(np.array([th1, UP, w1, 0.0])) == pytest.approx(-c * th1 - d * w1)
    assert policy.act(np.array([1.5, UP, 0.0, 0.0])) == pytest.approx(-0.45)
    assert EnergySwingUp(env).act(np.array([th1, UP, w1, 0.0])) == 0.0


def largest_arm_angle_and_swing_up(policy, seed, steps=600):
    """max |θ1| (rad) over `steps` steps of the default env from `seed`, and whether it ends upright."""
    env = gym.make("RotaryInvertedPendulum-v1")
    obs, info = env.reset(seed=seed)
    largest = 0.0
    for k in range(steps):
        action, _ = policy.predict(obs, episode_start=np.array([k == 0]))
        obs, *_, info = env.step(action)
        largest = max(largest, abs(info["state"][0]))
    env.close()
    return largest, abs(wrap(info["state"][1] - UP)) < 0.2


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_arm_travel_keeps_the_arm_within_it_and_still_swings_up(env, seed):
    free, up = largest_arm_angle_and_swing_up(make_policy("energy", env), seed)
    assert free > 1.5 and up  # the free arm goes beyond the travel asked for below
    held, up = largest_arm_angle_and_swing_up(make_policy("energy", env, arm_travel=1.5), seed)
    assert held < 1.5 and up


@pytest.mark.parametrize("travel", [-1.0, 0.0, float("nan"), float("inf"), 4.0, "1.5"])
def test_bad_arm_travel_raises_naming_it(env, travel):
    with pytest.raises(ValueError, match=r"arm_travel must be .* > 0 and <= 3\.14159"):
        make_policy("energy", env, arm_travel=travel)


def test_the_energy_rises_from_hanging(env):
    """Alone (no balancer), the law takes E from −2 MGL to within 10 % of E_up."""
    policy = EnergySwingUp(env)
    obs, info = env.reset(seed=0)
    energies = []
    for _ in range(60):  # 0.3 s
        action, _ = policy.predict(obs)
        obs, *_, info = env.step(action)
        energies.append(pendulum_energy(info["state"][1], info["state"][3], P))
    assert energies[13] > energies[0] + 0.5 * MGL  # the 70 ms full-torque kick
    assert max(energies) > -0.1 * 2 * MGL


def test_registry_energy_is_the_hybrid(env):
    policy = make_policy("energy", env, swing_up={"gain": 50.0})
    assert isinstance(policy, HybridPolicy) and isinstance(policy.swing_up, EnergySwingUp)
    assert policy.swing_up.gain == 50.0


def test_cli_evaluate_energy_swings_up_every_episode(tmp_path, capsys):
    out = tmp_path / "energy.json"
    assert main(["evaluate", "energy", "--seeds", "5", "--json", str(out)]) == 0
    assert "5/5 (100%)" in capsys.readouterr().out
    report = json.loads(out.read_text())
    assert all(e["swung_up"] and e["swing_up_time"] < 1.0 for e in report["episodes"])


def test_a_hybrid_that_cannot_be_told_the_travel_refuses_it(env):
    from rip_gym.policies.base import ZeroPolicy
    from rip_gym.policies.hybrid import make_hybrid

    with pytest.raises(ValueError, match="cannot be told the arm's travel"):
        make_hybrid(ZeroPolicy)(env, arm_travel=1.5)
