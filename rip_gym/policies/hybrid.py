"""Layer 4: swing-up far from the top, the linear balancer near it: the paper's NMPC + balancer.

:class:`HybridPolicy` runs a swing-up policy until the measured state enters the
capture region, hands over to an :class:`~rip_gym.policies.balancer.LQRBalancer`
(starting its filter at the measured state), and gives control back to the swing-up
if the pendulum falls out of a wider region. The two thresholds form a hysteresis, so
encoder noise at the border cannot make the policies alternate from one sample to the
next.

Default capture region, in the measured state (encoder angles and the env's velocity
estimates)::

    |wrap(θ2 − π/2)| < 0.3 rad  and  |θ̇2| < 30 rad/s      (and |θ̇1| < ∞)

0.3 rad is the NMPC's ``near_threshold``, the neighbourhood the paper hands over in.
The rate bound is loose on purpose: the NMPC does not slow the pendulum before the
top but swings it through at 10–28 rad/s (20 seeds, default env), and on entering the
region a pendulum moves towards upright, which the balancer catches at far higher
speeds than one moving away (from 0.3 rad, m2 + 10 %: up to 24-32 rad/s towards,
depending on the arm's speed within ±5 rad/s, but 16-20 rad/s away). With a bound of
6 or 10 rad/s the NMPC is never captured (0 of 10 seeds); with 30 rad/s all 20 seeds
swing up and stay up, on the default plant and with m2 + 10 %, while a pendulum
spinning faster than the balancer can catch is left to the swing-up.
Release when ``|wrap(θ2 − π/2)| > 0.6 rad``: the balancer's catches from the capture
region overshoot to 0.4-0.5 rad, and beyond 0.6 rad its linear model's gravity
(sin θ ≈ θ) is off by more than 6 %.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from typing import Any

import gymnasium as gym
import numpy as np

from rip_gym.model.angles import wrap
from rip_gym.model.params import PendulumParams
from rip_gym.policies.balancer import LQRBalancer
from rip_gym.policies.base import Policy

__all__ = [
    "BALANCE",
    "DEFAULT_CAPTURE",
    "DEFAULT_RELEASE",
    "SWING_UP",
    "CaptureRegion",
    "HybridPolicy",
    "in_capture_region",
    "make_hybrid",
    "next_mode",
]

SWING_UP = "swing-up"
BALANCE = "balance"


@dataclasses.dataclass(frozen=True)
class CaptureRegion:
    """Where the balancer takes over: all bounds strict, on the measured state.

    Attributes
    ----------
    angle : float
        Bound (rad) on |wrap(θ2 − π/2)|.
    rate : float
        Bound (rad/s) on |θ̇2|.
    arm_rate : float
        Bound (rad/s) on |θ̇1|; infinite (no bound) by default.
    """

    angle: float = 0.3
    rate: float = 30.0
    arm_rate: float = math.inf

    def __post_init__(self) -> None:
        for name in ("angle", "rate", "arm_rate"):
            value = getattr(self, name)
            if not value > 0:  # also rejects NaN
                raise ValueError(f"capture region {name} must be > 0, got {value!r}")
        if self.angle >= np.pi:
            raise ValueError(f"capture region angle must be < π rad, got {self.angle!r}")


DEFAULT_CAPTURE = CaptureRegion()
#: Pendulum angle error (rad) beyond which the balancer gives control back.
DEFAULT_RELEASE = 0.6


def in_capture_region(state: np.ndarray, region: CaptureRegion) -> bool:
    """Whether the measured (θ1, θ2, θ̇1, θ̇2) lies in the capture region."""
    return bool(
        abs(wrap(state[1] - np.pi / 2)) < region.angle
        and abs(state[3]) < region.rate
        and abs(state[2]) < region.arm_rate
    )


def next_mode(mode: str, state: np.ndarray, capture: CaptureRegion, release: float) -> str:
    """The hand-over's hysteresis: the mode for this sample, from the last one's.

    Parameters
    ----------
    mode : {"swing-up", "balance"}
        Mode of the previous sample.
    state : (4,) ndarray
        Measured (θ1, θ2, θ̇1, θ̇2).
    capture : CaptureRegion
        Swing-up → balance when the state is inside.
    release : float
        Balance → swing-up when |wrap(θ2 − π/2)| > release (rad).
    """
    if mode == SWING_UP:
        return BALANCE if in_capture_region(state, capture) else SWING_UP
    return SWING_UP if abs(wrap(state[1] - np.pi / 2)) > release else BALANCE


class HybridPolicy(Policy):
    """A swing-up policy handing over to a linear balancer near the top, and back.

    Parameters
    ----------
    swing_up : Policy
        Controls outside the balancer's reign (e.g. the paper's NMPC).
    balancer : LQRBalancer
        Takes over inside `capture`; its filter starts at the measured state.
    capture : CaptureRegion or mapping
        The capture region, or its fields as a mapping (default :data:`DEFAULT_CAPTURE`).
    release : float
        Pendulum angle error (rad) beyond which the swing-up takes over again; it must
        exceed the capture angle, which makes the hysteresis.

    Attributes
    ----------
    mode : str
        ``"swing-up"`` or ``"balance"``: who computed the last torque.
    handovers : int
        Number of mode changes since :meth:`reset`.
    """

    def __init__(
        self,
        swing_up: Policy,
        balancer: LQRBalancer,
        capture: CaptureRegion | Mapping[str, float] = DEFAULT_CAPTURE,
        release: float = DEFAULT_RELEASE,
    ) -> None:
        # No env to read the settings from (Policy.__init__): the parts carry them.
        settings = (balancer.dt, balancer.torque_limit, balancer.obs_mode)
        if (swing_up.dt, swing_up.torque_limit, swing_up.obs_mode) != settings:
            raise ValueError(
                "swing_up and balancer must be built for the same env (dt, torque limit, obs_mode)"
            )
        self.dt, self.torque_limit, self.obs_mode = settings
        self.swing_up, self.balancer = swing_up, balancer
        self.capture = capture if isinstance(capture, CaptureRegion) else CaptureRegion(**capture)
        if not (self.capture.angle < release < np.pi):
            raise ValueError(
                f"release must lie between the capture angle {self.capture.angle} and π rad, got {release!r}"
            )
        self.release = float(release)
        self.reset()

    def reset(self) -> None:
        """Reset both policies; the episode starts in swing-up."""
        self.swing_up.reset()
        self.balancer.reset()
        self.mode = SWING_UP
        self.handovers = 0

    def act(self, state: np.ndarray) -> float:
        """Torque (N·m) of whichever policy is in charge after this sample's hand-over check."""
        mode = next_mode(self.mode, state, self.capture, self.release)
        if mode != self.mode:
            self.handovers += 1
            if mode == BALANCE:
                self.balancer.initialize(state)
            else:
                # The swing-up's warm start (NMPC's input sequence) dates from the
                # capture; start it afresh, as at the episode's start.
                self.swing_up.reset()
            self.mode = mode
        return (self.balancer if mode == BALANCE else self.swing_up).act(state)

    def __repr__(self) -> str:
        return f"HybridPolicy({self.swing_up!r}, {self.balancer!r}, capture={self.capture}, release={self.release})"


