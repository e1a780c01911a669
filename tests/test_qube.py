"""Quanser's QUBE-Servo 2 (issue 31): the thin-rod preset, the voltage drive, and the env
cross-checked against two simulators nobody here wrote, gym-brt's and quanser_robots'.

The reference below is Quanser's model of the rotary pendulum as its Rotary Pendulum
Workbook writes it (gym-brt's simulator says it is "From Rotary Pendulum Workbook";
quanser_robots' ``model.pdf`` derives the same equations with α from hanging), written here
from those equations in the Lagrangian form, α = 0 upright, θ the arm:

    M(α) = [[Jr + mp Lr² + ¼ mp Lp² sin²α, −½ mp Lp Lr cos α],
            [−½ mp Lp Lr cos α,             Jp + ¼ mp Lp²     ]]
    M (θ̈, α̈) = (τ − Dr θ̇ − ½ mp Lp² sin α cos α θ̇ α̇ − ½ mp Lp Lr sin α α̇²,
                 −Dp α̇ + ¼ mp Lp² sin α cos α θ̇² + ½ mp Lp g sin α)

with Jr the arm's moment of inertia about the motor's axis (Quanser: mr Lr²/12) and Jp the
pendulum's about its centre (mp Lp²/12), and the motor's τ = k_t (V − k_m θ̇)/R_m. The peers
differ in their damping and in two signs (`PEERS`). The reference is integrated by
``solve_ivp`` (DOP853, rtol 1e-11) period by period under the held voltage, so that it is
the peer's model itself, not its integrator; the peers' own integrators are run on it too
(gym-brt's ``odeint`` over each period, quanser_robots' semi-implicit Euler at its rate), to
say how far from its own model each peer's simulator is.
"""

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from scipy.integrate import odeint, solve_ivp

import rip_gym
from rip_gym.envs.env import RotaryInvertedPendulumEnv
from rip_gym.estimation.kalman import quantization_std
from rip_gym.evaluation.episodes import run_episode
from rip_gym.evaluation.evaluate import upright_error
from rip_gym.model.dynamics import mass_matrix
from rip_gym.model.params import PRESETS, QUBE_SERVO_2, THIN_ROD_AXIAL, PendulumParams, get_params
from rip_gym.policies import LQRBalancer
from rip_gym.sim.actuator import MOTORS, back_emf_damping, motor_gain

QUBE = PRESETS["qube-servo-2"]
MOTOR = MOTORS["qube-servo-2"]
R_M, K_T, K_M = MOTOR["resistance"], MOTOR["torque_constant"], MOTOR["back_emf"]
SECONDS = 2.0

# ---------------------------------------------------------------- the preset


def test_the_preset_is_quansers_values_as_two_thin_rods():
    m1, l1, m2, l2 = (QUBE_SERVO_2[n] for n in ("m1", "l1", "m2", "l2"))
    assert (QUBE.Fv1, QUBE.Fv2, QUBE.Fc1, QUBE.Fc2) == (0.0015, 0.0005, 0.0, 0.0)
    for th2 in np.linspace(-np.pi, np.pi, 13):
        s, c = math.sin(th2), math.cos(th2)
        # A rod pivoted at an end has m l²/3 about the pivot; the pendulum turns about the
        # vertical axis by its transverse inertia as far as it leans out, by ~0 hanging.
        m11 = m1 * l1**2 / 3 + m2 * l1**2 + m2 * l2**2 / 3 * c * c + THIN_ROD_AXIAL * m2 * l2**2 / 12 * s * s
        expected = [[m11, -m2 * l1 * l2 / 2 * s], [-m2 * l1 * l2 / 2 * s, m2 * l2**2 / 3]]
        np.testing.assert_allclose(mass_matrix(th2, QUBE), expected, rtol=1e-14, atol=0)


