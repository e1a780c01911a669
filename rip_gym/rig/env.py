"""Layer 3: ``RotaryInvertedPendulumRig-v1``, a real rig (or the emulated one) behind the env's interface.

The action and observation spaces, the sensing (counts to angles, the velocity estimators,
the observation's layout) and the reward are the simulated env's, from the same code, so
every registered policy and stable-baselines3 model runs on it unchanged.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Iterator
from typing import Any

import gymnasium as gym
import numpy as np

from rip_gym.checks import real
from rip_gym.envs.common import action_space, check_action, check_options, check_seed
from rip_gym.model.actuator import TORQUE_LIMIT
from rip_gym.model.params import PendulumParams, get_params
from rip_gym.rig.device import Device, DeviceConfig, Reading, make_device
from rip_gym.rig.protocol import Flag, RigError
from rip_gym.rig.rest import rest_law
from rip_gym.sim.plant import VELOCITY_BOUND
from rip_gym.sim.sensors import DEFAULT_WASHOUT_CUTOFF, ESTIMATORS, count_angle_k, estimate_k, washout_pole
from rip_gym.sim.simulator import OBS_MODES, observation_space, observe_k, reward_k, reward_weight_values

__all__ = ["RigEnv"]

#: The pendulum's angle where the encoders are zeroed: hanging.
HANGING = -math.pi / 2
#: How long before a period's boundary the wait stops sleeping and spins (s): the spin takes
#: up what a sleep overshoots by; a longer one burns a core that the device's process (the
#: emulator on a small machine) may need. 1 ms and 0.3 ms missed as many deadlines here.
SPIN = 0.0003
#: The ways ``step`` holds the period (the class's ``hold``).
HOLDS = ("spin", "none")
#: The ways ``reset`` brings the rig to rest (the class's ``rest``).
RESTS = ("control", "wait")
#: The device clock's wrap (µs).
WRAP = 1 << 32


class RigEnv(gym.Env[np.ndarray, np.ndarray]):
    """Swing-up and balance on a rig: the simulated env's spaces, sensing and reward, in real time.

    Parameters
    ----------
    device : str or Device
        A URL (``socket://HOST:PORT``, ``serial:///dev/ttyACM0?baud=921600``, a plugin's
        ``NAME://...``; [`rip_gym.rig.device.make_device`][]) or a device. It is opened at
        the first ``reset`` and closed by ``close``.
    dt : float
        The control period (s) that ``step`` holds.
    torque_limit : float
        Torque (N·m) of action 1; the device is configured to saturate there.
    encoder_counts : int or (int, int)
        Counts per revolution of the arm's and the pendulum's encoders (the device refuses
        others than its own).
    velocity_estimator : {"washout", "euler"}
        As in the simulated env (``"exact"`` needs the true state, which a rig does not have),
        over the device's clock between readings.
    washout_cutoff : float
        rad/s, as in the simulated env.
    obs_mode : {"trig", "angles"}
        As in the simulated env.
    reward_weights : mapping or None
        As in the simulated env; the reward is that of the measured state.
    arm_limit : float or None
        |θ1| (rad) beyond which the episode ends (torque 0, ``info["stop"]``); None (default)
        for none, as in the simulated env, whose arm is unlimited: set the rig's cable's travel
        (NMPC + balancer on the emulated rig has taken the arm to 6.3 rad).
    speed_limit : float or None
        |velocity estimate| (rad/s) of either joint beyond which the episode ends.
    watchdog : float
        The device's watchdog (s).
    timeout_periods : int
        Periods without an answer after which the device is silent: torque 0, RigError.
    still_counts, still_time, still_timeout : int, float, float
        ``reset`` is done when neither joint moves by more than `still_counts` counts over
        `still_time` s, the rest law's, then over another `still_time` s with torque 0 on,
        and raises RigError after `still_timeout` s.
    rest : {"control", "wait"}
        How ``reset`` brings the rig to rest: ``"control"`` (default) with the rest law of
        the host's model ([`rip_gym.rig.rest`][]: the swing's energy taken out, the arm
        brought back to its zero, torque-limited), once this env has zeroed the encoders
        hanging (before, it does not know where hanging is, and waits); ``"wait"``: torque 0
        until the swing has died away.
    max_episode_steps : int or None
        Truncation when given to the class itself (``gym.make`` has its own).
    hold : {"spin", "none"}
        How ``step`` holds the period: ``"spin"`` (default) waits for the period's boundary,
        see the notes; ``"none"`` reads at once after sending the command, for a caller that
        paces the loop itself (a device that does, or a wrapper's own timing).
    params : str, PendulumParams, mapping or None
        The host's model of the rig ([`rip_gym.model.params.get_params`][]: a preset, a
        params file such as ``rip-gym identify --params-out`` writes, or overrides; None:
        ``"default"``), for a policy that builds itself on a simulation of the rig (ILC's
        trials; `simulated_kwargs`). The rig itself is not asked: its truth stays hidden.

    Notes
    -----
    ``step(action)`` sends the torque at once, waits for the period's boundary (a sleep to
    `SPIN` before it, then a spin on ``perf_counter``), and reads the device there; a
    step that comes after its boundary reads at once, counts a missed deadline and starts
    the periods anew from there. ``info``: ``period`` (s between the last two readings),
    ``round_trip`` (s, request to answer), ``missed`` (deadlines missed this episode),
    ``flags`` (the device's [`Flag`][rip_gym.rig.protocol.Flag] since the last step),
    ``torque`` (N·m, what the device applied), ``bad_crc`` (frames from it dropped so far),
    ``measured`` (θ1, θ2, θ̇1, θ̇2: the angles unwrapped, the velocity estimates; ``reset``'s
    info has it and the other readings' keys too), and ``stop``, the reason, on a step that
    ends the episode at a safety stop (the arm's limit, a speed, the device's own limit or its
    watchdog's torque 0). Torque 0 is sent on such a step, on any exception in a step or a
    reset, and on ``close``. A device that cannot be opened, refuses, or dies raises
    [`rip_gym.rig.protocol.RigError`][] with the device's own words.

    ``reset`` brings the rig to rest (``rest``), sends torque 0 once it is still, and zeroes
    the encoders there (hanging is θ2 = −π/2); ``reset(options={"zero": False})`` keeps the zero it had
    (another option is refused, as the simulated env refuses one).
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        device: str | Device,
        dt: float = 0.005,
        torque_limit: float = TORQUE_LIMIT,
        encoder_counts: int | tuple[int, int] = 1024,
        velocity_estimator: str = "washout",
        washout_cutoff: float = DEFAULT_WASHOUT_CUTOFF,
        obs_mode: str = "trig",
        reward_weights: dict[str, float] | None = None,
        arm_limit: float | None = None,
        speed_limit: float | None = VELOCITY_BOUND,
        watchdog: float = 0.05,
        timeout_periods: int = 10,
        still_counts: int = 1,
        still_time: float = 0.3,
        still_timeout: float = 60.0,
        max_episode_steps: int | None = None,
        hold: str = "spin",
        params: str | PendulumParams | dict[str, float] | None = None,
        rest: str = "control",
    ) -> None:
        counts = tuple(encoder_counts) if isinstance(encoder_counts, (tuple, list)) else (encoder_counts,) * 2
        config = DeviceConfig(dt, watchdog, torque_limit, counts, timeout_periods)
        self.device = device if isinstance(device, Device) else make_device(device, config)
        self.dt, self.torque_limit, self.counts = config.period, config.torque_limit, counts
        if velocity_estimator not in ("washout", "euler"):
            raise ValueError(
                f"unknown velocity_estimator {velocity_estimator!r} for a rig; allowed: washout, euler"
            )
        if obs_mode not in OBS_MODES:
            raise ValueError(f"unknown obs_mode {obs_mode!r}; allowed: {list(OBS_MODES)}")
        if hold not in HOLDS:
            raise ValueError(f"unknown hold {hold!r}; allowed: {', '.join(HOLDS)}")
        if rest not in RESTS:
            raise ValueError(f"unknown rest {rest!r}; allowed: {', '.join(RESTS)}")
        self.velocity_estimator, self.obs_mode, self.hold = velocity_estimator, obs_mode, hold
        self.params = get_params(params)
        self.rest = rest
        self._rest_law = rest_law(self.params, config.period, config.torque_limit)
        self._zeroed = False
        self.reward_weights = reward_weights
        self.washout_cutoff = real("washout_cutoff", washout_cutoff, 0.0, strict=True)
        self.weights = np.array(reward_weight_values(reward_weights))
        self.arm_limit = None if arm_limit is None else real("arm_limit", arm_limit, 0.0, strict=True)
        self.speed_limit = None if speed_limit is None else real("speed_limit", speed_limit, 0.0, strict=True)
        self.still_counts = real("still_counts", still_counts, 0, integer=True)
        self.still_time = real("still_time", still_time, 0.0, strict=True)
        self.still_timeout = real("still_timeout", still_timeout, 0.0, strict=True)
        self.max_episode_steps = max_episode_steps
        self.action_space = action_space()
        self.observation_space = observation_space(obs_mode)
        self._open = False
        self._obs = np.zeros(self.observation_space.shape, dtype=np.float32)
        self._warm_up()

    def _warm_up(self) -> None:
        """Call the compiled sensing and reward once: their first calls load them (tens of ms),
        which a step's period has no room for."""
        estimate_k(0.0, 0.0, 0.0, 0.0, ESTIMATORS[self.velocity_estimator], 0.5, self.dt)
        observe_k(0.0, HANGING, 0.0, 0.0, OBS_MODES[self.obs_mode], np.empty_like(self._obs))
        reward_k(self.weights, 0.0, HANGING, 0.0, 0.0, 0.0)
        count_angle_k(0, self.counts[0])

    def simulated_kwargs(self) -> dict[str, Any]:
        """The simulated env's keywords of this rig as the host models it: the model's
        parameters, the rig's period, torque limit, encoders, sensing and reward."""
        return {
            "params": self.params.as_dict(),
            "dt": self.dt,
            "torque_limit": self.torque_limit,
            "encoder_counts": self.counts,
            "velocity_estimator": self.velocity_estimator,
            "washout_cutoff": self.washout_cutoff,
            "obs_mode": self.obs_mode,
            "reward_weights": self.reward_weights,
        }

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        zero = check_options(options, ("zero",)).get("zero", True)
        if not isinstance(zero, bool):
            raise ValueError(f"options['zero'] must be True (zero the encoders) or False, got {zero!r}")
        super().reset(seed=check_seed(seed))
        with self._torque_0_on_error():
            if not self._open:
                self.device.open()
                self._open = True
            reading = self._come_to_rest()
            if zero:
                reading = self.device.zero_encoders()
                self._zeroed = True
        self._elapsed, self._missed = 0, 0
        self._y = self._angles(reading)
        self._v = np.zeros(2)
        self._last = reading
        self._boundary = self._read_at = time.perf_counter()
        self._boundary += self.dt
        return self._observe(), self._info(reading, 0.0)

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if not self._open:
            raise RuntimeError("call reset() before step()")
        a = min(max(float(check_action(action, (1,))[0]), -1.0), 1.0)
        with self._torque_0_on_error():
            self.device.write(a * self.torque_limit)
            if self.hold == "spin":
                if time.perf_counter() > self._boundary:
                    self._missed += 1
                    self._boundary = time.perf_counter()
                _wait_until(self._boundary)
            read_at = time.perf_counter()
            reading = self.device.read()
        period, self._read_at = read_at - self._read_at, read_at
        self._boundary += self.dt
        self._sense(reading)
        th1, th2 = self._y
        reward = float(reward_k(self.weights, th1, th2, self._v[0], self._v[1], a))
        info = self._info(reading, period)
        stop = self._limit(reading)
        if stop is not None:
            self.device.write(0.0)
            info["stop"] = stop
        self._elapsed += 1
        truncated = self.max_episode_steps is not None and self._elapsed >= self.max_episode_steps
        return self._observe(), reward, stop is not None, truncated, info

    def close(self) -> None:
        if self._open:
            self._open = False
            self.device.close()

    @contextlib.contextmanager
    def _torque_0_on_error(self) -> Iterator[None]:
        """Send torque 0 when an exception leaves the block (the exception goes on)."""
        try:
            yield
        except BaseException:
            self.device.stop()
            raise

    def _angles(self, reading: Reading) -> np.ndarray:
        c1, c2 = reading.counts
        return np.array([count_angle_k(c1, self.counts[0]), count_angle_k(c2, self.counts[1]) + HANGING])

    def _sense(self, reading: Reading) -> None:
        """The readings' angles and the velocity estimates over the device's clock since the last."""
        y = self._angles(reading)
        h = ((reading.device_us - self._last.device_us) % WRAP) * 1e-6
        if h > 0.0:  # the same sample again (no tick of the device in between) says nothing new
            estimator, pole = ESTIMATORS[self.velocity_estimator], washout_pole(self.washout_cutoff, h)
            v = [estimate_k(y[j], self._y[j], self._v[j], 0.0, estimator, pole, h) for j in (0, 1)]
            self._v = np.array(v)
        self._y, self._last = y, reading

    def _observe(self) -> np.ndarray:
        obs = np.empty_like(self._obs)
        observe_k(self._y[0], self._y[1], self._v[0], self._v[1], OBS_MODES[self.obs_mode], obs)
        return obs

    def _limit(self, reading: Reading) -> str | None:
        """Why the episode ends here, or None."""
        if reading.flags & Flag.LIMIT:
            return "the device's arm limit"
        if reading.flags & Flag.WATCHDOG:
            return f"the device's watchdog: no command for {self.device.config.watchdog * 1e3:g} ms, torque 0"
        if self.arm_limit is not None and abs(self._y[0]) > self.arm_limit:
            return f"arm angle {self._y[0]:.3f} rad beyond arm_limit {self.arm_limit:g}"
        fastest = int(np.argmax(np.abs(self._v)))
        if self.speed_limit is not None and abs(self._v[fastest]) > self.speed_limit:
            joint = ("arm", "pendulum")[fastest]
            return f"{joint} speed {self._v[fastest]:.1f} rad/s beyond speed_limit {self.speed_limit:g}"
        return None

    def _info(self, reading: Reading, period: float) -> dict[str, Any]:
        return {
            "period": period,
            "round_trip": reading.round_trip,
            "missed": self._missed,
            "flags": reading.flags,
            "torque": reading.torque,
            "device_us": reading.device_us,
            "bad_crc": getattr(self.device, "bad_crc", 0),
            "measured": np.array([*self._y, *self._v]),
        }

    def _come_to_rest(self) -> Reading:
        """The rest law's torque (or 0) each period until neither joint moved by more than
        still_counts over still_time, and then over another still_time with torque 0 on; the last
        reading. The law's last torque, switched off, leaves the arm to stop on its friction,
        which can hand the pendulum a swing of a count or two more: the torque-0 window sees it,
        and the law takes over again."""
        control = self.rest == "control" and self._zeroed
        reading = self.device.read()
        start = boundary = time.perf_counter()
        self._y, self._v, self._last = self._angles(reading), np.zeros(2), reading
        window, holding = [(start, reading.counts)], control
        while True:
            self.device.write(self._rest_law(np.array([*self._y, *self._v])) if holding else 0.0)
            boundary = max(boundary + self.dt, time.perf_counter())
            _wait_until(boundary)
            reading, now = self.device.read(), time.perf_counter()
            self._sense(reading)
            window.append((now, reading.counts))
            # the last reading before still_time ago stays: readings further apart than still_time span it
            while len(window) > 1 and window[1][0] <= now - self.still_time:
                window.pop(0)
            spread = np.ptp([c for _, c in window], axis=0)
            if spread.max() > self.still_counts:
                holding = control
            elif now - window[0][0] >= self.still_time * 0.99:
                if not holding:
                    return reading
                holding, window = False, [(now, reading.counts)]
            if now - start > self.still_timeout:
                state = ", ".join(f"{v:.3f}" for v in (*self._y, *self._v))
                raise RigError(
                    f"the rig did not come to rest within still_timeout = {self.still_timeout:g} s (it moved "
                    f"{spread.max()} counts in the last {self.still_time:g} s, still_counts = {self.still_counts}; "
                    f"reached θ1, θ2, θ̇1, θ̇2 = {state}); allowed: a longer still_timeout, or more still_counts"
                )


def _wait_until(t: float) -> None:
    """Return at perf_counter() >= t: sleep to SPIN before it, then spin."""
    left = t - time.perf_counter() - SPIN
    if left > 0:
        time.sleep(left)
    while time.perf_counter() < t:
        pass
