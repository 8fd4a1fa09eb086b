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

import json
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode

from seabo._core import Annotator, PwilRewarder
from seabo.config import LABELLERS, seabo_config
from seabo.experts import Expert, as_expert, load_expert
from seabo.spaces import DEFAULT_KEY_LEAVES, env_spaces, key_columns, observation_key


def _check_widths(s: np.ndarray, a: np.ndarray, obs_space: gym.Space, act_space: gym.Space) -> None:
    """Raises ``ValueError`` when the expert's observations or actions are not the env's widths."""
    flat_dim = gym.spaces.flatdim(obs_space)
    if s.ndim != 2 or s.shape[1] != flat_dim:
        what = (
            obs_space.shape if isinstance(obs_space, gym.spaces.Box) else f"{obs_space} ({flat_dim} values flattened)"
        )
        raise ValueError(f"expert observations have shape {s.shape} but the env's observations are {what}")
    if a.ndim != 2 or a.shape[1] != int(np.prod(act_space.shape)):
        raise ValueError(f"expert actions have shape {a.shape} but the env's actions are {act_space.shape}")


def _make_annotator(expert, env, episodes, key_leaves, **config):
    """``(annotator, observation space, key columns)`` for a wrapper of ``env``: the expert's
    widths checked against the env's spaces, and for Dict / Tuple observations its observations
    flattened and cut to the :func:`~seabo.spaces.key_columns` of ``key_leaves``
    (:func:`~seabo.spaces.observation_key` does the same to the env's)."""
    config = seabo_config(**config)  # TypeError for an unknown key, before any loading
    obs_space, act_space = env_spaces(env)
    if not isinstance(act_space, gym.spaces.Box):
        raise ValueError(f"SEABO needs a Box action space, not {act_space}")
    cols = key_columns(obs_space, key_leaves)  # raises for a non-Box leaf, before any loading
    s, a, s2 = (np.asarray(x) for x in load_expert(expert, episodes))
    _check_widths(s, a, obs_space, act_space)
    if cols is not None:
        s, s2 = s[:, cols], s2[:, cols]
    annotator = Annotator(s, a, s2, **config)
    return annotator, obs_space, cols


