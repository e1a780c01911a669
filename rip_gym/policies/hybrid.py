"""Layer 4: swing-up far from the top, the linear balancer near it: the paper's NMPC + balancer.

[`HybridPolicy`][rip_gym.policies.hybrid.HybridPolicy] runs a swing-up policy until the measured state enters the
capture region, hands over to an [`LQRBalancer`][rip_gym.policies.balancer.LQRBalancer]
(starting its filter at the measured state), and gives control back to the swing-up
if the pendulum falls out of a wider region. The two thresholds form a hysteresis, so
encoder noise at the border cannot make the policies alternate from one sample to the
next.

Default capture region, in the measured state (encoder angles and the env's velocity
estimates):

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

The hand-over is compiled ([`hybrid_turn_k`][rip_gym.policies.hybrid.hybrid_turn_k], one env of a batch), so that a swing-up
with a compiled row (the energy pumping, the NMPC) runs with the balancer as one compiled
call per sample for all envs: its class names that kernel ``hybrid_kernel``, built as
[`hybrid_zero_k`][rip_gym.policies.hybrid.hybrid_zero_k] is, with the swing-up's row where that has zero. Any other
swing-up runs in Python, one env.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from typing import Any

import gymnasium as gym
import numba
import numpy as np

from rip_gym.model.angles import wrap_k
from rip_gym.model.params import PendulumParams
from rip_gym.policies.balancer import (
    LQRBalancer,
    balancer_initialize_row_k,
    balancer_reset_row_k,
    balancer_row_k,
)
from rip_gym.policies.base import BatchPolicy, Policy, ZeroPolicy

__all__ = [
    "BALANCE",
    "DEFAULT_CAPTURE",
    "DEFAULT_RELEASE",
    "FRESH",
    "MODES",
    "SWING",
    "SWING_UP",
    "CaptureRegion",
    "TravelRule",
    "HybridPolicy",
    "hybrid_reset_row_k",
    "hybrid_turn_k",
    "hybrid_zero_k",
    "hysteresis",
    "in_capture_k",
    "in_capture_region",
    "make_hybrid",
    "next_mode",
    "next_mode_k",
]

SWING_UP = "swing-up"
BALANCE = "balance"
#: The modes by their codes in the compiled hand-over (0: swing-up, 1: balance).
MODES = (SWING_UP, BALANCE)
#: Flags of an env's turn ([`hybrid_turn_k`][rip_gym.policies.hybrid.hybrid_turn_k]): the swing-up computes the torque;
#: the swing-up starts afresh first (the episode's start, or the balancer let go).
SWING, FRESH = 1, 2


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


def hysteresis(capture: CaptureRegion | Mapping[str, float], release: float) -> tuple[CaptureRegion, float]:
    """The hand-over's two thresholds, checked: ``(CaptureRegion, release)``.

    Parameters
    ----------
    capture : CaptureRegion or mapping
        The capture region, or its fields as a mapping.
    release : float
        Pendulum angle error (rad) beyond which the region is left.

    Raises
    ------
    ValueError
        If a field of the region is invalid, or `release` does not lie between the
        capture angle and π rad (which makes the hysteresis).
    """
    region = capture if isinstance(capture, CaptureRegion) else CaptureRegion(**capture)
    if not (region.angle < release < np.pi):
        raise ValueError(f"release must lie between the capture angle {region.angle} and π rad, got {release!r}")
    return region, float(release)


@numba.njit(cache=True)
def in_capture_k(state, angle, rate, arm_rate):
    """Whether the measured (θ1, θ2, θ̇1, θ̇2) lies within the capture bounds (all strict)."""
    return abs(wrap_k(state[1] - np.pi / 2)) < angle and abs(state[3]) < rate and abs(state[2]) < arm_rate


@numba.njit(cache=True)
def next_mode_k(mode, state, angle, rate, arm_rate, release):
    """The hysteresis on mode codes (`MODES`): [`next_mode`][rip_gym.policies.hybrid.next_mode]'s rule, compiled."""
    if mode == 0:
        return 1 if in_capture_k(state, angle, rate, arm_rate) else 0
    return 0 if abs(wrap_k(state[1] - np.pi / 2)) > release else 1


def in_capture_region(state: np.ndarray, region: CaptureRegion) -> bool:
    """Whether the measured (θ1, θ2, θ̇1, θ̇2) lies in the capture region."""
    return bool(in_capture_k(np.asarray(state, dtype=np.float64), region.angle, region.rate, region.arm_rate))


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
    s = np.asarray(state, dtype=np.float64)
    return MODES[next_mode_k(MODES.index(mode), s, capture.angle, capture.rate, capture.arm_rate, release)]


# The hand-over's per-env rows, as its kernels unpack them: ``(modes, handovers, turns)``,
# the mode codes (n,) int8, the mode changes since the episode's start (n,) and the last
# turn's flags (n,) int8; its constants: ``(capture angle, rate, arm rate, release)``.