def test_the_preset_differs_from_quansers_model_by_the_arms_and_the_pendulums_own_inertia():
    # Quanser's model (both peers') takes the arm's inertia about the axis as mr Lr²/12 and
    # leaves the pendulum's own inertia out of m11: ours has the arm's parallel-axis term
    # mr (Lr/2)² (1.7e-4 kg·m², 75 % more arm inertia hanging) and Jp cos²θ2 beside it.
    peer = PEERS["quanser_robots"]
    quanser, _, _ = peer_params(peer)
    jp = _inertias(peer)[1]
    for th2 in np.linspace(-np.pi, np.pi, 13):
        extra = peer["mr"] * peer["Lr"] ** 2 / 4 + jp * math.cos(th2) ** 2
        difference = mass_matrix(th2, QUBE) - mass_matrix(th2, quanser)
        np.testing.assert_allclose(difference, [[extra, 0.0], [0.0, 0.0]], rtol=1e-6, atol=1e-18)


def test_the_preset_is_listed_and_passes_validation():
    with pytest.raises(ValueError, match="qube-servo-2"):
        get_params("qube-servo-3")
    assert get_params("qube-servo-2") is QUBE
    assert PendulumParams(**QUBE.as_dict()) == QUBE  # validated on construction, geometry included


# ---------------------------------------------------------------- the voltage drive


def test_the_qube_env_is_one_line_with_the_preset_the_drive_and_2048_counts():
    sim = gym.make(rip_gym.QUBE_ENV_ID).unwrapped.sim
    assert sim.params is QUBE and sim.motor == MOTOR and sim.voltage_limit == 3.0
    assert tuple(sim.icfg[1:3]) == (2048, 2048)
    assert sim.torque_limit == pytest.approx(K_T * 3.0 / R_M, rel=1e-15)  # 0.015 N·m, stalled
    assert sim.plant_params.Fv1 == pytest.approx(QUBE.Fv1 + K_T * K_M / R_M, rel=1e-15)
    np.testing.assert_array_equal(sim.K[0], sim.plant_params.packed())


def test_the_default_env_has_no_motor_and_its_plant_as_before():
    sim = gym.make(rip_gym.ENV_ID).unwrapped.sim
    assert sim.motor is None and sim.voltage_limit is None and sim.torque_limit == 0.45
    np.testing.assert_array_equal(sim.K[0], PRESETS["default"].packed())


def test_the_arm_settles_at_the_speed_where_the_motors_torque_meets_the_damping():
    # k_t (V − k_m ω)/R_m = Fv1 ω at a steady arm speed (the pendulum then rides at rest).
    volts = 1.0
    env = gym.make(rip_gym.QUBE_ENV_ID, encoder_counts=None)
    env.reset(seed=0)
    for _ in range(2000):  # 10 s: the arm's time constant is 0.24 s, the pendulum's decay 0.5 s
        info = env.step(np.array([volts / 3.0]))[4]
    assert info["state"][2] == pytest.approx(K_T * volts / (K_T * K_M + QUBE.Fv1 * R_M), abs=1e-9)
    assert info["torque"] == pytest.approx(motor_gain(MOTOR) * volts, rel=1e-12)  # the voltage's part


def test_torque_lag_as_the_windings_time_constant_lags_the_voltages_torque():
    # With torque_lag = L_m/R_m the first period of a step gets the lag's mean torque.
    tau, volts, dt = 1.16e-3 / R_M, 2.0, 0.005
    env = gym.make(rip_gym.QUBE_ENV_ID, torque_lag=tau)
    env.reset(seed=0)
    info = env.step(np.array([volts / 3.0]))[4]
    lagged = motor_gain(MOTOR) * volts * (1 - tau / dt * (1 - math.exp(-dt / tau)))
    assert info["torque"] == pytest.approx(lagged, rel=1e-12)


@pytest.mark.parametrize(
    "bad, match",
    [
        ({"motor": "qube-3"}, r"unknown motor 'qube-3'; allowed: None, one of \['qube-servo-2'\]"),
        ({"motor": {"resistance": 8.4}}, r"exactly the keys \['resistance', 'torque_constant', 'back_emf'\]"),
        ({"motor": {**MOTOR, "back_emf": 0.0}}, r"motor\['back_emf'\]"),
        ({"motor": 8.4}, "motor must be None"),
        ({"voltage_limit": 3.0}, "voltage_limit=3.0 is the voltage drive's: give motor"),
        ({"motor": "qube-servo-2", "voltage_limit": -1.0}, r"voltage_limit \(V\)"),
        ({"motor": "qube-servo-2", "voltage_limit": math.inf}, r"voltage_limit \(V\)"),
        ({"motor": "qube-servo-2", "torque_limit": 0.1}, "allowed: voltage_limit"),
    ],
)
def test_bad_drive_keywords_are_refused_naming_what_is_allowed(bad, match):
    with pytest.raises(ValueError, match=match):
        gym.make(rip_gym.ENV_ID, **bad)


