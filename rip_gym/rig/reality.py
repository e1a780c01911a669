"""Layer 3: reality profiles, what an emulated rig has that the env's model lacks, hidden from the host.

A [`Reality`][rip_gym.rig.reality.Reality] is a plant's departures from the model: its
parameters a few percent off, a link's latency and jitter, an encoder cable's spring and
damper on the arm, friction that breaks away above the Coulomb level (a Stribeck hump), and
a voltage-driven DC motor (back-EMF, the winding's inductance, the amplifier's voltage
limit) behind a board that takes the host's torque for a voltage at standstill. The emulator
runs them (``rip-gym rig emulate --reality NAME``); the host is told nothing: the STATE
frames are the same, and the profile's values go only into the emulator's log header,
where an experiment may score against them.

Each tick (the board's 1 ms), with the plant's true arm angle θ1 and speed ω1 at its start,
the arm gets, besides the model's own terms, the torque

    τ = τ_motor − k θ1 − c ω1 − (F_s − F_c1) exp(−(ω1 / v_s)²) tanh(ω1 / ε)

held over the tick, where τ_motor is the command saturated at the device's limit or, with a
motor, k_m i: the current i follows L di/dt = V − R i − k_m ω1 exactly over the tick at
V = clip(R τ_cmd / k_m, ±V_max). `PROFILES` names those shipped; their sources are in each
profile's ``sources``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

from rip_gym.checks import real
from rip_gym.model.params import PendulumParams

__all__ = ["PROFILES", "Motor", "Reality", "get_reality"]

#: Speed (rad/s) over which the Stribeck hump's sign turns (a tanh): wide enough that an
#: explicit 1 ms tick of the paper's arm (2.8e-3 kg·m²) stays stable.
STICTION_WIDTH = 0.05


@dataclasses.dataclass(frozen=True)
class Motor:
    """A DC motor behind a voltage amplifier, at the arm's joint (gear ratio folded in).

    Attributes
    ----------
    resistance : float
        Winding resistance R (Ω).
    torque_constant : float
        k_m (N·m/A, equal to the back-EMF constant in V·s/rad).
    inductance : float
        Winding inductance L (H); 0 for a current that follows the voltage at once.
    voltage_limit : float
        The amplifier's limit V_max (V).
    """

    resistance: float
    torque_constant: float
    inductance: float
    voltage_limit: float

    def __post_init__(self) -> None:
        for name in ("resistance", "torque_constant", "voltage_limit"):
            real(f"motor.{name}", getattr(self, name), 0.0, strict=True)
        real("motor.inductance", self.inductance, 0.0)

    def current(self, i: float, command: float, speed: float, dt: float) -> float:
        """The winding's current after `dt` s at the voltage the board makes of the torque
        `command` (N·m), from current `i` (A), the arm at `speed` (rad/s)."""
        r, km = self.resistance, self.torque_constant
        volts = min(max(r * command / km, -self.voltage_limit), self.voltage_limit)
        settled = (volts - km * speed) / r
        if self.inductance == 0.0:
            return settled
        return settled + (i - settled) * math.exp(-dt * r / self.inductance)


@dataclasses.dataclass(frozen=True)
class Reality:
    """What a plant has that the env's model lacks (see the module's docstring).

    Attributes
    ----------
    name, summary : str
        Its name and one line of what it is.
    params : mapping
        Scales of the model's parameters (``{"m2": 1.05}``): the plant's are the env's times these.
    latency, jitter : float
        The link's: every frame takes effect latency + U(0, jitter) s after it arrives.
    spring, damping : float
        A cable's restoring torque on the arm, N·m/rad and N·m·s/rad.
    stiction : float
        The breakaway friction's excess over the Coulomb friction Fc1 (N·m), fading over `stribeck`.
    stribeck : float
        The Stribeck speed v_s (rad/s).
    motor : Motor or None
        A voltage drive in place of the ideal torque source.
    sources : tuple of str
        Where its values come from.
    """

    name: str
    summary: str
    params: Mapping[str, float] = dataclasses.field(default_factory=dict)
    latency: float = 0.0
    jitter: float = 0.0
    spring: float = 0.0
    damping: float = 0.0
    stiction: float = 0.0
    stribeck: float = 0.1
    motor: Motor | None = None
    sources: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        names = [n for n in PendulumParams.field_names() if n != "g"]
        unknown = [n for n in self.params if n not in names]
        if unknown:
            raise ValueError(f"reality {self.name!r} scales unknown parameters {unknown}; allowed: {names}")
        for n, scale in self.params.items():
            real(f"reality params[{n!r}]", scale, 0.0, strict=True)
        for name in ("latency", "jitter", "spring", "damping", "stiction"):
            real(name, getattr(self, name), 0.0)
        real("stribeck", self.stribeck, 0.0, strict=True)

    @property
    def lacks(self) -> list[str]:
        """Its effects that the env's model has no keyword for (a latency alone is an
        ``action_delay``; its jitter is not)."""
        named = [("parameters off", bool(self.params)), ("jitter", self.jitter > 0),
                 ("cable spring", self.spring > 0), ("cable damper", self.damping > 0),
                 ("breakaway friction", self.stiction > 0)]  # fmt: skip
        motor = ["back-EMF", "voltage limit"] + (["inductance"] if self.motor and self.motor.inductance else [])
        return [n for n, on in named if on] + (motor if self.motor is not None else [])

    @property
    def torques(self) -> bool:
        """Whether it adds torques the plant's own actuator does not make."""
        return bool(self.spring or self.damping or self.stiction or self.motor)

    def plant_params(self, params: PendulumParams) -> PendulumParams:
        """The plant's parameters: `params` scaled."""
        values = params.as_dict()
        return PendulumParams(**{n: v * self.params.get(n, 1.0) for n, v in values.items()})

    def arm_torque(self, motor_torque: float, theta1: float, speed: float) -> float:
        """The arm's torque over a tick: the motor's `motor_torque` and the cable's and the
        breakaway's at angle `theta1` (rad) and `speed` (rad/s)."""
        hump = self.stiction * math.exp(-((speed / self.stribeck) ** 2))
        return (motor_torque - self.spring * theta1 - self.damping * speed
                - hump * math.tanh(speed / STICTION_WIDTH))  # fmt: skip

    def header(self) -> dict[str, Any]:
        """Its values, for the emulator's log header (JSON-ready)."""
        return dataclasses.asdict(self)


