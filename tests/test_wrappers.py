"""SEABO-* Gymnasium environments: conformance, kernel parity, a policy check, bad experts."""

import copy
import pickle
import sys

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import seabo  # noqa: F401  (registers the environments)
import seabo.envs
from seabo.wrappers import Expert, SEABOReward
from conftest import SHARED


def test_registered_from_specs():
    for name in ["SEABO-Hopper-v5", "SEABO-Walker2d-v5", "SEABO-HalfCheetah-v5", "SEABO-Ant-v5"]:
        assert name in gym.registry
    assert gym.registry["SEABO-Hopper-v5"].kwargs["default_expert"] == "mujoco/hopper/expert-v0"


def test_embedded_specs_are_the_repository_files():
    """The extension embeds envs/*.toml at build time: what it registers is what the files say."""
    import tomllib
    from pathlib import Path

    files = sorted(Path(__file__).resolve().parents[1].glob("envs/*.toml"))
    on_disk = sorted((tomllib.loads(p.read_text()) for p in files), key=lambda s: s["id"])
    embedded = seabo.envs.specs()
    assert [s["id"] for s in embedded] == [s["id"] for s in on_disk]
    for e, d in zip(embedded, on_disk):
        assert (e["base_id"], e["expert_dataset"], e["expert_episodes"]) == (
            d["base_id"],
            d["expert_dataset"],
            d["expert_episodes"],
        )
        assert {k: e["seabo"][k] for k in d["seabo"]} == d["seabo"]
        assert gym.registry[e["id"]].kwargs["beta"] == d["seabo"]["beta"]


def test_make_checks_and_matches_kernel(hopper_expert):
    env = gym.make("SEABO-Hopper", expert=Expert(*hopper_expert), beta=0.7)
    assert env.spec.kwargs["beta"] == 0.7 and env.spec.kwargs["base_id"] == "Hopper-v5"
    check_env(env, skip_render_check=True)  # headless: MuJoCo rendering needs a display
    ann = seabo.Annotator(*hopper_expert, beta=0.7)
    obs, _ = env.reset(seed=3)
    for _ in range(20):
        a = env.action_space.sample()
        nxt, r, term, trunc, info = env.step(a)
        assert r == pytest.approx(ann.rewards(obs[None], a[None], nxt[None])[0], rel=1e-12)
        assert "env_reward" in info and r != info["env_reward"]
        obs = nxt
        if term or trunc:
            break


def test_seeded_reset_pickle_and_deepcopy(hopper_expert):
    env = gym.make("SEABO-Hopper", expert=hopper_expert)
    o1, _ = env.reset(seed=7)
    o2, _ = env.reset(seed=7)
    np.testing.assert_array_equal(o1, o2)
    a = np.full(3, 0.3, dtype=np.float32)
    r = env.step(a)[1]
    for clone in (pickle.loads(pickle.dumps(env)), copy.deepcopy(env)):
        c_obs, _ = clone.reset(seed=7)
        np.testing.assert_array_equal(c_obs, o1)
        assert clone.step(a)[1] == pytest.approx(r, rel=1e-12)


def test_vector_env_batches_one_call(hopper_expert):
    venv = gym.make_vec("SEABO-Hopper", num_envs=4, expert=hopper_expert)
    ann = seabo.Annotator(*hopper_expert)
    obs, _ = venv.reset(seed=0)
    for _ in range(30):
        acts = venv.action_space.sample()
        nxt, r, term, trunc, info = venv.step(acts)
        assert r.shape == (4,)
        np.testing.assert_allclose(r, ann.rewards(obs, acts, nxt), rtol=1e-12)
        assert info["env_reward"].shape == (4,)
        obs = nxt
        if np.any(term | trunc):
            break


def _episode_return(env, policy, seed):
    obs, _ = env.reset(seed=seed)
    total, done = 0.0, False
    while not done:
        obs, r, term, trunc, _ = env.step(policy(obs))
        total += r
        done = term or trunc
    return total


def test_expert_policy_beats_random(hopper_expert):
    sys.path.insert(0, str(SHARED / "tools"))
    from mlp_policy import MLPPolicy

    expert = MLPPolicy(str(SHARED / "policies" / "hopper" / "expert-trpo"))
    env = gym.make("SEABO-Hopper", expert=hopper_expert)
    env.action_space.seed(0)
    expert_return = _episode_return(env, lambda o: expert(o).astype(np.float32), seed=1)
    random_return = np.mean([_episode_return(env, lambda o: env.action_space.sample(), seed=s) for s in range(3)])
    assert expert_return > 10 * random_return, (expert_return, random_return)


def test_bad_experts(hopper_expert, tmp_path, monkeypatch):
    s, a, s2 = hopper_expert
    with pytest.raises(ValueError, match=r"expert observations have shape \(\d+, 5\)"):
        gym.make("SEABO-Hopper", expert=(s[:, :5], a, s2[:, :5]))
    with pytest.raises(ValueError, match="no Minari dataset at"):
        SEABOReward(gym.make("Hopper-v5"), expert=str(tmp_path / "missing" / "dataset"))
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    with pytest.raises(ValueError, match="pass expert="):
        gym.make("SEABO-Hopper")  # default expert mujoco/hopper/expert-v0: not local, no network
