"""Reality profiles of the emulated rig (issue 29, item 1): each hidden effect acts, over a real
socket, as its physics says (a cable's spring holds the arm where the torque balances it,
back-EMF caps the arm's speed, the link's latency delays every answer), and none reaches the
host: it gets the same STATE frames, and the profile's values are in the emulator's log alone."""

import json
import math
import subprocess
import sys
import time

import numpy as np
import pytest

from rip_gym.model.params import get_params
from rip_gym.rig import protocol as p
from rip_gym.rig.emulator import Emulator, EmulatorSettings, log_header, read_log
from rip_gym.rig.reality import PROFILES, STICTION_WIDTH, get_reality
from rip_gym.sim.simulator import W_DTHETA1, W_THETA1
from said import said_lines
from test_rig_emulator import Host

#: A watchdog longer than any test: one COMMAND holds for the whole run, so a host that a loaded
#: machine keeps waiting changes nothing.
PATIENT = p.config_payload(p.Config(5000, 60_000_000, 0.45, (1024, 1024)))


def held(rig, torque, seconds):
    """Hold `torque` on the rig for `seconds` of its clock; the STATEs the host got meanwhile."""
    host = Host(rig.url)
    assert not host.ask(p.Message.CONFIG, PATIENT).flags & p.Flag.REFUSED
    start = host.command(torque)
    states = [start]
    while states[-1].device_us - start.device_us < seconds * 1e6:
        time.sleep(0.001)  # a PING a tick or so: unpaced, 3 s of them passed the 2¹⁶ sequence numbers
        states.append(host.ask(p.Message.PING))
    return host, states


def test_every_profile_has_two_effects_the_model_lacks_and_its_sources():
    assert len(PROFILES) >= 3
    for reality in PROFILES.values():
        assert len(reality.lacks) >= 2 and reality.sources, reality.name
    assert PROFILES["dc-motor"].lacks == ["back-EMF", "voltage limit", "inductance"]


def test_a_tick_gives_the_arm_the_profiles_torque():
    """The arm's torque of a tick is the docstring's formula at the plant's state then."""
    for name in ("cable", "dc-motor"):
        reality, emulator = get_reality(name), Emulator(EmulatorSettings(reality=name))
        emulator.command, emulator.last_command, emulator.watchdog, current = 0.3, 0.0, math.inf, 0.0
        for k in range(400):
            w = emulator.sim.W[0]
            theta1, speed = float(w[W_THETA1]), float(w[W_DTHETA1])
            emulator.tick(k * 1e-3, 0.0)
            motor, torque = reality.motor, 0.3
            if motor is not None:
                volts = min(motor.resistance * torque / motor.torque_constant, motor.voltage_limit)
                settled = (volts - motor.torque_constant * speed) / motor.resistance
                decay = math.exp(-1e-3 * motor.resistance / motor.inductance)
                current = settled + (current - settled) * decay
                torque = motor.torque_constant * current
            hump = reality.stiction * math.exp(-((speed / reality.stribeck) ** 2)) * math.tanh(speed / STICTION_WIDTH)
            expected = torque - reality.spring * theta1 - reality.damping * speed - hump
            assert emulator.rows[-1][-1] == pytest.approx(expected, rel=1e-12, abs=1e-15)
        assert emulator.rows[-1][1] == 0.3  # the device's torque is the command all the same


def test_the_usb_serial_plants_parameters_are_off_by_its_scales():
    emulator = Emulator(EmulatorSettings(reality="usb-serial"))
    nominal, reality = get_params("default").as_dict(), PROFILES["usb-serial"]
    plant = emulator.sim.params.as_dict()
    assert {n: plant[n] / nominal[n] for n in reality.params} == pytest.approx(reality.params, rel=1e-12)
    assert all(plant[n] == nominal[n] for n in nominal if n not in reality.params)