class SEABOReward(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Replaces the reward with SEABO's for the transition just taken; the environment's own
    reward goes to ``info["env_reward"]``.

    Args:
        env: the environment: Box actions; Box observations, or Dict / Tuple ones (nested) of
            float Boxes, which the key sees flattened in ``gymnasium.spaces.flatten`` order.
        expert: a Minari dataset id, a path to a Minari dataset, or ``(obs, actions, next_obs)``
            (observations flattened for a Dict space).
        expert_episodes: how many best-return episodes of a dataset form the expert.
        key_leaves: which observation leaves enter the key (Dict / Tuple observations):
            ``"auto"`` (every leaf but a top-level ``desired_goal``, see :data:`DEFAULT_KEY_LEAVES`),
            ``"all"``, or leaf paths such as ``["observation", "achieved_goal"]``.
        **config: the :data:`~seabo.config.CONFIG_KEYS` (``alpha``, ``beta``, ``k``, ``mode``, ``metric``,
            ``divide_by_action_dim``, ``bias``, ``backend``, ``hnsw_m``, ``hnsw_ef_construction``,
            ``hnsw_ef_search``); others raise ``ValueError``.

    The observations the env returns are unchanged (a Dict stays a Dict).
    """

    def __init__(
        self, env: gym.Env, expert: Any, expert_episodes: int = 1, key_leaves: Any = DEFAULT_KEY_LEAVES, **config
    ):
        expert = as_expert(expert)
        if isinstance(key_leaves, list):
            key_leaves = ",".join(map(str, key_leaves))  # hashable and comparable in the env spec
        gym.utils.RecordConstructorArgs.__init__(
            self, expert=expert, expert_episodes=expert_episodes, key_leaves=key_leaves, **config
        )
        gym.Wrapper.__init__(self, env)
        self.annotator, self._space, self._cols = _make_annotator(expert, env, expert_episodes, key_leaves, **config)
        self._plain = isinstance(self._space, gym.spaces.Box) and self._cols is None
        self._last_key = None

    def _key(self, obs):
        return obs if self._plain else observation_key(self._space, obs, self._cols)

    def reset(self, *, seed=None, options=None):
        obs, info = self.env.reset(seed=seed, options=options)
        self._last_key = self._key(obs)
        return obs, info

    def step(self, action):
        obs, env_reward, terminated, truncated, info = self.env.step(action)
        key = obs if self._plain else observation_key(self._space, obs, self._cols)  # _key, inlined
        reward = self.annotator.reward(self._last_key, action, key)
        self._last_key = key
        info["env_reward"] = env_reward  # the env's own fresh dict: no copy per step
        return obs, reward, terminated, truncated, info


class SEABORewardVector(gym.vector.VectorWrapper):
    """:class:`SEABOReward` for a vector env: one kernel call per step for all sub-environments.

    The wrapper follows the vector env's autoreset mode (``env.metadata["autoreset_mode"]``,
    :class:`gymnasium.vector.AutoresetMode`), so that each reward is that of a real transition
    ``(s, a, s')`` of one sub-environment:

    - ``NEXT_STEP`` (Gymnasium's default): the step after a sub-environment's episode ended
      only resets it; that step is no transition and gets reward 0, as the env gives it.
    - ``SAME_STEP``: an ending sub-environment returns its reset observation and puts the last
      one in ``infos["final_obs"]``; the last transition is rewarded against that final one.
    - ``DISABLED``: the caller resets ended sub-environments (``reset(options={"reset_mask":
      ...})``); every step is a transition.

    The true rewards are in ``infos["env_reward"]`` with the mask ``infos["_env_reward"]``
    (Gymnasium's vector info convention: which sub-environments have the entry; all of them).

    Example:
        >>> import gymnasium as gym, numpy as np
        >>> from seabo.wrappers import SEABORewardVector
        >>> venv = gym.make_vec("Hopper-v5", num_envs=2, vector_kwargs={"autoreset_mode": "SameStep"})
        >>> s = np.zeros((10, 11)); a = np.zeros((10, 3))
        >>> venv = SEABORewardVector(venv, expert=(s, a, s))
        >>> obs, info = venv.reset(seed=0)
        >>> obs, rewards, terminated, truncated, info = venv.step(venv.action_space.sample())
        >>> rewards.shape, info["env_reward"].shape, bool(info["_env_reward"].all())
        ((2,), (2,), True)
    """

    def __init__(
        self,
        env: gym.vector.VectorEnv,
        expert: Any,
        expert_episodes: int = 1,
        key_leaves: Any = DEFAULT_KEY_LEAVES,
        **config,
    ):
        super().__init__(env)
        mode = env.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP)
        try:
            self.autoreset_mode = AutoresetMode(mode)
        except ValueError:
            raise ValueError(
                f"unknown autoreset mode {mode!r} in the vector env's metadata; expected one of "
                f"{[m.value for m in AutoresetMode]}"
            ) from None
        self.annotator, self._space, self._cols = _make_annotator(expert, env, expert_episodes, key_leaves, **config)
        self._plain = isinstance(self._space, gym.spaces.Box) and self._cols is None
        self._last_key = None
        self._resetting = np.zeros(env.num_envs, dtype=bool)

    def _key(self, obs):
        if self._plain:  # a copy: a vector env with copy=False refills its observation buffer in place
            return np.array(obs, dtype=np.float64)
        return observation_key(self._space, obs, self._cols, batch=True)

    def reset(self, *, seed=None, options=None):
        obs, info = self.env.reset(seed=seed, options=options)
        # a masked reset returns the current observation of the sub-environments it leaves alone
        self._last_key = self._key(obs)
        self._resetting[:] = False
        return obs, info

    def step(self, actions):
        obs, env_rewards, terminated, truncated, infos = self.env.step(actions)
        done = np.logical_or(terminated, truncated)
        key = self._key(obs)
        next_key = key
        if self.autoreset_mode == AutoresetMode.SAME_STEP and done.any():
            final = infos["final_obs"]
            next_key = key.copy()
            for i in np.flatnonzero(done):
                next_key[i] = self._single_key(final[i])
        rewards = self.annotator.rewards(self._last_key, np.asarray(actions, dtype=np.float64), next_key)
        if self.autoreset_mode == AutoresetMode.NEXT_STEP:
            rewards[self._resetting] = 0.0
            self._resetting = done
        self._last_key = key
        infos = dict(infos, env_reward=env_rewards, _env_reward=np.ones(self.num_envs, dtype=bool))
        return obs, rewards, terminated, truncated, infos

    def _single_key(self, obs):
        return np.asarray(observation_key(self._space, obs, self._cols), dtype=np.float64)


def _pwil_rewarder(expert, env, episodes, config) -> PwilRewarder:
    """PWIL's rewarder for ``env``'s spaces (Box observations and actions) against ``expert``."""
    obs_space, act_space = env_spaces(env)
    if not (isinstance(obs_space, gym.spaces.Box) and isinstance(act_space, gym.spaces.Box)):
        raise ValueError(f"PWIL needs Box observations and actions, not {obs_space} and {act_space}")
    s, a, _ = (np.asarray(x, dtype=np.float64) for x in load_expert(expert, episodes))
    _check_widths(s, a, obs_space, act_space)
    return PwilRewarder(json.dumps({"name": "pwil", **config}), s, a, [len(s)])


class PWILReward(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Replaces the reward with PWIL's (Dadashi et al., 2021): each step takes ``1 / horizon`` of
    the expert's mass from the nearest expert ``(s, a)`` atoms that still hold some, and is
    rewarded ``alpha * exp(-sigma * cost)``; ``reset`` restores the mass. The environment's own
    reward goes to ``info["env_reward"]``. The same kernel labels datasets offline
    (``seabo annotate --labeller pwil``), and an episode gets the same rewards both ways.

    Args:
        env: the environment (Box observations and actions).
        expert: a Minari dataset id or path (its best ``expert_episodes`` episodes, taken as one
            demonstration), or arrays ``(obs, actions, next_obs)``.
        **config: PWIL's settings (``alpha`` 5, ``beta`` 5, ``horizon`` 1000, ``subsampling`` 20,
            ``subsample_offset`` 0, ``observation_only`` False: its authors' defaults).

    OTR has no wrapper: it transports whole episodes, so it cannot reward a step before the
    episode ends (:func:`make_labelled_env` says so).

    Example:
        >>> import gymnasium as gym, numpy as np
        >>> from seabo.wrappers import PWILReward
        >>> s = np.zeros((40, 11)); a = np.zeros((40, 3))
        >>> env = PWILReward(gym.make("Hopper-v5"), expert=(s, a, s))
        >>> obs, info = env.reset(seed=0)
        >>> obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        >>> 0 < reward <= 5
        True
    """

    def __init__(self, env: gym.Env, expert: Any, expert_episodes: int = 1, **config):
        expert = as_expert(expert)
        gym.utils.RecordConstructorArgs.__init__(self, expert=expert, expert_episodes=expert_episodes, **config)
        gym.Wrapper.__init__(self, env)
        self.rewarder = _pwil_rewarder(expert, env, expert_episodes, config)
        self._last_obs = None

    def reset(self, *, seed=None, options=None):
        obs, info = self.env.reset(seed=seed, options=options)
        self.rewarder.reset()
        self._last_obs = obs
        return obs, info

    def step(self, action):
        obs, env_reward, terminated, truncated, info = self.env.step(action)
        reward = self.rewarder.reward(self._last_obs, action)
        self._last_obs = obs
        info["env_reward"] = env_reward
        return obs, reward, terminated, truncated, info


class PWILRewardVector(gym.vector.VectorWrapper):
    """:class:`PWILReward` for a vector env: one rewarder (its own expert mass) per
    sub-environment, reset with it. Follows the autoreset mode as :class:`SEABORewardVector`
    does: under ``NEXT_STEP`` the step that only resets a sub-environment gets reward 0."""

    def __init__(self, env: gym.vector.VectorEnv, expert: Any, expert_episodes: int = 1, **config):
        super().__init__(env)
        mode = env.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP)
        self.autoreset_mode = AutoresetMode(mode)
        first = _pwil_rewarder(expert, env, expert_episodes, config)
        self.rewarders = [first] + [first.copy() for _ in range(env.num_envs - 1)]
        self._last_obs = None
        self._resetting = np.zeros(env.num_envs, dtype=bool)

    def reset(self, *, seed=None, options=None):
        obs, info = self.env.reset(seed=seed, options=options)
        mask = (options or {}).get("reset_mask")
        for i, r in enumerate(self.rewarders):
            if mask is None or mask[i]:
                r.reset()
        self._last_obs = np.array(obs, dtype=np.float64)
        self._resetting[:] = False
        return obs, info

    def step(self, actions):
        obs, env_rewards, terminated, truncated, infos = self.env.step(actions)
        done = np.logical_or(terminated, truncated)
        rewards = np.zeros(self.num_envs)
        for i, r in enumerate(self.rewarders):
            if self.autoreset_mode == AutoresetMode.NEXT_STEP and self._resetting[i]:
                r.reset()  # this step only reset the sub-environment: no transition
                continue
            rewards[i] = r.reward(self._last_obs[i], np.asarray(actions[i], dtype=np.float64))
            if done[i] and self.autoreset_mode == AutoresetMode.SAME_STEP:
                r.reset()
        if self.autoreset_mode == AutoresetMode.NEXT_STEP:
            self._resetting = done
        self._last_obs = np.array(obs, dtype=np.float64)
        infos = dict(infos, env_reward=env_rewards, _env_reward=np.ones(self.num_envs, dtype=bool))
        return obs, rewards, terminated, truncated, infos


class RewardFn:
    """SEABO's reward as the ``imitation`` library's ``RewardFn``:
    ``reward_fn(obs, acts, next_obs, dones) -> rewards`` (one float per row; ``dones`` unused),
    for ``imitation.rewards.reward_wrapper.RewardVecEnvWrapper(venv, reward_fn)``.

    Args:
        expert: as :class:`SEABOReward` (an id, a path, arrays, or ``imitation``'s
            ``Transitions`` / trajectories).
        expert_episodes: how many best-return episodes of a dataset form the expert.
        **config: the :data:`~seabo.config.CONFIG_KEYS`.

    Example:
        >>> import numpy as np
        >>> from seabo.wrappers import RewardFn
        >>> s = np.zeros((10, 11)); a = np.zeros((10, 3))
        >>> reward_fn = RewardFn((s, a, s), beta=0.5)
        >>> reward_fn(s[:2], a[:2], s[:2], np.zeros(2, dtype=bool)).tolist()
        [1.0, 1.0]
    """

    def __init__(self, expert: Any, expert_episodes: int = 1, **config):
        config = seabo_config(**config)
        s, a, s2 = (np.asarray(x) for x in load_expert(expert, expert_episodes))
        self.annotator = Annotator(s, a, s2, **config)
        self.expert_episodes = expert_episodes
        self.config = config

    def __call__(self, obs, acts, next_obs, dones=None) -> np.ndarray:
        n = len(obs)
        flat = lambda x: np.asarray(x).reshape(n, -1)  # noqa: E731
        return self.annotator.rewards(flat(obs), flat(acts), flat(next_obs))


def reward_fn(expert: Any, expert_episodes: int = 1, **config) -> RewardFn:
    """:class:`RewardFn`: SEABO's reward with the ``imitation`` library's signature."""
    return RewardFn(expert, expert_episodes, **config)


def make_labelled_env(env: gym.Env, expert: Any, labeller: str = "seabo", **config):
    """``env`` with the reward of ``labeller``: :class:`SEABOReward` or :class:`PWILReward` (a
    vector env gets their vector forms). The offline-only labellers (OTR, UDS, ORIL) say why."""
    vector = isinstance(env, gym.vector.VectorEnv)
    online = {"seabo": (SEABOReward, SEABORewardVector), "pwil": (PWILReward, PWILRewardVector)}
    if labeller in online:
        return online[labeller][vector](env, expert, **config)
    about = LABELLERS.get(labeller)
    if about is None:
        raise ValueError(f"unknown labeller {labeller!r}: expected one of {', '.join(LABELLERS)}")
    raise ValueError(
        f"{about['display_name']} cannot reward an environment step: {about['offline_only']}. Label a dataset "
        f"with it offline (`seabo annotate --labeller {labeller}`, or `seabo train --labeller {labeller}`), "
        f"or use labeller={' or '.join(repr(n) for n in online)} online."
    )


# Expert (seabo.experts) stays importable from here, as the docs show it:
# ``from seabo.wrappers import Expert, SEABOReward``.
__all__ = [
    "Expert",
    "PWILReward",
    "PWILRewardVector",
    "RewardFn",
    "SEABOReward",
    "SEABORewardVector",
    "make_labelled_env",
    "reward_fn",
]