_FTDI = ("FTDI AN232B-04: the latency timer flushes a partial USB packet after 1-255 ms (16 ms "
         "by default); here set to 1 ms, as the note advises for small packets, plus USB's 1 ms frames")  # fmt: skip
_CABLE = ("gym-brt (BlueRiverTech/quanser-openai-driver) issue #48: the encoder cable pulls the arm; "
          "no value is published: k and c are chosen so that the cable's torque is a few percent of "
          "the motor's over the arm's travel")  # fmt: skip
_MOTOR = ("Quanser QUBE-Servo 2 workbook: the torque k_m (V - k_m w)/R_m of a voltage-driven motor; "
          "the values are scaled to this rig (stall 0.6 N·m at V_max, no-load 60 rad/s at the arm, "
          "L/R = 1 ms), not a published motor's")  # fmt: skip

PROFILES: dict[str, Reality] = {
    r.name: r
    for r in (
        Reality(
            "usb-serial", "a board behind a USB-serial adapter; masses and lengths a few percent off",
            params={"m1": 0.97, "lc1": 1.02, "m2": 1.05, "lc2": 1.03},
            latency=0.001, jitter=0.002, sources=(_FTDI,),
        ),
        Reality(
            "cable", "an encoder cable's spring and damper on the arm, and friction breaking away at twice Fc1",
            spring=0.02, damping=0.002, stiction=0.008, stribeck=0.1, sources=(_CABLE,),
        ),
        Reality(
            "dc-motor", "a voltage-driven DC motor: back-EMF, the winding's inductance, the voltage limit",
            motor=Motor(resistance=4.0, torque_constant=0.2, inductance=0.004, voltage_limit=12.0),
            latency=0.0005, sources=(_MOTOR,),
        ),
    )
}
"""The shipped profiles, by name."""


def get_reality(name: str | Reality | None) -> Reality | None:
    """The profile named `name` (a `Reality` as it is; None: none).

    Raises
    ------
    ValueError
        For an unknown name (the known ones listed).
    """
    if name is None or isinstance(name, Reality):
        return name
    if name not in PROFILES:
        raise ValueError(f"unknown reality profile {name!r}; allowed: {', '.join(PROFILES)}")
    return PROFILES[name]