@numba.njit(cache=True)
def hybrid_reset_row_k(rows, brows, i):
    """Env i starts an episode: in swing-up, no hand-over yet, its balancer reset."""
    modes, handovers, _ = rows
    modes[i] = 0
    handovers[i] = 0
    balancer_reset_row_k(brows, i)


@numba.njit(cache=True)
def hybrid_turn_k(consts, rows, bconsts, brows, i, state, start, torques):
    """Env i's hand-over for one sample: the balancer's torque into torques[i], or the swing-up's turn.

    A start resets env i's mode and balancer; a capture starts the balancer's filter at
    the measured state. Returns the flags `SWING` (the swing-up is to compute
    torques[i]) and `FRESH` (it is to start afresh first: the episode's start, or
    the balancer let go, when the swing-up's warm start, NMPC's input sequence, dates
    from the capture), also kept in the turns row.
    """
    modes, handovers, turns = rows
    turn = 0
    if start:
        hybrid_reset_row_k(rows, brows, i)
        turn = FRESH
    mode = next_mode_k(modes[i], state, consts[0], consts[1], consts[2], consts[3])
    if mode != modes[i]:
        handovers[i] += 1
        modes[i] = mode
        if mode == 1:
            balancer_initialize_row_k(brows, i, state)
        else:
            turn |= FRESH
    if mode == 1:
        torques[i] = balancer_row_k(bconsts, brows, i, state)
    else:
        turn |= SWING
    turns[i] = turn
    return turn


@numba.njit(cache=True, nogil=True)
def hybrid_zero_k(consts, rows, bconsts, brows, states, starts, torques, first, stride):
    """The hand-over for the envs first, first + stride, …, with no input outside the balancer's reign."""
    for i in range(first, states.shape[0], stride):
        if hybrid_turn_k(consts, rows, bconsts, brows, i, states[i], starts[i], torques) & SWING:
            torques[i] = 0.0


class HybridPolicy(BatchPolicy):
    """A swing-up policy handing over to a linear balancer near the top, and back.

    Parameters
    ----------
    swing_up : Policy
        Controls outside the balancer's reign (e.g. the paper's NMPC).
    balancer : LQRBalancer
        Takes over inside `capture`; its filter starts at the measured state.
    capture : CaptureRegion or mapping
        The capture region, or its fields as a mapping (default `DEFAULT_CAPTURE`).
    release : float
        Pendulum angle error (rad) beyond which the swing-up takes over again; it must
        exceed the capture angle, which makes the hysteresis.

    Attributes
    ----------
    mode : str
        ``"swing-up"`` or ``"balance"``: who computed the last torque (of env 0, the single env).
    modes : (n,) ndarray of str
        The mode of each env of the batch.
    handovers : int
        Number of mode changes since the episode's start (env 0).
    batched : bool
        True if the swing-up has a compiled hand-over kernel (``hybrid_kernel``; the
        zero input, the energy pumping, the NMPC); else the swing-up runs in Python and
        the policy controls one env.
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
        self._take_actuator(swing_up, balancer)
        self.capture, self.release = hysteresis(capture, release)
        self._consts = (self.capture.angle, self.capture.rate, self.capture.arm_rate, self.release)
        self._kernel = _fused_kernel(swing_up)
        self.batched = self._kernel is not None
        if self.batched:
            self.parallel_from = swing_up.parallel_from
        self.reset()

    def _take_actuator(self, swing_up: Policy, balancer: LQRBalancer) -> None:
        """The hybrid predicts for both parts, through the commands of both: the parts told
        their actuator (to design for it) leave the prediction to it. A part without a model
        of its own to design (a playback, no input) need not be told.

        Raises
        ------
        ValueError
            If the parts were told different actuators.
        """
        told = [part for part in (swing_up, balancer) if getattr(part, "actuator", None) is not None]
        if not told:
            return
        if any(part.actuator != told[0].actuator for part in told):
            raise ValueError(
                f"swing_up and balancer must be told the same actuator, got {swing_up.actuator} "
                f"and {balancer.actuator}; allowed: actuator= of the hybrid, which tells both"
            )
        self.actuator, self._told = told[0].actuator, told[0]._told
        for part in told:
            part._told = None

    def _allocate(self, n: int) -> None:
        """Every env in swing-up, with both policies reset."""
        super()._allocate(n)
        self._rows = (np.zeros(n, dtype=np.int8), np.zeros(n, dtype=np.int64), np.zeros(n, dtype=np.int8))
        self.balancer._allocate(n)
        if self.batched:
            self.swing_up._allocate(n)
        else:
            self.swing_up.reset()

    def _kernel_data(self, thread: int) -> tuple:
        swing = self.swing_up._kernel_data(thread) if self.batched else ()
        return (self._consts, self._rows, *self.balancer._kernel_data(thread), *swing)

    def _compute(self, states: np.ndarray, starts: np.ndarray, torques: np.ndarray) -> None:
        """The hand-over and whichever policy is in charge, for each env."""
        if self.batched:
            self.run_split(self._kernel, states, starts, torques)
            return
        if len(states) != 1:
            raise ValueError(f"{self.swing_up!r} is not batched: its hybrid controls one env, got {len(states)}")
        self.run_split(hybrid_zero_k, states, starts, torques)
        turn = self._rows[2][0]
        if turn & FRESH:
            self.swing_up.reset()
        if turn & SWING:
            torques[0] = self.swing_up.act(states[0])

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        """As [`BatchPolicy.predict`][rip_gym.policies.base.BatchPolicy.predict] if `batched`, else as [`Policy.predict`][rip_gym.policies.base.Policy.predict] (one env)."""
        if self.batched:
            return super().predict(observation, state, episode_start, deterministic)
        return Policy.predict(self, observation, state, episode_start, deterministic)

    @property
    def mode(self) -> str:
        """Who computed env 0's last torque, ``"swing-up"`` or ``"balance"``."""
        return MODES[self._rows[0][0]]

    @property
    def modes(self) -> np.ndarray:
        """Each env's [`mode`][rip_gym.policies.hybrid.HybridPolicy.mode] (n,)."""
        return np.array(MODES)[self._rows[0]]

    @property
    def handovers(self) -> int:
        """Env 0's mode changes since its episode's start."""
        return int(self._rows[1][0])

    def __repr__(self) -> str:
        return f"HybridPolicy({self.swing_up!r}, {self.balancer!r}, capture={self.capture}, release={self.release})"