def test_gymnasium_and_sb3_checkers_pass_on_the_qube_without_warnings():
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(gym.make(rip_gym.QUBE_ENV_ID).unwrapped)
        check_env(gym.make(rip_gym.QUBE_ENV_ID, render_mode="rgb_array").unwrapped)
        sb3_check_env(gym.make(rip_gym.QUBE_ENV_ID), warn=True)


def test_the_balancer_on_the_qubes_plant_params_holds_it_from_20_starts_near_upright():
    # Issue 31 item 3, begun. sim.plant_params is the torque-driven model of the voltage drive:
    # an LQR on its upright linearization, R from the stall torque of 3 V (Bryson's rule at the
    # torque there is), holds the pendulum from within 0.2 rad (measured: 20 of 20, within
    # 2.2e-3 rad over the last second, under a count; from 0.3 rad 13 of 20 at 3 V, 20 at 10 V).
    env = gym.make(rip_gym.QUBE_ENV_ID, obs_mode="angles")
    sim = env.unwrapped.sim
    balancer = LQRBalancer(env, params=sim.plant_params, torque_max=sim.torque_limit,
                           angle_noise=quantization_std(2048))  # fmt: skip
    rng = np.random.default_rng(0)
    for seed in range(20):
        start = (0.0, math.pi / 2 + rng.uniform(-0.2, 0.2), rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5))
        result = run_episode(env, balancer, seed=seed, options={"state": start})
        assert len(result.states) == 1001 and upright_error(np.array(result.states))[-200:].max() < 0.01, seed


# ---------------------------------------------------------------- against two peers' simulators

# Quanser's model of the QUBE-Servo 2, as each peer parameterizes it. "alpha_upright": the
# pendulum's angle upright in the peer's frame; "drive": the sign of τ = ± k_t (V − k_m θ̇)/R_m
# in its frame. gym-brt's θ runs against the motor (its hardware reads θ = −encoder), and its
# simulator writes τ = −k_t (V − k_m θ̇)/R_m: a positive voltage turns θ negative, and the
# back-EMF's term, +(k_t k_m/R_m) θ̇, pushes the arm on instead of braking it (its net arm
# damping is Dr − k_t k_m/R_m = 6e-5 N·m·s/rad rather than Dr + k_t k_m/R_m = 4.8e-4).
# quanser_robots measures α from hanging and keeps Quanser's motor law; its damping is tuned
# down from Quanser's 0.0015 and 0.0005 (its comments say "original").
_QUANSER = {"mr": 0.095, "Lr": 0.085, "mp": 0.024, "Lp": 0.129, "g": 9.81}
PEERS = {
    "gym-brt": {**_QUANSER, "Dr": 0.00027, "Dp": 0.00005, "alpha_upright": 0.0, "drive": -1.0, "dt": 1 / 250},
    "quanser_robots": {**_QUANSER, "Dr": 5e-6, "Dp": 1e-6, "alpha_upright": math.pi, "drive": 1.0,
                       "dt": 1 / 500},  # fmt: skip
}


def _inertias(peer):
    """(Jr, Jp): Quanser's arm about the motor's axis and pendulum about its centre (kg·m²)."""
    return peer["mr"] * peer["Lr"] ** 2 / 12, peer["mp"] * peer["Lp"] ** 2 / 12


