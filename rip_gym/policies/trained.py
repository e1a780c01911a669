"""Layer 4: trained stable-baselines3 models as policies, and the models shipped beside this module.

A model is used through the same ``predict`` as every controller; [`shipped_model`][rip_gym.policies.trained.shipped_model]
makes the registry's ``sac``, ``ppo``, ``td3`` and ``sac-robust`` factories. stable-baselines3 is
imported only when a model is loaded, so the registry stays light.

A model trained with the env's ``history`` keyword runs on a plain env too: the policy then
keeps the history itself ([`rip_gym.sim.history.History`][], the env's own layout), from the
observations it is given and the actions it returns, so that it sees what it saw in training.
The history is read from the run's settings beside the model: ``NAME.json`` beside
``NAME.zip``, or the ``config.json`` that ``rip-gym train`` writes beside ``model.zip``.
"""

from __future__ import annotations

import json
import os
import pathlib
import zipfile
from collections.abc import Callable, Mapping
from typing import Any

import gymnasium as gym
import numpy as np

from rip_gym.checks import batch_resized
from rip_gym.policies.base import Policy, PolicyUnavailable, episode_starts, state_to_observation
from rip_gym.sim.history import History, check_history

__all__ = [
    "ALGORITHMS",
    "MODELS_DIR",
    "SB3Policy",
    "algorithm_class",
    "check_algorithm",
    "load_sb3_policy",
    "run_history",
    "saved_algorithm",
    "shipped_model",
]

ALGORITHMS = ("ppo", "sac", "td3")
#: Shipped models, ``rip_gym/policies/models/<algo>.zip``: package data, in every install
#: (a wheel's too), so that nothing is fetched.
MODELS_DIR = pathlib.Path(__file__).resolve().parent / "models"


def check_algorithm(algo: str) -> str:
    """`algo` if it is one of `ALGORITHMS`; else a ValueError listing them."""
    if algo not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {algo!r}; allowed: {list(ALGORITHMS)}")
    return algo


def algorithm_class(algo: str) -> type:
    """The stable-baselines3 class of `algo` (``"ppo"``, ``"sac"`` or ``"td3"``).

    Raises
    ------
    ValueError
        For another name; the message lists the allowed ones.
    """
    import stable_baselines3

    return getattr(stable_baselines3, check_algorithm(algo).upper())


