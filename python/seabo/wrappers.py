"""Gymnasium wrappers whose reward is SEABO's, computed by the Rust kernel.

Example:
    >>> import gymnasium as gym, numpy as np
    >>> from seabo.wrappers import SEABOReward
    >>> env = gym.make("Hopper-v5")
    >>> s = np.zeros((10, 11)); a = np.zeros((10, 3))
    >>> env = SEABOReward(env, expert=(s, a, s))          # or a Minari dataset id / path
    >>> obs, info = env.reset(seed=0)
    >>> obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    >>> "env_reward" in info                               # the true reward, for logging
    True
"""

from __future__ import annotations

import dataclasses
import os
from typing import Any

import gymnasium as gym
import numpy as np

from seabo._core import Annotator

CONFIG_KEYS = ("alpha", "beta", "k", "mode", "metric", "divide_by_action_dim", "bias", "backend")


class Expert(tuple):
    """Expert transitions ``(observations, actions, next_observations)`` as arrays.

    A tuple that compares by value and prints compactly, so that env specs holding it (and
    Gymnasium's ``check_env``, which compares specs) work: ``gym.make("SEABO-Hopper", expert=Expert(s, a, s2))``.
    """

    def __new__(cls, observations, actions, next_observations):
        return super().__new__(cls, (np.asarray(observations), np.asarray(actions), np.asarray(next_observations)))

    def __eq__(self, other):
        return isinstance(other, tuple) and len(other) == 3 and all(
            np.shape(x) == np.shape(y) and np.array_equal(x, y) for x, y in zip(self, other))

    def __ne__(self, other):
        return not self == other

    def __hash__(self):
        return hash(tuple(x.shape for x in self))

    def __reduce__(self):
        return (Expert, tuple(self))

    def __repr__(self):
        return f"Expert({len(self[0])} transitions, obs {self[0].shape[1:]}, actions {self[1].shape[1:]})"


def _from_minari(dataset, episodes: int, source: str):
    eps = list(dataset.iterate_episodes())
    if not eps:
        raise ValueError(f"expert dataset {source!r} has no episodes")
    if not all(isinstance(e.observations, np.ndarray) for e in eps):
        raise ValueError(f"expert dataset {source!r} has non-Box observations, which SEABO does not support")
    best = sorted(eps, key=lambda e: float(np.sum(e.rewards)), reverse=True)[: max(1, episodes)]
    s = np.concatenate([e.observations[:-1] for e in best])
    a = np.concatenate([np.asarray(e.actions).reshape(len(e.actions), -1) for e in best])
    s2 = np.concatenate([e.observations[1:] for e in best])
    return s, a, s2


def load_expert(expert: Any, episodes: int = 1):
    """Expert transitions ``(observations, actions, next_observations)`` from a Minari dataset id,
    a path to a Minari dataset, a dict with those keys, or a tuple of three arrays."""
    if isinstance(expert, dict):
        try:
            return expert["observations"], expert["actions"], expert["next_observations"]
        except KeyError as e:
            raise ValueError(f"expert dict lacks {e}; expected observations, actions, next_observations") from None
    if isinstance(expert, (tuple, list)):
        if len(expert) != 3:
            raise ValueError(f"expert arrays must be (observations, actions, next_observations), got {len(expert)} items")
        return tuple(np.asarray(x) for x in expert)
    if isinstance(expert, (str, os.PathLike)):
        import minari

        text = os.path.expanduser(os.fspath(expert))
        # a path if it exists or looks like one (ids such as "mujoco/hopper/expert-v0" also hold "/")
        if os.path.exists(text) or os.path.isabs(text) or text.startswith("."):
            path = text if os.path.basename(os.path.normpath(text)) == "data" else os.path.join(text, "data")
            if not os.path.exists(os.path.join(path, "metadata.json")):
                raise ValueError(f"no Minari dataset at {text!r} (expected {path}/metadata.json)")
            return _from_minari(minari.MinariDataset(path), episodes, text)
        try:
            dataset = minari.load_dataset(text)
        except Exception as local_error:  # not local: try Minari's remote, then explain
            try:
                dataset = minari.load_dataset(text, download=True)
            except Exception as remote_error:
                raise ValueError(
                    f"expert dataset {text!r} is neither local ({local_error}) nor downloadable ({remote_error}). "
                    "Run `minari download ID` while online, set MINARI_DATASETS_PATH, or pass expert= as a "
                    "path to a Minari dataset or as arrays (observations, actions, next_observations)."
                ) from None
        return _from_minari(dataset, episodes, text)
    raise ValueError(f"expert= must be a Minari dataset id or path, a dict or three arrays; got {type(expert).__name__}")