def reference_rhs(state, voltage, peer):
    """d/dt (θ, α, θ̇, α̇) of Quanser's model in the peer's frame (see the module docstring)."""
    th, al, thd, ald = state
    a = al - peer["alpha_upright"]  # the workbook's α, 0 upright
    jr, jp = _inertias(peer)
    mp, lp, lr = peer["mp"], peer["Lp"], peer["Lr"]
    s, c = math.sin(a), math.cos(a)
    m11 = jr + mp * lr**2 + 0.25 * mp * lp**2 * s * s
    m12 = -0.5 * mp * lp * lr * c
    m22 = jp + 0.25 * mp * lp**2
    tau = peer["drive"] * K_T * (voltage - K_M * thd) / R_M
    f1 = tau - peer["Dr"] * thd - 0.5 * mp * lp**2 * s * c * thd * ald - 0.5 * mp * lp * lr * s * ald * ald
    f2 = -peer["Dp"] * ald + 0.25 * mp * lp**2 * s * c * thd * thd + 0.5 * mp * lp * peer["g"] * s
    det = m11 * m22 - m12 * m12
    return np.array([thd, ald, (m22 * f1 - m12 * f2) / det, (m11 * f2 - m12 * f1) / det])


def reference(start, voltages, peer):
    """The exact trajectory (len(voltages) + 1, 4) of the peer's model, each voltage held a period."""
    out = [np.asarray(start, dtype=float)]
    for v in voltages:
        sol = solve_ivp(lambda t, x: reference_rhs(x, v, peer), (0.0, peer["dt"]), out[-1],
                        method="DOP853", rtol=1e-11, atol=1e-12)  # fmt: skip
        out.append(sol.y[:, -1])
    return np.array(out)


def peer_integrator(start, voltages, peer, name):
    """The trajectory as the peer's simulator integrates its model: gym-brt's odeint over each
    period (scipy's defaults), quanser_robots' semi-implicit Euler, one step a period."""
    out = [np.asarray(start, dtype=float)]
    for v in voltages:
        x = out[-1].copy()
        if name == "gym-brt":
            x = odeint(lambda y, t: reference_rhs(y, v, peer), x, [0.0, peer["dt"]])[1]
        else:
            x[2:] += peer["dt"] * reference_rhs(x, v, peer)[2:]
            x[:2] += peer["dt"] * x[2:]
        out.append(x)
    return np.array(out)


def peer_params(peer):
    """Our parameters and voltage sign that give the peer's model, and the map of its states to ours.

    m11 = m1 lc1² + I33_1 + m2 (l1² + lc2² cos²θ2) + I22_2 sin²θ2 + I33_2 cos²θ2 against the
    peer's Jr + mp Lr² + ¼ mp Lp² sin²α: the arm's Jr about the axis (Quanser's mr Lr²/12,
    a rod's about its centre) all in I33_1, the centre of mass a hair from the axis (lc1 must
    be > 0); I22_2 and I33_2 0 in Quanser's model, the smallest share our validation takes
    (THIN_ROD_AXIAL); m22 = m2 lc2² + I11_2 = ¼ mp Lp² + Jp. gym-brt's back-EMF, which feeds
    the arm, is the drive's damping less twice itself in Fv1 (a negative Fv1 is allowed).
    """
    jr, jp = _inertias(peer)
    lc1 = THIN_ROD_AXIAL * peer["Lr"]
    emf = back_emf_damping(MOTOR)
    params = PendulumParams(
        m1=peer["mr"], l1=peer["Lr"], lc1=lc1, I33_1=jr - peer["mr"] * lc1**2,
        m2=peer["mp"], l2=peer["Lp"], lc2=peer["Lp"] / 2, I11_2=jp,
        I22_2=THIN_ROD_AXIAL * jp, I33_2=THIN_ROD_AXIAL * jp, I12_2=0.0, I13_2=0.0, I23_2=0.0,
        Fv1=peer["Dr"] - (2 * emf if peer["drive"] < 0 else 0.0), Fc1=0.0,
        Fv2=peer["Dp"], Fc2=0.0, g=peer["g"],
    )  # fmt: skip
    # Ours: θ2 = −π/2 hanging, +π/2 upright, and m12 = −m2 l1 lc2 sin θ2 = the workbook's −½ mp Lp Lr cos α.
    shift = math.pi / 2 - peer["alpha_upright"]
    return params, peer["drive"], shift