def test_a_cables_spring_holds_the_arm_where_a_torque_balances_it(start_rig, stopped_log):
    """0.05 N·m held 3 s: the model's arm turns on at (0.05 − Fc1)/Fv1 = 4.2 rad/s; on the cable
    it comes to rest within the friction's band around 0.05/k = 2.5 rad."""
    spring = PROFILES["cable"].spring
    band = (get_params("default").Fc1 + PROFILES["cable"].stiction) / spring
    ends = {}
    for reality in (None, "cable"):
        rig = start_rig(reality=reality)
        held(rig, 0.05, 3.0)
        rows = stopped_log(rig)
        last = [r for r in rows if r["t"] >= rows[-1]["t"] - 0.2]
        ends[reality] = (last[-1]["theta1"], (last[-1]["theta1"] - last[0]["theta1"]) / (last[-1]["t"] - last[0]["t"]))
    assert ends[None][1] > 3.5  # turning on
    theta1, speed = ends["cable"]
    assert abs(speed) < 0.3 and abs(theta1 - 0.05 / spring) < band + 0.1
    assert rows[-1]["arm_torque"] == pytest.approx(0.05 - spring * theta1, abs=band * spring + 0.02)


def test_back_emf_caps_the_arms_speed(start_rig, stopped_log):
    """The device's full torque held 2 s: the arm speeds up until the motor's torque,
    k_m (R τ/k_m − k_m ω)/R = τ − (k_m²/R) ω, is what the friction takes; the model's arm
    runs at twice that speed."""
    motor = PROFILES["dc-motor"].motor
    emf = motor.torque_constant**2 / motor.resistance
    speeds, tails = {}, {}
    for reality in (None, "dc-motor"):
        rig = start_rig(reality=reality)
        held(rig, 0.45, 2.0)
        rows = stopped_log(rig)
        last = [r for r in rows if r["t"] >= rows[-1]["t"] - 0.3]
        speeds[reality] = (last[-1]["theta1"] - last[0]["theta1"]) / (last[-1]["t"] - last[0]["t"])
        tails[reality] = np.array([(r["torque"], r["arm_torque"]) for r in last])
    tail = tails["dc-motor"]
    assert tail[:, 0] == pytest.approx(0.45) and tails[None][:, 1] == pytest.approx(0.45)  # the device's torque
    assert tail[:, 1] == pytest.approx(0.45 - emf * speeds["dc-motor"], abs=0.02)  # what the arm got
    assert speeds["dc-motor"] < 0.6 * speeds[None]


def test_the_links_latency_delays_every_answer_and_the_host_gets_only_states(start_rig):
    """No answer comes sooner than the profile's latency on the host's clock (a lower bound holds
    at any load); every byte the host got makes a STATE; the truth is in the log's header."""
    reality = PROFILES["usb-serial"]
    rig = start_rig(reality="usb-serial")
    host = Host(rig.url)
    for _ in range(30):
        sent = time.perf_counter()
        seq = host.send(p.Message.PING)
        frames = host.frames(until=seq)
        assert time.perf_counter() - sent >= reality.latency
        assert frames and all(f.kind == p.Message.STATE for f in frames)
    assert host.parser.bad_crc == 0 and host.parser.run == 0
    rig.stop()
    assert log_header(rig.log) == json.loads(json.dumps(reality.header()))
    assert len(read_log(rig.log)["t"]) > 0


def test_an_unknown_profile_is_refused_with_the_known_ones():
    with pytest.raises(ValueError, match="unknown reality profile 'nope'; allowed: usb-serial, cable, dc-motor"):
        EmulatorSettings(reality="nope")
    argv = [sys.executable, "-m", "rip_gym.cli.main", "rig", "emulate", "--reality", "nope"]
    done = subprocess.run(argv, capture_output=True, text=True, timeout=300)
    assert done.returncode == 2
    (line,) = said_lines(done.stderr)
    assert "invalid choice: 'nope'" in line and "usb-serial" in line and "dc-motor" in line
