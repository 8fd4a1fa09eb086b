"""Dict / Tuple observations and Minari's storage formats, end to end: datasets recorded by
Minari's own DataCollector on a tiny goal-conditioned env, read, converted and annotated by
seabo in hdf5, arrow and parquet, and opened again with minari.load_dataset; seabo's flattening
checked against gymnasium.spaces.flatten and its rewards against scipy."""

from __future__ import annotations

import json
import os

import gymnasium as gym
import numpy as np
import pytest

minari = pytest.importorskip("minari")
pytest.importorskip("pyarrow")
from scipy.spatial import cKDTree  # noqa: E402

from _seabo_cli import run, run_json  # noqa: E402

FORMATS = ("hdf5", "arrow", "parquet")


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
        done = bool(np.linalg.norm(self.pos - self.goal) < 0.3)
        return self._obs(), float(done), done, self.t >= 12, {"dist": float(np.linalg.norm(self.pos - self.goal))}


def _stack(xs):
    """A list of (nested) observations -> the same structure of arrays, as Minari stores them."""
    if isinstance(xs[0], dict):
        return {k: _stack([x[k] for x in xs]) for k in xs[0]}
    if isinstance(xs[0], tuple):
        return tuple(_stack([x[i] for x in xs]) for i in range(len(xs[0])))
    return np.stack(xs)


def record(root, dataset_id, fmt, episodes=6, nested=False, seed=0):
    """A Minari dataset of GoalPoint episodes, written by Minari itself
    (``create_dataset_from_buffers``; its DataCollector needs jax for Dict spaces) in `fmt`."""
    from minari.data_collector import EpisodeBuffer

    os.environ["MINARI_DATASETS_PATH"] = str(root)
    env = GoalPoint(nested)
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


def flat(space, ep_obs):
    """Every observation of an episode through gymnasium.spaces.flatten, one row per step."""
    n = len(ep_obs["achieved_goal"])

    def at(x, i):
        if isinstance(x, dict):
            return {k: at(v, i) for k, v in x.items()}
        if isinstance(x, tuple):
            return tuple(at(v, i) for v in x)
        return x[i]

    return np.stack([gym.spaces.flatten(space, at(ep_obs, i)) for i in range(n)]).astype(np.float64)


def assert_same_obs(a, b):
    if isinstance(a, dict):
        assert a.keys() == b.keys()
        for k in a:
            assert_same_obs(a[k], b[k])
    elif isinstance(a, tuple):
        assert len(a) == len(b)
        for x, y in zip(a, b):
            assert_same_obs(x, y)
    else:
        assert np.asarray(a).dtype == np.asarray(b).dtype
        assert np.array_equal(a, b)


@pytest.mark.parametrize("fmt", FORMATS)
def test_minari_dict_datasets_round_trip_through_every_format(tmp_path, fmt):
    root = tmp_path / "minari"
    src = record(root, f"test/goal-{fmt}-v0", fmt, nested=True)
    info = run_json(["info", f"test/goal-{fmt}-v0"], root)
    leaves = [l["path"] for l in info["observation_space"]["leaves"]]
    # gymnasium's Dict sorts its keys, and flatten follows them
    assert leaves == ["achieved_goal", "desired_goal", "extra/0", "extra/1/z", "observation"]
    assert info["observation_space"]["flat_dim"] == gym.spaces.flatdim(src.observation_space) == 13
    assert info["key_observation_leaves"] == ["achieved_goal", "extra/0", "extra/1/z", "observation"]
    text = run(["info", f"test/goal-{fmt}-v0"], root).stdout
    assert "Dict(achieved_goal: Box[2] float64" in text and "not in the key" in text
    for out_fmt in FORMATS:
        out = f"test/goal-{fmt}-to-{out_fmt}-v0"
        run(["convert", f"test/goal-{fmt}-v0", "--out", out, "--format", out_fmt], root)
        back = minari.load_dataset(out)
        assert back.storage.metadata["data_format"] == out_fmt
        assert back.observation_space == src.observation_space
        for a, b in zip(src.iterate_episodes(), back.iterate_episodes()):
            assert_same_obs(a.observations, b.observations)
            assert np.array_equal(a.actions, b.actions) and a.actions.dtype == b.actions.dtype
            assert np.array_equal(a.rewards, b.rewards)
            assert np.array_equal(a.infos["dist"], b.infos["dist"])