def make_annotator(expert: Any, env: gym.Env | gym.vector.VectorEnv, episodes: int = 1, **config) -> Annotator:
    """An :class:`Annotator` over the expert, after checking its widths against the env's spaces."""
    s, a, s2 = load_expert(expert, episodes)
    obs_space = getattr(env, "single_observation_space", env.observation_space)
    act_space = getattr(env, "single_action_space", env.action_space)
    if not isinstance(obs_space, gym.spaces.Box) or not isinstance(act_space, gym.spaces.Box):
        raise ValueError("SEABO needs Box observation and action spaces")
    s, a, s2 = np.asarray(s), np.asarray(a), np.asarray(s2)
    if s.ndim != 2 or s.shape[1] != obs_space.shape[0]:
        raise ValueError(f"expert observations have shape {s.shape} but the env's observations are {obs_space.shape}")
    if a.ndim != 2 or a.shape[1] != act_space.shape[0]:
        raise ValueError(f"expert actions have shape {a.shape} but the env's actions are {act_space.shape}")
    return Annotator(s, a, s2, **{k: v for k, v in config.items() if k in CONFIG_KEYS})


class SEABOReward(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Replaces the reward with SEABO's for the transition just taken; the environment's own
    reward goes to ``info["env_reward"]``.

    Args:
        env: the environment (Box observations and actions).
        expert: a Minari dataset id, a path to a Minari dataset, or ``(obs, actions, next_obs)``.
        expert_episodes: how many best-return episodes of a dataset form the expert.
        **config: ``alpha``, ``beta``, ``k``, ``mode``, ``metric``, ``divide_by_action_dim``, ``bias``, ``backend``.
    """

    def __init__(self, env: gym.Env, expert: Any, expert_episodes: int = 1, **config):
        if isinstance(expert, (tuple, list)) and not isinstance(expert, Expert) and len(expert) == 3:
            expert = Expert(*expert)
        gym.utils.RecordConstructorArgs.__init__(self, expert=expert, expert_episodes=expert_episodes, **config)
        gym.Wrapper.__init__(self, env)
        self.annotator = make_annotator(expert, env, expert_episodes, **config)
        self._last_obs = None

    def reset(self, *, seed=None, options=None):
        obs, info = self.env.reset(seed=seed, options=options)
        self._last_obs = obs
        return obs, info

    def step(self, action):
        obs, env_reward, terminated, truncated, info = self.env.step(action)
        reward = self.annotator.reward(self._last_obs, action, obs)
        self._last_obs = obs
        info = dict(info, env_reward=env_reward)
        return obs, reward, terminated, truncated, info


class SEABORewardVector(gym.vector.VectorWrapper):
    """:class:`SEABOReward` for a vector env: one kernel call per step for all sub-environments.

    Sub-environments that are being auto-reset this step (Gymnasium's next-step autoreset) get
    reward 0, as the env itself gives them; true rewards are in ``infos["env_reward"]``.
    """

    def __init__(self, env: gym.vector.VectorEnv, expert: Any, expert_episodes: int = 1, **config):
        super().__init__(env)
        self.annotator = make_annotator(expert, env, expert_episodes, **config)
        self._last_obs = None
        self._resetting = np.zeros(env.num_envs, dtype=bool)

    def reset(self, *, seed=None, options=None):
        obs, info = self.env.reset(seed=seed, options=options)
        self._last_obs = obs
        self._resetting[:] = False
        return obs, info

    def step(self, actions):
        obs, env_rewards, terminated, truncated, infos = self.env.step(actions)
        rewards = self.annotator.rewards(self._last_obs, np.asarray(actions, dtype=np.float64), obs)
        rewards[self._resetting] = 0.0
        self._resetting = np.logical_or(terminated, truncated)
        self._last_obs = obs
        infos = dict(infos, env_reward=env_rewards)
        return obs, rewards, terminated, truncated, infos


def _expert_or_default(expert, default_expert):
    return expert if expert is not None else default_expert


def make_env(base_id: str, expert: Any = None, expert_episodes: int = 1, default_expert: str | None = None, **kwargs):
    """Entry point of the registered ``SEABO-*`` environments."""
    config = {k: kwargs.pop(k) for k in list(kwargs) if k in CONFIG_KEYS}
    # The outer `gym.make` of the SEABO id adds the order enforcing and the env checker around
    # the wrapper; a second pair inside would only cost two Python calls per step.
    base = dataclasses.replace(gym.spec(base_id), order_enforce=False, disable_env_checker=True)
    env = gym.make(base, **kwargs)
    return SEABOReward(env, _expert_or_default(expert, default_expert), expert_episodes, **config)


def make_vec_env(num_envs: int, base_id: str, expert: Any = None, expert_episodes: int = 1,
                 default_expert: str | None = None, **kwargs):
    """Vector entry point of the registered ``SEABO-*`` environments (one kernel call per step)."""
    config = {k: kwargs.pop(k) for k in list(kwargs) if k in CONFIG_KEYS}
    kwargs.pop("max_episode_steps", None)
    env = gym.make_vec(base_id, num_envs=num_envs, vectorization_mode="sync", **kwargs)
    return SEABORewardVector(env, _expert_or_default(expert, default_expert), expert_episodes, **config)
