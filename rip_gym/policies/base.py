"""Layer 4: the policy interface shared by every controller and every stable-baselines3 model.

A policy maps an observation of the env to the env's normalized action:

    action, state = policy.predict(observation, state=None, episode_start=None, deterministic=True)

exactly as ``stable_baselines3`` models do, so classical controllers and RL baselines
run through the same evaluation loop; ``reset()`` is called at each episode start.
Controllers are built from the env they will run in and read ``dt``, the torque limit
and the observation layout from it.

A policy whose class says ``batched = True`` also takes a batch, as stable-baselines3's
models do: observations (n, obs_dim) and ``episode_start`` (n,) give actions (n, 1),
one env per row (a True in ``episode_start`` resets that env's internal state). The
built-in controllers are [`BatchPolicy`][rip_gym.policies.base.BatchPolicy]: their per-env state lives in arrays of n
rows and one compiled kernel steps them all, so the single env is the batch of one and
a batch gives every env exactly the numbers it gets alone.
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import gymnasium as gym
import numba
import numpy as np

from rip_gym.checks import batch_resized
from rip_gym.model.actuator import ACTUATOR_KEYS, get_actuator
from rip_gym.model.angles import wrap
from rip_gym.model.elementary import atan2, sincos
from rip_gym.model.params import PendulumParams
from rip_gym.model.prediction import told_batch_k, told_config, told_push_batch_k, told_rows

__all__ = [
    "BatchPolicy",
    "Policy",
    "PolicyUnavailable",
    "ZeroPolicy",
    "env_settings",
    "episode_starts",
    "observation_to_state",
    "observations_to_states",
    "state_to_observation",
    "told_actuator",
    "warm_up",
]

_OBS_SIZES = {"angles": 4, "trig": 6}


class PolicyUnavailable(ValueError):
    """A policy that cannot be built on this machine: a model or run file it needs is missing.

    ``rip-gym compare`` reports such a policy as skipped (as it does one whose package is
    not installed, an ``ImportError``) rather than failed.
    """


def env_settings(env: gym.Env) -> tuple[float, float, str]:
    """(dt, torque_limit, obs_mode) of a rip-gym env, through any wrappers."""
    base = env.unwrapped
    for name in ("dt", "torque_limit", "obs_mode"):
        if not hasattr(base, name):
            raise TypeError(f"{type(base).__name__} is not a rip-gym environment: it has no {name!r}")
    return base.dt, base.torque_limit, base.obs_mode


def told_actuator(actuator: Any, env: gym.Env) -> dict[str, float] | None:
    """The actuator a policy is told: None (not told), a mapping, a params file (``.json``,
    its ``"actuator"`` section) or ``"env"``, the env's own ``action_delay``, ``torque_lag``
    and ``sensor_delay`` ([`rip_gym.model.actuator.get_actuator`][]). One of all zeros is
    None: nothing is in flight, and the policy is the untold one, bit for bit.

    Raises
    ------
    ValueError
        As [`get_actuator`][rip_gym.model.actuator.get_actuator] and
        [`told_config`][rip_gym.model.prediction.told_config] (at the env's period) say, or for
        ``"env"`` with an env that does not say its actuator (a rig).
    """
    if actuator is None:
        return None
    if isinstance(actuator, str) and actuator == "env":
        sim = getattr(env.unwrapped, "sim", None)
        if sim is None:
            raise ValueError(
                f"actuator='env': {type(env.unwrapped).__name__} does not say its actuator; allowed: "
                f"a mapping of {', '.join(ACTUATOR_KEYS)} (s) or a params file with an 'actuator' section"
            )
        actuator = {key: getattr(sim, key) for key in ACTUATOR_KEYS}
    spec = get_actuator(actuator)
    told_config(spec, env_settings(env)[0], 1, 1.0)  # its delays checked against the env's period
    return spec if any(spec.values()) else None


def observations_to_states(observations: np.ndarray, obs_mode: str) -> np.ndarray:
    """Measured (θ1, θ2, θ̇1, θ̇2) (n, 4) from observations (n, obs_dim) or one (obs_dim,) (n = 1).

    Raises
    ------
    ValueError
        If the observations have the wrong shape for `obs_mode` or are not finite.
    """
    size = _OBS_SIZES.get(obs_mode)
    if size is None:
        raise ValueError(f"unknown obs_mode {obs_mode!r}; allowed: {list(_OBS_SIZES)}")
    obs = np.asarray(observations, dtype=np.float64)
    if obs.shape != (size,) and not (obs.ndim == 2 and obs.shape[1] == size):
        raise ValueError(
            f"observation must have shape ({size},) or (n, {size}) for obs_mode={obs_mode!r}, got {obs.shape}"
        )
    if not np.all(np.isfinite(obs)):
        raise ValueError(f"observation must be finite, got {obs}")
    obs = obs.reshape(-1, size)
    if obs_mode == "angles":
        return obs.copy()
    states = np.empty((len(obs), 4))
    _trig_to_states_k(obs, states)
    return states


@numba.njit(cache=True)
def _trig_to_states_k(obs, states):  # one compiled loop: a step's atan2s cost no NumPy calls
    for i in range(obs.shape[0]):
        states[i, 0] = atan2(obs[i, 1], obs[i, 0])
        states[i, 1] = atan2(obs[i, 3], obs[i, 2])
        states[i, 2] = obs[i, 4]
        states[i, 3] = obs[i, 5]


def observation_to_state(observation: np.ndarray, obs_mode: str) -> np.ndarray:
    """Measured (θ1, θ2, θ̇1, θ̇2) from one observation; angles in [−π, π).

    Raises
    ------
    ValueError
        If the observation has the wrong shape for `obs_mode` or is not finite.
    """
    size = _OBS_SIZES.get(obs_mode)
    if size is not None and np.shape(observation) != (size,):
        raise ValueError(
            f"observation must have shape ({size},) for obs_mode={obs_mode!r}, got {np.shape(observation)}"
        )
    return observations_to_states(observation, obs_mode)[0]


def state_to_observation(state: np.ndarray, obs_mode: str) -> np.ndarray:
    """The observation (float32) that a measured (θ1, θ2, θ̇1, θ̇2) gives; the inverse of
    [`observation_to_state`][rip_gym.policies.base.observation_to_state] up to angle wrapping."""
    th1, th2, w1, w2 = np.asarray(state, dtype=np.float64)
    if obs_mode == "trig":
        (s1, c1), (s2, c2) = sincos(th1), sincos(th2)
        obs = [c1, s1, c2, s2, w1, w2]
    elif obs_mode == "angles":
        obs = [th1, th2, w1, w2]
        obs[:2] = wrap(obs[:2])
    else:
        raise ValueError(f"unknown obs_mode {obs_mode!r}; allowed: ['angles', 'trig']")
    return np.asarray(obs, dtype=np.float32)


def warm_up(policy: Any, obs_mode: str) -> None:
    """Take `policy`'s first prediction, then reset it: before a real-time loop's clock runs.

    A first ``predict`` loads or compiles what the policy runs (its numba kernels, a
    network's graph), tens of milliseconds that would otherwise miss a rig's first periods.
    It predicts for the pendulum hanging at rest, then ``reset`` forgets that sample.
    """
    policy.predict(state_to_observation(np.array([0.0, -np.pi / 2, 0.0, 0.0]), obs_mode))
    policy.reset()


def episode_starts(episode_start: np.ndarray | bool | None, n: int) -> np.ndarray:
    """``episode_start`` of a predict as a bool array (n,): None is no start, a scalar is for all.

    Raises
    ------
    ValueError
        If it has neither n entries nor one.
    """
    if episode_start is None:
        return np.zeros(n, dtype=bool)
    starts = np.asarray(episode_start, dtype=bool).reshape(-1)
    if starts.size == 1:
        return np.full(n, bool(starts[0]))
    if starts.shape != (n,):
        raise ValueError(f"episode_start must have one entry per observation ({n}), got shape {starts.shape}")
    return starts


class Policy:
    """Base class of the controllers: ``predict`` and ``reset`` as stable-baselines3's.

    Subclasses implement [`act`][rip_gym.policies.base.Policy.act], from the measured state (θ1, θ2, θ̇1, θ̇2) to the
    torque in N·m; the base turns observations into states and torques into the
    env's normalized, clipped action.

    Attributes
    ----------
    batched : bool
        Whether [`predict`][rip_gym.policies.base.Policy.predict] takes a batch of observations (n, obs_dim); False here,
        so a subclass that implements [`act`][rip_gym.policies.base.Policy.act] controls one env.
    """

    batched: bool = False

    def __init__(self, env: gym.Env) -> None:
        self.dt, self.torque_limit, self.obs_mode = env_settings(env)

    def reset(self) -> None:
        """Forget everything of the previous episode."""

    def act(self, state: np.ndarray) -> float:
        """Torque (N·m) for the measured state (θ1, θ2, θ̇1, θ̇2)."""
        raise NotImplementedError

    def actions(self, torques: np.ndarray) -> np.ndarray:
        """The env's normalized actions (float32, clipped to [−1, 1]) of torques (N·m), same shape."""
        return np.clip((np.asarray(torques, dtype=np.float64) / self.torque_limit).astype(np.float32), -1.0, 1.0)

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        """Normalized action (1,) for one observation, as stable-baselines3's predict."""
        if episode_start is not None and np.any(episode_start):
            self.reset()
        torque = self.act(observation_to_state(observation, self.obs_mode))
        action = self.actions(np.array([torque]))
        return action, state


def _worker() -> ThreadPoolExecutor:
    """The one worker thread that takes the second part of every split batch."""
    global _POOL
    if _POOL is None:
        _POOL = ThreadPoolExecutor(max_workers=1, thread_name_prefix="rip-gym-policy")
    return _POOL


_POOL: ThreadPoolExecutor | None = None


class BatchPolicy(Policy):
    """A policy of n envs at once, one compiled kernel for all of them (``batched = True``).

    The per-env state is held in arrays of `num_envs` rows (`_allocate`), and
    `_compute` gives the torques of every row in one call; [`act`][rip_gym.policies.base.BatchPolicy.act], the
    single-env interface, is the batch of one, so a batch and n single envs compute the
    same numbers. The batch may change its size only where every env starts an episode
    (or before the first step after a reset).

    Subclasses implement `_allocate` and `_compute`.

    A policy told its actuator ([`tell`][rip_gym.policies.base.BatchPolicy.tell]) computes its torques
    from the predicted states, (n, 5): the state and the lag's torque at the instant the
    command acts.

    Attributes
    ----------
    num_envs : int
        Rows of the internal state: the batch size of the last [`predict`][rip_gym.policies.base.BatchPolicy.predict] (1 after
        [`reset`][rip_gym.policies.base.BatchPolicy.reset]).
    predicted : (n, 5) ndarray
        Told its actuator: the states (θ1, θ2, θ̇1, θ̇2) and the lag's torque (N·m) it
        predicted in the last sample for the instant each env's command acts.
    parallel_from : float
        From this many envs on, [`run_split`][rip_gym.policies.base.BatchPolicy.run_split] steps the batch on two threads.
    """

    batched = True
    parallel_from: float = np.inf
    #: The actuator the policy is told ([`tell`][rip_gym.policies.base.BatchPolicy.tell]); None: not told.
    actuator: dict[str, float] | None = None
    #: The prediction's model and constants ``(k, tc, ti)`` ([`rip_gym.model.prediction`][]), if it predicts.
    _told: tuple | None = None

    def tell(self, env: gym.Env, actuator: Any, params: PendulumParams) -> None:
        """Tell the policy its actuator ([`told_actuator`][rip_gym.policies.base.told_actuator]): from then on it
        acts on the state it predicts, with the model `params`, for the instant its command
        acts ([`rip_gym.model.prediction`][]); the prediction's state row has the lag's torque
        then as a fifth column. The RK4 substeps are the env's (2 where it has none, a rig).
        """
        self.actuator = told_actuator(actuator, env)
        self._told = None
        if self.actuator is not None:
            substeps = getattr(getattr(env.unwrapped, "sim", None), "substeps", 2)
            self._told = (params.packed(), *told_config(self.actuator, self.dt, substeps, self.torque_limit))

    def reset(self) -> None:
        """Forget everything: back to one env at the start of an episode."""
        self._allocate(1)

    def _allocate(self, n: int) -> None:
        """Make the internal state of n envs, each at the start of an episode."""
        self.num_envs = n
        self._fresh = True
        if self._told is not None:
            self._told_rows = told_rows(self._told[2], n)
            self.predicted = np.full((n, 5), np.nan)

    def _compute(self, states: np.ndarray, starts: np.ndarray, torques: np.ndarray) -> None:
        """Write the torques (n,) (N·m) for the measured states (n, 4), resetting the envs in `starts` first."""
        raise NotImplementedError

    def act_batch(self, states: np.ndarray, starts: np.ndarray) -> np.ndarray:
        """Torques (n,) (N·m) for the measured (θ1, θ2, θ̇1, θ̇2) of n envs (n, 4).

        Parameters
        ----------
        states : (n, 4) float64 array
            Finite measured states, one env per row.
        starts : (n,) bool array
            True for an env at the start of an episode: its internal state is reset first.

        Raises
        ------
        ValueError
            If n differs from `num_envs` while some env does not start an episode.
        """
        n = len(states)
        if batch_resized("the policy", self.num_envs, n, starts, self._fresh):
            self._allocate(n)
        self._fresh = False
        torques = np.empty(n)
        states = np.ascontiguousarray(states, dtype=np.float64)
        if self._told is None:
            self._compute(states, starts, torques)
            return torques
        k, tc, ti = self._told
        told_batch_k(k, tc, ti, self._told_rows, states, starts, self.predicted)
        self._compute(self.predicted, starts, torques)
        told_push_batch_k(tc, ti, self._told_rows, torques)
        return torques

    def act(self, state: np.ndarray) -> float:
        """Torque (N·m) for one measured (θ1, θ2, θ̇1, θ̇2): the batch of one.

        Raises
        ------
        ValueError
            If the state does not have 4 finite entries, or the policy holds a batch of
            more than one env (call [`reset`][rip_gym.policies.base.BatchPolicy.reset] first).
        """
        s = np.asarray(state, dtype=np.float64)
        if s.shape != (4,) or not np.all(np.isfinite(s)):
            raise ValueError(f"state must have shape (4,): 4 finite numbers (θ1, θ2, θ̇1, θ̇2), got {state!r}")
        return float(self.act_batch(s.reshape(1, 4), np.zeros(1, dtype=bool))[0])

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        """Normalized actions (n, 1) for observations (n, obs_dim), or (1,) for one (obs_dim,)."""
        states = observations_to_states(observation, self.obs_mode)
        torques = self.act_batch(states, episode_starts(episode_start, len(states)))
        actions = self.actions(torques)
        return (actions if np.ndim(observation) == 1 else actions.reshape(-1, 1)), state

    def _kernel_data(self, thread: int) -> tuple:
        """The arguments of this policy's compiled kernels for `thread` (0 or 1): its
        constants, its per-env rows and the thread's own work arrays, as a kernel unpacks them."""
        return ()

    def run_split(self, kernel: Callable[..., Any], *batch: np.ndarray) -> None:
        """Run a compiled batch kernel, on two threads from `parallel_from` envs on.

        ``kernel(*self._kernel_data(t), *batch, t, threads)`` steps the envs t,
        t + threads, …; the kernel releases the GIL (``nogil``). Interleaved rows share
        the load of envs that cost unequally (an NMPC swing-up next to a cheap
        balancer), and the threads block, not spin, while they wait, so a core taken by
        another process costs at most the gain.
        """
        if len(batch[0]) < self.parallel_from:
            kernel(*self._kernel_data(0), *batch, 0, 1)
            return
        other = _worker().submit(kernel, *self._kernel_data(1), *batch, 1, 2)
        kernel(*self._kernel_data(0), *batch, 0, 2)
        other.result()


class ZeroPolicy(BatchPolicy):
    """No input: the pendulum stays hanging (the comparison's floor)."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.reset()

    def _compute(self, states: np.ndarray, starts: np.ndarray, torques: np.ndarray) -> None:
        torques[:] = 0.0