@pytest.mark.parametrize("fmt", FORMATS)
def test_annotated_dict_rewards_use_gymnasium_flatten_order(tmp_path, fmt):
    root = tmp_path / "minari"
    src = record(root, "test/goal-v0", fmt, episodes=8)
    space = src.observation_space
    eps = list(src.iterate_episodes())
    best = max(range(len(eps)), key=lambda i: eps[i].rewards.sum())
    cols_auto = [0, 1, 4, 5, 6, 7]  # achieved_goal, observation: desired_goal (2, 3) left out
    for key_leaves, cols in [(None, cols_auto), ("all", list(range(8))), ("observation", [4, 5, 6, 7])]:
        out = f"test/goal-seabo-{key_leaves or 'auto'}-v0"
        args = ["annotate", "test/goal-v0", "--expert", "self", "--out", out, "--mode", "ss"]
        rep = run_json(args + ([] if key_leaves is None else ["--key-leaves", key_leaves]), root)
        assert rep["expert"]["episode_ids"] == [best]

        def keys(e, cols=cols):
            return np.concatenate(
                [flat(space, e.observations)[:-1][:, cols], flat(space, e.observations)[1:][:, cols]], 1
            )

        tree = cKDTree(keys(eps[best]))
        got = minari.load_dataset(out)
        assert got.storage.metadata["data_format"] == fmt
        for e, g in zip(eps, got.iterate_episodes()):
            d, _ = tree.query(keys(e), k=1)
            np.testing.assert_allclose(g.rewards, np.exp(-0.5 * d / 2), rtol=1e-10, atol=1e-12)
            assert_same_obs(e.observations, g.observations)
        meta = json.loads((root / out / "data" / "metadata.json").read_text())
        assert meta["minari_version"] in minari.supported_dataset_versions


def test_non_box_leaves_and_bad_ids_are_refused_and_nothing_is_written(tmp_path):
    root = tmp_path / "minari"
    record(root, "test/goal-v0", "hdf5", episodes=2)
    meta_path = root / "test/goal-v0/data/metadata.json"
    meta = json.loads(meta_path.read_text())
    space = json.loads(meta["observation_space"])
    space["subspaces"]["mode"] = {"type": "Discrete", "dtype": "int64", "start": 0, "n": 3}
    meta["observation_space"] = json.dumps(space)
    meta_path.write_text(json.dumps(meta))
    p = run(["annotate", "test/goal-v0", "--expert", "self", "--out", "test/o-v0"], root, check=False)
    assert p.returncode != 0 and '"mode"' in p.stderr and "Discrete" in p.stderr, p.stderr
    assert not (root / "test/o-v0").exists()
    record(root, "test/ok-v0", "arrow", episodes=2)
    for bad in ["test/o.k-v0", "a/ok-v0"]:
        p = run(["convert", "test/ok-v0", "--out", bad], root, check=False)
        assert p.returncode != 0 and "malformed dataset id" in p.stderr, p.stderr
    p = run(
        ["annotate", "test/ok-v0", "--expert", "self", "--out", "test/o-v0", "--key-leaves", "goal"], root, check=False
    )
    assert p.returncode != 0 and "desired_goal" in p.stderr
    assert sorted(x.name for x in (root / "test").iterdir()) == ["goal-v0", "namespace_metadata.json", "ok-v0"]


def test_annotating_a_dataset_without_episodes_is_an_error(tmp_path):
    root = tmp_path / "minari"
    os.environ["MINARI_DATASETS_PATH"] = str(root)
    minari.create_dataset_from_buffers(
        "test/empty-v0", [], env=GoalPoint(), algorithm_name="none", data_format="parquet"
    )
    p = run(["annotate", "test/empty-v0", "--expert", "self", "--out", "test/o-v0"], root, check=False)
    assert p.returncode != 0 and "no episodes" in p.stderr, p.stderr
    assert not (root / "test/o-v0").exists()