def _fused_kernel(swing_up: Policy) -> Callable[..., None] | None:
    """The compiled hand-over with `swing_up` in it (``hybrid_kernel`` of its class), or None."""
    if isinstance(swing_up, ZeroPolicy):
        return hybrid_zero_k
    return getattr(swing_up, "hybrid_kernel", None) if swing_up.batched else None


#: ``tell(arm_travel, swing_up, balancer)``: writes what the arm's travel (rad) means for a
#: hybrid into the keyword mappings of its swing-up and its balancer (`make_hybrid`).
TravelRule = Callable[[float, dict[str, Any], dict[str, Any]], None]


def make_hybrid(swing_up_policy: Callable[..., Policy], travel: TravelRule | None = None) -> Callable[..., HybridPolicy]:
    """A factory ``(env, **kwargs) -> HybridPolicy`` around a swing-up policy class.

    A swing-up outside ``rip_gym`` (a plugin's) builds its factory in its own package,
    so that ``rip_gym`` imports nothing of it.

    The factory takes ``env`` and, by keyword: ``params`` (the model of both policies;
    left to their defaults if None), ``swing_up`` and ``balancer`` (mappings of keyword
    arguments of each), ``capture`` and ``release`` (of `HybridPolicy`),
    ``arm_travel`` (rad; None: not told), which `travel` turns into the parts' keywords,
    and ``actuator`` (None: not told; see [`rip_gym.policies.base.told_actuator`][]),
    which both parts are told, so that each designs for it and the hybrid predicts.

    Parameters
    ----------
    swing_up_policy : callable
        ``(env, **kwargs) -> Policy``, e.g. a [`rip_gym.policies.base.Policy`][] subclass.
    travel : TravelRule or None
        How the hybrid is told the arm's travel; None: a factory given ``arm_travel``
        raises ValueError.
    """
    name = f"{swing_up_policy.__module__}.{swing_up_policy.__qualname__}"

    def factory(
        env: gym.Env,
        params: str | PendulumParams | Mapping[str, float] | None = None,
        swing_up: Mapping[str, Any] | None = None,
        balancer: Mapping[str, Any] | None = None,
        capture: CaptureRegion | Mapping[str, float] = DEFAULT_CAPTURE,
        release: float = DEFAULT_RELEASE,
        arm_travel: float | None = None,
        actuator: Mapping[str, float] | str | None = None,
    ) -> HybridPolicy:
        shared = {} if params is None else {"params": params}
        if actuator is not None:
            shared["actuator"] = actuator
        swing_kw, balancer_kw = {**shared, **(swing_up or {})}, {**shared, **(balancer or {})}
        if arm_travel is not None:
            if travel is None:
                raise ValueError(f"the hybrid of {name} cannot be told the arm's travel: leave arm_travel out")
            travel(arm_travel, swing_kw, balancer_kw)
        return HybridPolicy(swing_up_policy(env, **swing_kw), LQRBalancer(env, **balancer_kw), capture, release)

    factory.__name__ = factory.__qualname__ = f"make_hybrid({name})"
    factory.__doc__ = f"HybridPolicy of {name} and the LQR balancer; see make_hybrid."
    return factory