def make_hybrid(swing_up_policy: Callable[..., Policy]) -> Callable[..., HybridPolicy]:
    """A factory ``(env, **kwargs) -> HybridPolicy`` around a swing-up policy class.

    A swing-up outside ``rip_gym`` (a plugin's) builds its factory in its own package,
    so that ``rip_gym`` imports nothing of it.

    The factory takes ``env`` and, by keyword: ``params`` (the model of both policies;
    left to their defaults if None), ``swing_up`` and ``balancer`` (mappings of keyword
    arguments of each), ``capture`` and ``release`` (of :class:`HybridPolicy`).

    Parameters
    ----------
    swing_up_policy : callable
        ``(env, **kwargs) -> Policy``, e.g. a :class:`~rip_gym.policies.base.Policy` subclass.
    """

    def factory(
        env: gym.Env,
        params: str | PendulumParams | Mapping[str, float] | None = None,
        swing_up: Mapping[str, Any] | None = None,
        balancer: Mapping[str, Any] | None = None,
        capture: CaptureRegion | Mapping[str, float] = DEFAULT_CAPTURE,
        release: float = DEFAULT_RELEASE,
    ) -> HybridPolicy:
        shared = {} if params is None else {"params": params}
        swing = swing_up_policy(env, **{**shared, **(swing_up or {})})
        return HybridPolicy(swing, LQRBalancer(env, **{**shared, **(balancer or {})}), capture, release)

    name = f"{swing_up_policy.__module__}.{swing_up_policy.__qualname__}"
    factory.__name__ = factory.__qualname__ = f"make_hybrid({name})"
    factory.__doc__ = f"HybridPolicy of {name} and the LQR balancer; see make_hybrid."
    return factory