def ours(start, voltages, peer, voltage_limit=3.0):
    """Our env's true states under the voltages, with the peer's parameters."""
    params, sign, shift = peer_params(peer)
    env = RotaryInvertedPendulumEnv(params=params, motor="qube-servo-2", voltage_limit=voltage_limit,
                                    dt=peer["dt"], encoder_counts=2048)  # fmt: skip
    x0 = np.array(start, dtype=float) + [0.0, shift, 0.0, 0.0]
    states = [env.reset(seed=0, options={"state": x0})[1]["state"]]
    for v in voltages:
        states.append(env.step(np.array([sign * v / voltage_limit]))[4]["state"])
    return np.array(states) - [0.0, shift, 0.0, 0.0]


def _cases(peer):
    """(name, start in the peer's frame, voltages) over 2 s: free swings and step responses."""
    n = round(SECONDS / peer["dt"])
    hang = peer["alpha_upright"] - math.pi
    rng = np.random.default_rng(31)
    held = np.repeat(rng.uniform(-3.0, 3.0, n // 25 + 1), 25)[:n]  # 3 V steps every 25 periods
    return [
        ("free swing from 1 rad", (0.0, hang + 1.0, 0.0, 0.0), np.zeros(n)),
        ("free swing, arm turning", (0.3, hang - 0.5, 2.0, -1.0), np.zeros(n)),
        ("1 V step from hanging", (0.0, hang, 0.0, 0.0), np.full(n, 1.0)),
        ("3 V steps", (0.0, hang + 0.2, 0.0, 0.0), held),
    ]


# Our plant is RK4 at dt/2 (2 ms for gym-brt's 250 Hz, 1 ms for quanser_robots' 500 Hz) on the
# same model, the voltage held exactly as the reference holds it: its whole error is RK4's,
# fourth order in the step, and the mapping's 1e-9 shares. Measured over the cases
# (2026-12-25): 2.0e-7 rad and 2.3e-6 rad/s at most against gym-brt's model, 3.3e-8 rad and
# 4.2e-7 rad/s against quanser_robots'; the tolerance leaves a factor 4 or more.
ANGLE_TOL, SPEED_TOL = 1e-6, 1e-5


@pytest.mark.parametrize("name", PEERS)
def test_our_env_follows_each_peers_model_over_2_s(name):
    peer = PEERS[name]
    for case, start, voltages in _cases(peer):
        exact = reference(start, voltages, peer)
        got = ours(start, voltages, peer)
        angle, speed = np.abs(got - exact)[:, :2].max(), np.abs(got - exact)[:, 2:].max()
        assert angle < ANGLE_TOL and speed < SPEED_TOL, (case, angle, speed)
        assert np.ptp(exact[:, 1]) > 0.3, case  # the pendulum swings: the case tests something


def test_each_peers_own_integrator_is_further_from_its_model_than_we_are():
    # "The tolerance their integrators allow": gym-brt's odeint (rtol 1.5e-8) follows its model
    # to 1e-6 rad or so; quanser_robots' first-order Euler at 500 Hz drifts by far more over
    # 2 s (its error halves with its step). Our env matches each simulator to its own error.
    for name, peer in PEERS.items():
        for case, start, voltages in _cases(peer)[:3]:
            exact = reference(start, voltages, peer)
            theirs = peer_integrator(start, voltages, peer, name)
            mine = ours(start, voltages, peer)
            their_error = np.abs(theirs - exact)[:, :2].max()
            assert np.abs(mine - exact)[:, :2].max() < their_error, (name, case)
            assert np.abs(mine - theirs)[:, :2].max() < 2 * their_error, (name, case)
    start = _cases(PEERS["quanser_robots"])[0][1]
    errors = []
    for dt in (PEERS["quanser_robots"]["dt"], PEERS["quanser_robots"]["dt"] / 2):
        peer = {**PEERS["quanser_robots"], "dt": dt}
        free = np.zeros(round(SECONDS / dt))
        theirs = peer_integrator(start, free, peer, "quanser_robots")
        errors.append(np.abs(theirs - reference(start, free, peer)).max())
    assert 1.6 < errors[0] / errors[1] < 2.4  # first order: the difference is Euler's, not the model's
