"""Layer 4: excitation for system identification, a multisine, chirp or PRBS torque with a weak arm-centring term.

The torque is ``u = sat(s(t) − k (θ1 + θ̇1 / ω0))``: a test signal s of peak
``amplitude`` and a spring-damper that keeps the arm near θ1 = 0, saturated at the
torque limit. The signal is one period of ``period`` seconds, repeated from the start
of each episode. Episode j after the policy is made (the first reset keeps episode 0)
plays the realization drawn from ``np.random.default_rng((seed, j))``, so recorded
episodes differ from each other, and the same seed gives the same torques for the
same motion, episode by episode:

``"multisine"``
    The harmonics of 1/period within ``band`` (Hz), of equal amplitude and random
    phases, scaled to the peak.
``"chirp"``
    A logarithmic sweep over ``band`` in one period.
``"prbs"``
    A random binary ±amplitude held for 1/(2 f_max) (f_max = ``band[1]``), flat in
    power up to about f_max; ``band[0]`` is not used.

Centring. The spring k = ``centring`` · torque_limit / ``arm_limit`` takes the
``centring`` share of the torque limit at the travel limit; its damper corner ω0 is
the bottom of the band (2π ``band[0]``), so below the band, where a free arm would
drift, the term holds the arm, and within the band it is a mild extra damping (both
are in the recorded torque, so the fit sees them). The arm angle is unwrapped from
the observation's wrapped one, so a turn beyond ±π is still pulled back.

Defaults. Over 0.5–5 Hz, with centring 0.2 of a ±π travel and the peaks of
`DEFAULT_AMPLITUDE`, the 20 s signals swing the pendulum to 40–105° from hanging
and keep the arm within ±1.6 rad, on the default rig and on rigs whose masses and
lengths differ by ±20 % and whose friction is 0.5–2 times the default
(``tests/test_identify.py`` checks the limits). Larger peaks send the pendulum over
the top (multisine 0.25 N·m: 193°, chirp 0.15 N·m: several turns), where its motion
is chaotic and a free simulation of the identified model drifts from the data within
the 2 s of a held-out window.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import gymnasium as gym
import numpy as np

from rip_gym.model.angles import wrap
from rip_gym.model.elementary import cos_array, exp_array, log, sin_array
from rip_gym.policies.base import Policy

__all__ = ["SIGNALS", "ExcitationPolicy", "excitation_signal"]

SIGNALS = ("multisine", "chirp", "prbs")
#: Peak torque (N·m) of each signal by default: each swings the default pendulum to
#: about ±60-110° from hanging and not over the top, which would make the motion
#: chaotic (the signals' peak-to-rms ratios differ, about 3.5, 1.4 and 1).
DEFAULT_AMPLITUDE = {"multisine": 0.15, "chirp": 0.1, "prbs": 0.05}


def excitation_signal(
    signal: str, n: int, dt: float, band: Sequence[float], rng: np.random.Generator
) -> np.ndarray:
    """One period of `n` samples of the named signal, of peak 1.

    Raises
    ------
    ValueError
        For an unknown signal, or a multisine whose band holds no harmonic of 1/(n dt).
    """
    t = dt * np.arange(n)
    f0, f1 = band
    if signal == "multisine":
        period = n * dt
        harmonics = np.arange(math.ceil(f0 * period), math.floor(f1 * period) + 1) / period
        if harmonics.size == 0:
            raise ValueError(f"band {tuple(band)} Hz holds no harmonic of 1/period = {1 / period:g} Hz")
        phases = rng.uniform(0.0, 2.0 * np.pi, harmonics.size)
        s = sin_array(2.0 * np.pi * np.outer(t, harmonics) + phases).sum(axis=1)
    elif signal == "chirp":
        s = cos_array(_log_chirp_phase(t, f0, f1, n * dt))
    elif signal == "prbs":
        hold = max(1, round(1.0 / (2.0 * f1 * dt)))
        s = np.repeat(rng.choice([-1.0, 1.0], size=-(-n // hold)), hold)[:n]
    else:
        raise ValueError(f"unknown signal {signal!r}; allowed: {list(SIGNALS)}")
    return s / np.abs(s).max()


def _log_chirp_phase(t: np.ndarray, f0: float, f1: float, t1: float) -> np.ndarray:
    """Phase (rad) of a chirp whose frequency goes from f0 at 0 to f1 at t1 geometrically
    (``scipy.signal.chirp(method="logarithmic")``'s)."""
    if f0 == f1:
        return 2.0 * np.pi * f0 * t
    ratio = log(f1 / f0)
    return 2.0 * np.pi * f0 * (t1 / ratio) * (exp_array(ratio * (t / t1)) - 1.0)


class ExcitationPolicy(Policy):
    """A test signal with weak arm centring, for identification (see the module docstring).

    Parameters
    ----------
    env : gym.Env
        The rip-gym env it will excite (its dt and torque limit).
    signal : {"multisine", "chirp", "prbs"}
    amplitude : float or None
        Peak of the test signal (N·m), at most the torque limit; None for the signal's
        `DEFAULT_AMPLITUDE`.
    band : (float, float)
        Frequency band (Hz), 0 < f_min < f_max <= the Nyquist frequency 1/(2 dt).
    arm_limit : float
        Arm travel (rad) at which the centring spring takes ``centring`` of the
        torque limit.
    centring : float
        That share, in [0, 1); 0 turns the centring off.
    period : float
        Period (s) of the test signal.
    seed : int
        Seed of the signal's random phases (multisine) or bits (PRBS), with the episode.

    Raises
    ------
    ValueError
        For any argument outside these ranges.
    """

    def __init__(
        self,
        env: gym.Env,
        signal: str = "multisine",
        amplitude: float | None = None,
        band: Sequence[float] = (0.5, 5.0),
        arm_limit: float = math.pi,
        centring: float = 0.2,
        period: float = 10.0,
        seed: int = 0,
    ) -> None:
        super().__init__(env)
        f0, f1 = _band(band, self.dt)
        if signal not in SIGNALS:
            raise ValueError(f"unknown signal {signal!r}; allowed: {list(SIGNALS)}")
        amplitude = DEFAULT_AMPLITUDE[signal] if amplitude is None else amplitude
        if not 0 < amplitude <= self.torque_limit:
            raise ValueError(
                f"amplitude must be in (0, torque_limit = {self.torque_limit:g}] N·m, got {amplitude!r}"
            )
        if not (arm_limit > 0 and math.isfinite(arm_limit)):
            raise ValueError(f"arm_limit must be a positive number of rad, got {arm_limit!r}")
        if not 0 <= centring < 1:
            raise ValueError(f"centring must be in [0, 1), got {centring!r}")
        n = round(period / self.dt)
        if not n >= 2:
            raise ValueError(f"period must hold at least two samples of {self.dt:g} s, got {period!r}")
        self.signal, self.band, self.arm_limit, self.centring, self.seed = (
            signal,
            (f0, f1),
            arm_limit,
            centring,
            seed,
        )
        self.amplitude, self._samples = amplitude, n
        self.stiffness = centring * self.torque_limit / arm_limit
        self.damping = self.stiffness / (2.0 * np.pi * f0)
        self.episode, self.values = 0, self._realization(0)
        self._fresh = True  # no episode has started: the first reset keeps episode 0
        self._step, self._arm = 0, None

    def _realization(self, episode: int) -> np.ndarray:
        rng = np.random.default_rng((self.seed, episode))
        return self.amplitude * excitation_signal(self.signal, self._samples, self.dt, self.band, rng)

    def reset(self) -> None:
        """Start the next episode's realization of the signal, from its beginning."""
        if not self._fresh:
            self.episode += 1
            self.values = self._realization(self.episode)
        self._fresh = False
        self._step, self._arm = 0, None

    def act(self, state: np.ndarray) -> float:
        self._fresh = False  # an episode is under way, even without a reset
        theta1 = float(state[0]) if self._arm is None else self._arm + float(wrap(state[0] - self._arm))
        self._arm = theta1
        u = (
            self.values[self._step % len(self.values)]
            - self.stiffness * theta1
            - self.damping * float(state[2])
        )
        self._step += 1
        return float(np.clip(u, -self.torque_limit, self.torque_limit))

    def __repr__(self) -> str:
        return (
            f"ExcitationPolicy({self.signal!r}, amplitude={self.amplitude:g}, band={self.band}, "
            f"arm_limit={self.arm_limit:g}, centring={self.centring:g}, seed={self.seed})"
        )


def _band(band: Sequence[float], dt: float) -> tuple[float, float]:
    try:
        f0, f1 = (float(f) for f in band)
    except (TypeError, ValueError):
        raise ValueError(f"band must be two frequencies (f_min, f_max) in Hz, got {band!r}") from None
    nyquist = 0.5 / dt
    if not 0 < f0 < f1 <= nyquist:
        raise ValueError(f"band must satisfy 0 < f_min < f_max <= {nyquist:g} Hz (Nyquist), got {band!r}")
    return f0, f1
