"""seabo's own PointMaze and Adroit-shaped datasets (python -m seabo.mazedata): real Minari
datasets that Minari opens, with PointMaze's env_spec (the fixed task's maze map), Dict
observations, expert episodes that reach the goal, and that `seabo info` / `seabo annotate`
read and relabel."""

from __future__ import annotations

import json
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("gymnasium_robotics", reason='needs gymnasium-robotics: pip install "seabo[robotics]"')
minari = pytest.importorskip("minari")
from seabo import mazedata  # noqa: E402

from _seabo_cli import run, run_json  # noqa: E402


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    root = tmp_path_factory.mktemp("mazedata")
    p = subprocess.run(
        [sys.executable, "-m", "seabo.mazedata", "--out", str(root), "--quick"], capture_output=True, text=True
    )
    assert p.returncode == 0, p.stderr
    return root


def load(root, dataset_id, monkeypatch):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    return minari.load_dataset(dataset_id)


def test_the_planner_finds_the_shortest_path_round_the_u():
    assert mazedata.plan(mazedata.MAZE_MAP, (1, 1), (3, 1)) == [(1, 1), (1, 2), (1, 3), (2, 3), (3, 3), (3, 2), (3, 1)]
    walled = [[1, 1, 1], [1, 0, 1], [1, 1, 1], [1, 0, 1], [1, 1, 1]]
    with pytest.raises(ValueError, match=r"no path from cell \(1, 1\) to cell \(3, 1\)"):
        mazedata.plan(walled, (1, 1), (3, 1))


def test_pointmaze_datasets_are_minari_datasets_of_the_fixed_task(root, monkeypatch):
    expert = load(root, mazedata.EXPERT_ID, monkeypatch)
    mixed = load(root, mazedata.MIXED_ID, monkeypatch)
    assert isinstance(expert.observation_space, gym.spaces.Dict)
    assert set(expert.observation_space.spaces) == {"observation", "achieved_goal", "desired_goal"}
    assert expert.spec.env_spec.id == mazedata.ENV_ID
    assert expert.spec.env_spec.kwargs["maze_map"] == mazedata.MAZE_MAP
    env = expert.recover_environment(eval_env=True)
    obs, _ = env.reset(seed=0)
    goal_xy = env.unwrapped.maze.cell_rowcol_to_xy(np.array([3, 1]))
    assert np.linalg.norm(obs["desired_goal"] - goal_xy) <= 0.25 + 1e-9  # the goal cell "g", with reset noise
    # every expert episode reaches the goal and collects the sparse reward there; random ones do not
    for e in expert.iterate_episodes():
        assert e.infos["success"].any() and e.rewards.sum() > 0
    successes = [bool(e.infos["success"].any()) for e in mixed.iterate_episodes()]
    assert mixed.total_episodes == len(mazedata.BEHAVIOURS) and successes == [True, True, False, False]
    assert mixed.storage.metadata["ref_min_score"] == 0.0 and mixed.storage.metadata["ref_max_score"] > 0


def test_seabo_info_and_annotate_read_the_pointmaze_data(root, monkeypatch):
    info = run_json(["info", mazedata.MIXED_ID], root)
    assert [leaf["path"] for leaf in info["observation_space"]["leaves"]] == [
        "achieved_goal",
        "desired_goal",
        "observation",
    ]
    assert info["key_observation_leaves"] == ["achieved_goal", "observation"]
    out = "seabo-maze/pointmaze-umaze/mixed-seabo-v0"
    rep = run_json(["annotate", mazedata.MIXED_ID, "--expert", mazedata.EXPERT_ID, "--out", out], root)
    assert (rep["config"]["beta"], rep["config"]["bias"]) == (5.0, 1.0)  # envs/pointmaze_umaze.toml
    labeled = load(root, out, monkeypatch)
    returns = [e.rewards.sum() for e in labeled.iterate_episodes()]
    # mixed: expert, noisy, decoy, random; SEABO ranks the expert-like episodes above random actions
    assert returns[0] > returns[3] and returns[1] > returns[3], returns
    assert all(r <= 0 for r in returns)  # bias 1: every reward is exp(-beta d / |A|) - 1


