"""The Gymnasium-Robotics SEABO-* environments with gymnasium-robotics installed (the extra
`seabo[robotics]`; scripts/setup.sh installs it): a small PointMaze expert dataset made here,
`gymnasium.make("SEABO-PointMaze-UMaze", expert=...)` steps, and its rewards are SEABO's with the
family's config (beta 5, bias 1; envs/pointmaze_umaze.toml), checked against scipy."""

from __future__ import annotations

import os

import gymnasium as gym
import numpy as np
import pytest

robotics = pytest.importorskip("gymnasium_robotics", reason='needs gymnasium-robotics: pip install "seabo[robotics]"')
minari = pytest.importorskip("minari")
seabo = pytest.importorskip("seabo")
from scipy.spatial import cKDTree  # noqa: E402

from _goalpoint import _stack  # noqa: E402


def record_pointmaze(root, dataset_id, episodes=3, steps=40):
    """A Minari dataset of PointMaze_UMaze-v3 episodes driven by a PD controller toward the goal."""
    from minari.data_collector import EpisodeBuffer

    os.environ["MINARI_DATASETS_PATH"] = str(root)
    gym.register_envs(robotics)
    env = gym.make("PointMaze_UMaze-v3", max_episode_steps=steps)
    buffers = []
    for i in range(episodes):
        obs, _ = env.reset(seed=i)
        o, acts, rews, terms, truncs = [obs], [], [], [], []
        done = False
        while not done:
            a = 3 * (obs["desired_goal"] - obs["achieved_goal"]) - 0.5 * obs["observation"][2:]
            a = np.clip(a, -1, 1).astype(np.float32)
            obs, r, term, trunc, _ = env.step(a)
            o.append(obs), acts.append(a), rews.append(r), terms.append(term), truncs.append(trunc)
            done = term or trunc
        buffers.append(
            EpisodeBuffer(
                id=i,
                observations=_stack(o),
                actions=np.stack(acts),
                rewards=rews,
                terminations=terms,
                truncations=truncs,
            )
        )
    return minari.create_dataset_from_buffers(dataset_id, buffers, env=env, algorithm_name="pd", data_format="hdf5")


def test_seabo_pointmaze_steps_with_seabo_rewards(tmp_path):
    root = tmp_path / "minari"
    expert = record_pointmaze(root, "test/pointmaze-expert-v0")
    space = expert.observation_space
    eps = list(expert.iterate_episodes())
    best = max(eps, key=lambda e: e.rewards.sum())  # the spec's expert: the best episode
    cols = [0, 1, 4, 5, 6, 7]  # achieved_goal, observation; desired_goal left out of the key

    def flat(obs):
        return gym.spaces.flatten(space, obs)[cols]

    f = np.stack([flat({k: v[t] for k, v in best.observations.items()}) for t in range(len(best.actions) + 1)])
    tree = cKDTree(np.concatenate([f[:-1], best.actions, f[1:]], 1))

    env = gym.make("SEABO-PointMaze-UMaze", expert=str(root / "test/pointmaze-expert-v0"))
    assert type(env.unwrapped).__name__ == "PointMazeEnv"
    obs, _ = env.reset(seed=11)
    rewards = []
    for _ in range(10):
        a = env.action_space.sample()
        nxt, r, term, trunc, info = env.step(a)
        assert isinstance(nxt, dict) and info["env_reward"] in (0.0, 1.0)
        d, _ = tree.query(np.concatenate([flat(obs), a, flat(nxt)]), k=1)
        assert r == pytest.approx(np.exp(-5.0 * d / 2) - 1.0, rel=1e-9, abs=1e-12)
        rewards.append(r)
        obs = nxt
    assert all(-1.0 <= r <= 0.0 for r in rewards) and len(set(rewards)) > 1