def test_dict_env_wrappers_key_like_the_datasets(tmp_path):
    from seabo import Annotator
    from seabo.wrappers import SEABOReward, SEABORewardVector, flatten_batch, key_columns

    root = tmp_path / "minari"
    src = record(root, "test/goal-v0", "hdf5", episodes=4)
    path = root / "test/goal-v0"
    space = src.observation_space
    cols = key_columns(space)
    assert list(cols) == [0, 1, 4, 5, 6, 7]
    env = SEABOReward(gym.wrappers.TimeLimit(GoalPoint(), 12), expert=path)
    eps = list(src.iterate_episodes())
    best = max(eps, key=lambda e: e.rewards.sum())
    f = flatten_batch(space, best.observations)
    ref = Annotator(f[:-1][:, cols], best.actions, f[1:][:, cols])
    obs, _ = env.reset(seed=3)
    for _ in range(5):
        a = env.action_space.sample()
        nxt, r, term, trunc, info = env.step(a)
        assert isinstance(nxt, dict)  # observations stay as the env gives them
        want = ref.reward(gym.spaces.flatten(space, obs)[cols], a, gym.spaces.flatten(space, nxt)[cols])
        assert r == pytest.approx(want, rel=1e-12)
        obs = nxt
    assert np.array_equal(
        flatten_batch(space, best.observations)[3],
        gym.spaces.flatten(space, {k: v[3] for k, v in best.observations.items()}),
    )
    venv = gym.vector.SyncVectorEnv([lambda: gym.wrappers.TimeLimit(GoalPoint(), 12)] * 2)
    venv = SEABORewardVector(venv, expert=path, key_leaves=["observation"])
    obs, _ = venv.reset(seed=0)
    a = venv.action_space.sample()
    nxt, r, *_ = venv.step(a)
    c = key_columns(space, "observation")
    ref = Annotator(f[:-1][:, c], best.actions, f[1:][:, c])
    np.testing.assert_allclose(r, ref.rewards(flatten_batch(space, obs)[:, c], a, flatten_batch(space, nxt)[:, c]))
    with pytest.raises(ValueError, match="desired_goal"):
        SEABOReward(GoalPoint(), expert=path, key_leaves=["goal"])


def test_robotics_envs_say_what_to_install():
    pytest.importorskip("seabo")
    try:
        import gymnasium_robotics  # noqa: F401

        pytest.skip("gymnasium-robotics is installed")
    except ImportError:
        pass
    import seabo  # noqa: F401  (registers the SEABO-* ids)

    for env_id in ["SEABO-AntMaze-UMaze", "SEABO-PointMaze-Medium", "SEABO-Adroit-Door"]:
        assert env_id + ("-v4" if "Ant" in env_id else "-v3" if "Point" in env_id else "-v1") in gym.registry
        with pytest.raises(ModuleNotFoundError, match=r"seabo\[robotics\]"):
            gym.make(env_id, expert=(np.zeros((2, 8)), np.zeros((2, 2)), np.zeros((2, 8))))


def test_the_dataset_env_is_rebuilt_from_its_env_spec_kwargs(tmp_path):
    import seabo.datasets as sd

    if "seabo-test/GoalPoint-v0" not in gym.registry:
        gym.register("seabo-test/GoalPoint-v0", entry_point=f"{__name__}:GoalPoint", max_episode_steps=12)
    root = tmp_path / "minari"
    os.environ["MINARI_DATASETS_PATH"] = str(root)
    from minari.data_collector import EpisodeBuffer

    env = gym.make("seabo-test/GoalPoint-v0", nested=True)  # not the default kwargs
    obs, _ = env.reset(seed=0)
    obs2, r, term, trunc, _ = env.step(env.action_space.sample())
    buf = EpisodeBuffer(
        id=0,
        observations=_stack([obs, obs2]),
        actions=np.zeros((1, 2), np.float32),
        rewards=[r],
        terminations=[term],
        truncations=[True],
    )
    minari.create_dataset_from_buffers("test/kw-v0", [buf], env=env, algorithm_name="none", data_format="parquet")
    spec = sd.env_spec("test/kw-v0")
    assert spec.kwargs == {"nested": True} and spec.max_episode_steps == 12
    rebuilt = sd.make_env(root / "test/kw-v0")
    assert rebuilt.observation_space.shape == (13,)  # FlattenObservation over the nested Dict
    o, _ = rebuilt.reset(seed=0)
    assert np.array_equal(o, gym.spaces.flatten(env.observation_space, obs))
    layout = sd.observation_layout("test/kw-v0")
    assert [l["path"] for l in layout] == ["achieved_goal", "desired_goal", "extra/0", "extra/1/z", "observation"]
    assert sd.make_env("test/kw-v0", flatten=False).observation_space == env.observation_space
