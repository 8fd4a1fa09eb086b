"""GoalPoint, a tiny goal-reaching env with Dict observations (the layout of Gymnasium-Robotics'
mazes), registered as ``seabo-test/GoalPoint-v0`` with an entry point importable by module path
(``_goalpoint:GoalPoint``, with tests/ on ``sys.path`` or ``PYTHONPATH``), so that a dataset's
recorded ``env_spec`` rebuilds it in any interpreter: pytest's, or the one the ``seabo`` binary
embeds. ``record()`` writes Minari datasets of it."""

from __future__ import annotations

import os

import gymnasium as gym
import numpy as np

#: The registered id.
ENV_ID = "seabo-test/GoalPoint-v0"


class GoalPoint(gym.Env):
    """A point that moves on a plane towards a goal: Dict observations like Gymnasium-Robotics'
    mazes (observation, achieved_goal, desired_goal; inserted unsorted), plus a nested Tuple."""

    def __init__(self, nested: bool = False):
        box = lambda n: gym.spaces.Box(-10.0, 10.0, shape=(n,), dtype=np.float64)  # noqa: E731
        spaces = {"observation": box(4), "desired_goal": box(2), "achieved_goal": box(2)}
        if nested:
            spaces["extra"] = gym.spaces.Tuple(
                (gym.spaces.Box(-1.0, 1.0, shape=(2, 2), dtype=np.float32), gym.spaces.Dict({"z": box(1)}))
            )
        self.observation_space = gym.spaces.Dict(spaces)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.nested = nested

    def _obs(self):
        o = {
            "observation": np.concatenate([self.pos, self.vel]),
            "achieved_goal": self.pos.copy(),
            "desired_goal": self.goal.copy(),
        }
        if self.nested:
            o["extra"] = (np.full((2, 2), self.t / 100, dtype=np.float32), {"z": np.array([float(self.t)])})
        return o

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.pos = self.np_random.uniform(-1, 1, 2)
        self.vel = np.zeros(2)
        self.goal = self.np_random.uniform(-3, 3, 2)
        self.t = 0
        return self._obs(), {"dist": float(np.linalg.norm(self.pos - self.goal))}

    def step(self, action):
        self.vel = 0.5 * self.vel + 0.1 * np.asarray(action, dtype=np.float64)
        self.pos = self.pos + self.vel
        self.t += 1
        dist = float(np.linalg.norm(self.pos - self.goal))
        done = dist < 0.3
        return self._obs(), float(done), done, self.t >= 12, {"dist": dist, "success": done}


def _stack(xs):
    """A list of (nested) observations -> the same structure of arrays, as Minari stores them."""
    if isinstance(xs[0], dict):
        return {k: _stack([x[k] for x in xs]) for k in xs[0]}
    if isinstance(xs[0], tuple):
        return tuple(_stack([x[i] for x in xs]) for i in range(len(xs[0])))
    return np.stack(xs)


def record(root, dataset_id, fmt, episodes=6, nested=False, seed=0, registered=False):
    """A Minari dataset of GoalPoint episodes, written by Minari itself
    (``create_dataset_from_buffers``; its DataCollector needs jax for Dict spaces) in `fmt`.
    With ``registered`` the env is ``gymnasium.make(ENV_ID)``, so the dataset records its
    ``env_spec`` (and can be evaluated in it); else a bare ``GoalPoint`` with none."""
    import minari
    from minari.data_collector import EpisodeBuffer

    os.environ["MINARI_DATASETS_PATH"] = str(root)
    env = gym.make(ENV_ID, nested=nested) if registered else GoalPoint(nested)
    rng = np.random.default_rng(seed)
    buffers = []
    for i in range(episodes):
        obs, info = env.reset(seed=seed * 100 + i)
        o, acts, rews, terms, truncs, dists = [obs], [], [], [], [], [info["dist"]]
        done = False
        while not done:
            # half the episodes head for the goal, half wander
            a = obs["desired_goal"] - obs["achieved_goal"] if i % 2 == 0 else rng.uniform(-1, 1, 2)
            a = np.clip(a, -1, 1).astype(np.float32)
            obs, r, term, trunc, info = env.step(a)
            (
                o.append(obs),
                acts.append(a),
                rews.append(r),
                terms.append(term),
                truncs.append(trunc),
                dists.append(info["dist"]),
            )
            done = term or trunc
        buffers.append(
            EpisodeBuffer(
                id=i,
                seed=seed * 100 + i,
                observations=_stack(o),
                actions=np.stack(acts),
                rewards=rews,
                terminations=terms,
                truncations=truncs,
                infos={"dist": [float(x) for x in dists]},
            )
        )
    return minari.create_dataset_from_buffers(dataset_id, buffers, env=env, algorithm_name="scripted", data_format=fmt)


if ENV_ID not in gym.registry:
    gym.register(ENV_ID, entry_point="_goalpoint:GoalPoint", max_episode_steps=12)