class SB3Policy(Policy):
    """A stable-baselines3 model under the policy interface; ``predict`` is the model's.

    Parameters
    ----------
    model : stable_baselines3 BaseAlgorithm
        A trained model whose observation space is that of `env`.
    env : gym.Env
        The rip-gym env it will control.
    history : int, mapping or None
        The env's ``history`` keyword the model was trained with. On an env without it
        (whose observations are the model's less the history) the policy keeps the history
        itself; on an env with it, or None, the observations go to the model as they are.

    Raises
    ------
    ValueError
        If the model's observation or action space differs from the env's, with the
        history kept by the policy if one is given (e.g. a model trained with
        ``obs_mode="trig"`` on an ``"angles"`` env).
    """

    #: The model's predict takes a batch (n, obs_dim); its actions need not be, bit for
    #: bit, those of one observation at a time (a matrix product's rounding may depend on
    #: the batch size): see tests/test_policy_batch.py for what this machine gives.
    batched = True

    def __init__(self, model: Any, env: gym.Env, history: int | Mapping[str, int] | None = None) -> None:
        super().__init__(env)
        size = env.observation_space.shape[0]
        kept = History(size, *check_history(history))
        #: The history the policy keeps itself, or None (the env's observations are the model's).
        self.history = kept if kept.width > size and model.observation_space.shape == (kept.width,) else None
        for name in ("observation_space", "action_space"):
            ours, theirs = getattr(model, name), getattr(env, name)
            width = (self.history.width,) if name == "observation_space" and self.history else theirs.shape
            if ours.shape != width:
                raise ValueError(
                    f"the model's {name} {ours} does not match the env's {theirs} "
                    f"(obs_mode {self.obs_mode!r}, history {history!r})"
                )
        self.model = model
        self._rows: np.ndarray | None = None  # the kept history's observations, one row per env
        self._sent = np.zeros(0)  # the actions of the last predict
        self._mean_action = _mean_action(model.policy)
        self._device = model.policy.device

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        """The model's ``predict``: normalized actions (n, 1) for observations (n, obs_dim), (1,) for one.

        A deterministic action of a policy whose mode is its mean (SAC's, TD3's, PPO's with a
        Gaussian) skips the distribution objects and the switch to eval mode on every call
        (together most of a step's time); its bits are those of ``model.predict``.

        It runs on one thread: torch's second thread gains at most a fifth on these small
        networks on an idle machine, and its OpenMP workers, spinning while another process
        holds a core, made a batch of 1000 take 50 ms instead of 1 ms on 2 loaded cores.
        """
        import torch

        if self.history is not None:
            sensed = np.asarray(observation, dtype=np.float32)
            observation = self._with_history(sensed, episode_start)
        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            if not deterministic or self._mean_action is None or state is not None:
                action, state = self.model.predict(
                    observation, state=state, episode_start=episode_start, deterministic=deterministic
                )
            else:
                action = self._predict_mean(observation)
        finally:
            torch.set_num_threads(threads)
        if self.history is not None:
            self._sent = np.asarray(action, dtype=np.float64).reshape(-1)
        return action, state

    def reset(self) -> None:
        """Forget the kept history: every env starts an episode at the next ``predict``."""
        self._rows = None

    def _with_history(self, sensed: np.ndarray, episode_start: Any) -> np.ndarray:
        """The observations `sensed` (n, size) or (size,) with the kept history, as the model's input;
        the envs that start an episode (or all, after `reset` or on a new batch size) start it afresh."""
        rows = sensed.reshape(-1, self.history.size)
        starts = episode_starts(episode_start, len(rows))
        held = 0 if self._rows is None else len(self._rows)
        if batch_resized("the policy's history", held, len(rows), starts, self._rows is None):
            self._rows = np.zeros((len(rows), self.history.width), dtype=np.float32)
            starts = np.ones(len(rows), bool)
        else:  # what the env does on a step: the actions sent last, the observations they led to
            self.history.advance(self._rows, self._sent, rows)
        for i in np.flatnonzero(starts):
            self.history.reset(self._rows, i, rows[i])
        return self._rows.copy() if sensed.ndim == 2 else self._rows[0].copy()

    def _predict_mean(self, observation: np.ndarray) -> np.ndarray:
        import torch
        from stable_baselines3.common.utils import is_vectorized_observation

        policy = self.model.policy
        if policy.training:
            policy.set_training_mode(False)
        # obs_to_tensor's steps for a flat Box, but with the device found once, not per call
        observation = np.array(observation)
        vectorized = is_vectorized_observation(observation, policy.observation_space)
        obs = torch.as_tensor(observation.reshape((-1, *policy.observation_space.shape)), device=self._device)
        with torch.no_grad():
            actions = self._mean_action(obs).cpu().numpy().reshape((-1, *policy.action_space.shape))
        # as BasePolicy.predict finishes a Box action
        if policy.squash_output:
            actions = policy.unscale_action(actions)
        else:
            actions = np.clip(actions, policy.action_space.low, policy.action_space.high)
        return actions if vectorized else actions.squeeze(axis=0)

    def act(self, state: np.ndarray) -> float:
        """Torque (N·m) of the deterministic policy at the measured (θ1, θ2, θ̇1, θ̇2)."""
        action, _ = self.predict(state_to_observation(state, self.obs_mode))
        return float(np.clip(action[0], -1.0, 1.0)) * self.torque_limit

    def __repr__(self) -> str:
        return f"SB3Policy({type(self.model).__name__})"