def test_adroit_shaped_dataset_reads_and_annotates(root, monkeypatch):
    door = load(root, mazedata.DOOR_ID, monkeypatch)
    assert door.observation_space.shape == (39,) and door.action_space.shape == (28,)
    info = run_json(["info", mazedata.DOOR_ID], root)
    assert (info["episodes"], info["steps"], info["env_id"]) == (2, 60, mazedata.DOOR_ENV_ID)
    out = "seabo-maze/door/random-seabo-v0"
    rep = run_json(["annotate", mazedata.DOOR_ID, "--expert", "self", "--out", out], root)
    assert rep["config"]["divide_by_action_dim"] is False  # envs/adroit_door.toml: the authors' --no_action_dim
    best = rep["expert"]["episode_ids"][0]
    labeled = [e.rewards for e in load(root, out, monkeypatch).iterate_episodes()]
    np.testing.assert_allclose(labeled[best], 1.0)  # the expert's own transitions are at distance 0
    assert run(["info", out], root).returncode == 0


def test_kitchen_shaped_dataset_reads_annotates_and_trains(root, monkeypatch, tmp_path):
    kitchen = load(root, mazedata.KITCHEN_ID, monkeypatch)
    assert set(kitchen.observation_space["achieved_goal"].keys()) == set(mazedata.KITCHEN_TASKS)
    assert kitchen.spec.env_spec.kwargs["tasks_to_complete"] == mazedata.KITCHEN_TASKS
    info = run_json(["info", mazedata.KITCHEN_ID], root)
    assert (info["episodes"], info["steps"], info["env_id"]) == (2, 60, mazedata.KITCHEN_ENV_ID)
    # the nested per-task goals are leaves; the key drops the desired goal (the task)
    assert "achieved_goal/light switch" in [leaf["path"] for leaf in info["observation_space"]["leaves"]]
    assert all(not k.startswith("desired_goal") for k in info["key_observation_leaves"])
    out = "seabo-maze/kitchen/random-seabo-v0"
    # no --expert: envs/kitchen.toml labels a Kitchen dataset against its own best episode
    rep = run_json(["annotate", mazedata.KITCHEN_ID, "--out", out], root)
    assert (rep["config"]["beta"], rep["config"]["divide_by_action_dim"]) == (0.5, True)
    best = rep["expert"]["episode_ids"][0]
    labeled = [e.rewards for e in load(root, out, monkeypatch).iterate_episodes()]
    np.testing.assert_allclose(labeled[best], 1.0)
    assert all(0 < r.min() and r.max() <= 1 for r in labeled)
    # training evaluates in FrankaKitchen-v1 itself, through the MuJoCo 4 shim
    run_dir = tmp_path / "kitchen-run"
    args = ["train", mazedata.KITCHEN_ID, "--preset", "kitchen", "--steps", "20", "--hidden-size", "16"]
    p = run([*args, "--eval-episodes", "1", "--out", str(run_dir)], root)
    assert p.returncode == 0, p.stderr
    record = (run_dir / "run.json").read_text()
    assert '"actor_dropout": 0.1' in record and "FrankaKitchen-v1" in record
    evals = [m for m in map(json.loads, (run_dir / "metrics.jsonl").read_text().splitlines()) if m["kind"] == "eval"]
    assert [(e["step"], e["episodes"]) for e in evals] == [(20, 1)]


def test_franka_kitchen_makes_and_its_seabo_wrapper_steps(root):
    import seabo
    from seabo._compat import joint_types_compare, patch_gymnasium_robotics

    seabo.envs.ensure_registered(mazedata.KITCHEN_ENV_ID)  # imports gymnasium-robotics, with the shim
    from gymnasium_robotics.utils import mujoco_utils

    if not joint_types_compare():  # MuJoCo 4: the shim is what lets the env read its joints
        assert patch_gymnasium_robotics() and mujoco_utils.mujoco.mjtJoint.mjJNT_HINGE == 3
    tasks = mazedata.KITCHEN_TASKS  # the expert's tasks, so that its goal leaves match the env's
    env = gym.make("SEABO-FrankaKitchen", expert=str(root / mazedata.KITCHEN_ID), tasks_to_complete=tasks)
    assert type(env.unwrapped).__name__ == "KitchenEnv"
    obs, _ = env.reset(seed=0)
    assert obs["observation"].shape == (59,) and set(obs["desired_goal"]) == set(tasks)
    for _ in range(3):
        obs, r, term, trunc, info = env.step(env.action_space.sample())
        assert 0.0 < r <= 1.0 and "env_reward" in info
