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
    with pytest.raises(TypeError, match=r"unknown SEABO config keys \['betta'\]"):
        SEABOReward(gym.make("Hopper-v5"), expert=hopper_expert, betta=2.0)  # not silently beta=0.5
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    with pytest.raises(ValueError, match="pass expert="):
        gym.make("SEABO-Hopper")  # default expert mujoco/hopper/expert-v0: not local, no network


def _vector_against_single(venv, singles, seed, steps, rng):
    """Steps ``venv`` and one single-env SEABOReward per sub-environment on the same seeds and
    actions, following the vector env's autoreset mode, and checks every reward and observation
    against the single envs'. Returns how many episodes ended (so a test can insist on resets)."""
    mode = venv.autoreset_mode
    obs, _ = venv.reset(seed=seed)
    for i, env in enumerate(singles):
        o, _ = env.reset(seed=seed + i)
        np.testing.assert_array_equal(gym.spaces.flatten(env.observation_space, o), _row(venv, obs, i))
    resetting = np.zeros(venv.num_envs, dtype=bool)
    ended = 0
    for _ in range(steps):
        acts = rng.uniform(-1, 1, size=venv.action_space.shape).astype(np.float32)
        obs, r, term, trunc, info = venv.step(acts)
        assert info["env_reward"].shape == (venv.num_envs,) and info["_env_reward"].all()
        done = term | trunc
        for i, env in enumerate(singles):
            if mode == gym.vector.AutoresetMode.NEXT_STEP and resetting[i]:
                o, _ = env.reset()
                assert r[i] == 0.0 and info["env_reward"][i] == 0.0  # a reset step: no transition
            else:
                o, want, t1, t2, single_info = env.step(acts[i])
                assert (t1, t2) == (term[i], trunc[i])
                assert r[i] == pytest.approx(want, rel=1e-12), (mode, i)
                assert info["env_reward"][i] == single_info["env_reward"]
                if done[i] and mode == gym.vector.AutoresetMode.SAME_STEP:
                    final = info["final_obs"][i]
                    np.testing.assert_array_equal(
                        gym.spaces.flatten(env.observation_space, final), gym.spaces.flatten(env.observation_space, o)
                    )
                    o, _ = env.reset()  # the vector env returned the reset observation already
            np.testing.assert_array_equal(gym.spaces.flatten(env.observation_space, o), _row(venv, obs, i))
        ended += int(done.sum())
        if mode == gym.vector.AutoresetMode.DISABLED and done.any():
            obs, _ = venv.reset(options={"reset_mask": done})
            for i in np.flatnonzero(done):
                o, _ = singles[i].reset()
                np.testing.assert_array_equal(gym.spaces.flatten(singles[i].observation_space, o), _row(venv, obs, i))
        resetting = done
    return ended


def _row(venv, obs, i):
    space = venv.single_observation_space
    if isinstance(space, gym.spaces.Dict):
        return gym.spaces.flatten(space, {k: v[i] for k, v in obs.items()})
    return obs[i]


@pytest.mark.parametrize("mode", list(gym.vector.AutoresetMode))
def test_vector_rewards_equal_single_env_rewards_in_every_autoreset_mode(hopper_expert, mode):
    venv = gym.make_vec("SEABO-Hopper", num_envs=3, expert=hopper_expert, max_episode_steps=7, autoreset_mode=mode)
    assert venv.autoreset_mode == mode == venv.metadata["autoreset_mode"]
    singles = [SEABOReward(gym.make("Hopper-v5", max_episode_steps=7), expert=hopper_expert) for _ in range(3)]
    assert _vector_against_single(venv, singles, seed=11, steps=25, rng=np.random.default_rng(0)) >= 6


@pytest.mark.parametrize("mode", list(gym.vector.AutoresetMode))
def test_vector_dict_observations_in_every_autoreset_mode(mode):
    """Dict observations: in SAME_STEP the last transition's key comes from info["final_obs"]."""
    from _goalpoint import GoalPoint
    from seabo.wrappers import SEABORewardVector

    rng = np.random.default_rng(1)
    expert = (rng.normal(size=(30, 8)), rng.uniform(-1, 1, (30, 2)), rng.normal(size=(30, 8)))
    make = lambda: gym.wrappers.TimeLimit(GoalPoint(), 12)  # noqa: E731
    venv = SEABORewardVector(gym.vector.SyncVectorEnv([make] * 2, autoreset_mode=mode), expert=expert, beta=0.1)
    singles = [SEABOReward(make(), expert=expert, beta=0.1) for _ in range(2)]
    assert _vector_against_single(venv, singles, seed=5, steps=30, rng=np.random.default_rng(2)) >= 4


def test_vector_wrapper_refuses_an_unknown_autoreset_mode(hopper_expert):
    from seabo.wrappers import SEABORewardVector

    venv = gym.make_vec("Hopper-v5", num_envs=2)
    venv.metadata = dict(venv.metadata, autoreset_mode="sometimes")
    with pytest.raises(ValueError, match="unknown autoreset mode 'sometimes'"):
        SEABORewardVector(venv, expert=hopper_expert)


def test_make_vec_forwards_max_episode_steps(hopper_expert):
    venv = gym.make_vec("SEABO-Hopper", num_envs=2, expert=hopper_expert, max_episode_steps=4)
    venv.reset(seed=0)
    zeros = np.zeros((2, 3), dtype=np.float32)
    for t in range(1, 5):
        _, _, term, trunc, _ = venv.step(zeros)
        assert not term.any() and trunc.all() == (t == 4), t