def _mean_action(policy: Any) -> Callable[[Any], Any] | None:
    """The forward pass of `policy`'s deterministic action, the mean of its distribution, or None.

    The same modules in the same order as stable-baselines3's ``_predict`` with
    ``deterministic=True`` (so the same bits), for the policies whose mode is that mean:
    SAC's (squashed by tanh), TD3's, and an actor-critic's (PPO, A2C) with a diagonal
    Gaussian, observing a flat Box; None for the others (gSDE, other distributions or
    observation spaces).
    """
    import torch
    from stable_baselines3.common.distributions import DiagGaussianDistribution
    from stable_baselines3.common.policies import ActorCriticPolicy, BaseModel
    from stable_baselines3.common.preprocessing import is_image_space
    from stable_baselines3.sac.policies import SACPolicy
    from stable_baselines3.td3.policies import TD3Policy

    if type(policy.observation_space) is not gym.spaces.Box or is_image_space(policy.observation_space):
        return None
    if isinstance(policy, SACPolicy) and not policy.actor.use_sde:
        actor = policy.actor
        return lambda obs: torch.tanh(actor.mu(actor.latent_pi(actor.extract_features(obs, actor.features_extractor))))
    if isinstance(policy, TD3Policy):
        return policy.actor
    if isinstance(policy, ActorCriticPolicy) and type(policy.action_dist) is DiagGaussianDistribution:
        def mean(obs: Any) -> Any:
            features = BaseModel.extract_features(policy, obs, policy.pi_features_extractor)
            return policy.action_net(policy.mlp_extractor.forward_actor(features))
        return mean
    return None


def saved_algorithm(path: pathlib.Path) -> str:
    """The algorithm a saved model belongs to, from its policy class's module."""
    with zipfile.ZipFile(path) as archive:
        data = json.loads(archive.read("data"))
    module = data.get("policy_class", {}).get("__module__", "")
    for algo in ALGORITHMS:
        if f".{algo}." in f".{module}.":
            return algo
    raise ValueError(f"cannot tell the algorithm of {path} (policy module {module!r}); pass algo=")


def run_history(path: str | os.PathLike[str]) -> Any:
    """The env's ``history`` keyword of the run that saved the model `path`, or None: from
    ``NAME.json`` beside ``NAME.zip``, else from ``config.json`` in its folder (``rip-gym
    train``'s), else None (no file, or a run without a history)."""
    path = pathlib.Path(path)
    for settings in (path.with_suffix(".json"), path.parent / "config.json"):
        if settings.is_file():
            return json.loads(settings.read_text()).get("env", {}).get("history")
    return None


def load_sb3_policy(
    path: str | os.PathLike[str], env: gym.Env, algo: str | None = None, history: Any = None
) -> SB3Policy:
    """Load a saved stable-baselines3 model as a policy for `env`.

    Parameters
    ----------
    path : path-like
        A ``.zip`` written by ``model.save`` (``rip-gym train`` writes ``model.zip``).
    env : gym.Env
        The rip-gym env to control; its observation space must be the model's (less the
        history, which the policy then keeps).
    algo : {"ppo", "sac", "td3"} or None
        The algorithm; None reads it from the file.
    history : int, mapping or None
        The env's ``history`` keyword of the training; None reads it with
        [`run_history`][rip_gym.policies.trained.run_history].

    Raises
    ------
    PolicyUnavailable
        If the file does not exist (a ValueError).
    ValueError
        If its algorithm or spaces do not fit.
    """
    path = pathlib.Path(path)
    if not path.is_file():
        raise PolicyUnavailable(f"no model file {path}; train one with `rip-gym train` or pass path=")
    model = algorithm_class(algo or saved_algorithm(path)).load(path, device="cpu")
    return SB3Policy(model, env, run_history(path) if history is None else history)


def shipped_model(algo: str, name: str | None = None) -> Callable[..., SB3Policy]:
    """A registry factory ``(env, path=None) -> SB3Policy`` of ``MODELS_DIR/<name>.zip``
    (`name` defaults to `algo`), with the history of ``<name>.json`` if the model has one."""
    check_algorithm(algo)
    name = algo if name is None else name

    def factory(env: gym.Env, path: str | os.PathLike[str] | None = None) -> SB3Policy:
        return load_sb3_policy(MODELS_DIR / f"{name}.zip" if path is None else path, env, algo)

    factory.__name__ = factory.__qualname__ = f"shipped_model({name!r})"
    factory.__doc__ = f"The shipped {algo.upper()} model, {name}.zip of MODELS_DIR (or `path`), as a policy."
    # part of what decides its results (a cache key)
    settings = (MODELS_DIR / f"{name}.json",) if name != algo else ()
    factory.data_files = (MODELS_DIR / f"{name}.zip", *settings)
    return factory


load_sac, load_ppo, load_td3 = (shipped_model(a) for a in ("sac", "ppo", "td3"))
#: SAC trained with an observation history under randomized delay, lag and friction, pushes and noise
#: (``sac-robust.zip``, ``.json``).
load_sac_robust = shipped_model("sac", "sac-robust")
