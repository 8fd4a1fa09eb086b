"""seabo-data through the `seabo` command, checked with Minari's own loader, h5py and scipy,
on a private copy of ../shared/minari."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest

from _seabo_cli import SHARED, copy_shared, load, run, run_json, seabo_reference, tree_digest

pytestmark = pytest.mark.skipif(not SHARED.exists(), reason="needs ../shared/minari")

EXPERT = "seabo-bench/hopper/expert-v0"
MEDIUM = "seabo-bench/hopper/medium-v0"


def assert_same_but_rewards(src, out):
    assert out.total_episodes == src.total_episodes
    assert out.total_steps == src.total_steps
    assert out.observation_space == src.observation_space
    assert out.action_space == src.action_space
    assert out.env_spec == src.env_spec
    for a, b in zip(src.iterate_episodes(), out.iterate_episodes()):
        assert a.id == b.id
        assert np.array_equal(a.observations, b.observations)
        assert a.actions.dtype == b.actions.dtype and np.array_equal(a.actions, b.actions)
        assert np.array_equal(a.terminations, b.terminations)
        assert np.array_equal(a.truncations, b.truncations)
        assert a.infos.keys() == b.infos.keys()
        for k in a.infos:
            assert np.array_equal(a.infos[k], b.infos[k])
    for ma, mb in zip(src.storage.get_episode_metadata(range(src.total_episodes)), out.storage.get_episode_metadata(range(out.total_episodes))):
        assert ma == mb


def test_annotate_hdf5_matches_scipy_and_keeps_everything_else(tmp_path):
    root = copy_shared(tmp_path)
    before = {d: tree_digest(root / d) for d in (MEDIUM, EXPERT)}
    rep = run_json(["annotate", MEDIUM, "--expert", EXPERT, "--out", "seabo-bench/hopper/medium-seabo-v0"], root)
    assert rep["expert"]["episode_ids"] == [80]
    assert {d: tree_digest(root / d) for d in (MEDIUM, EXPERT)} == before, "sources must stay byte-identical"
    src, out, exp = load(root, MEDIUM), load(root, "seabo-bench/hopper/medium-seabo-v0"), load(root, EXPERT)
    assert_same_but_rewards(src, out)
    want = seabo_reference([exp[80]], src.iterate_episodes())
    for w, e in zip(want, out.iterate_episodes()):
        np.testing.assert_allclose(e.rewards, w, rtol=1e-10, atol=1e-12)
    meta = json.loads((root / "seabo-bench/hopper/medium-seabo-v0/data/metadata.json").read_text())
    prov = meta["seabo"]
    assert prov["source_dataset_id"] == MEDIUM and prov["expert_dataset_id"] == EXPERT
    assert prov["expert_episode_ids"] == [80]
    assert prov["config"] == {"alpha": 1.0, "beta": 0.5, "k": 1, "mode": "sas", "metric": "euclidean",
                              "divide_by_action_dim": True, "bias": 0.0, "backend": "auto"}
    assert meta["ref_max_score"] == src.storage.metadata["ref_max_score"]
    import minari

    assert "seabo-bench/hopper/medium-seabo-v0" in minari.list_local_datasets()


def test_convert_to_arrow_and_annotate_arrow(tmp_path):
    pytest.importorskip("pyarrow")
    root = copy_shared(tmp_path, ids=("expert-v0",))
    run(["convert", EXPERT, "--format", "arrow", "--out", "seabo-bench/hopper/expert-arrow-v0"], root)
    src, arr = load(root, EXPERT), load(root, "seabo-bench/hopper/expert-arrow-v0")
    assert arr.storage.metadata["data_format"] == "arrow"
    assert_same_but_rewards(src, arr)
    for a, b in zip(src.iterate_episodes(), arr.iterate_episodes()):
        assert np.array_equal(a.rewards, b.rewards)
    rep = run_json(["annotate", "seabo-bench/hopper/expert-arrow-v0", "--expert", "self", "--expert-episodes", "2",
                    "--out", "seabo-bench/hopper/expert-arrow-seabo-v0", "--beta", "1.0"], root)
    assert rep["format"] == "arrow"
    out = load(root, "seabo-bench/hopper/expert-arrow-seabo-v0")
    assert_same_but_rewards(arr, out)
    best = sorted(range(src.total_episodes), key=lambda i: -src[i].rewards.sum())[:2]
    assert rep["expert"]["episode_ids"] == best
    want = seabo_reference([src[i] for i in best], src.iterate_episodes(), beta=1.0)
    for w, e in zip(want, out.iterate_episodes()):
        np.testing.assert_allclose(e.rewards, w, rtol=1e-10, atol=1e-12)
    # and back to hdf5
    run(["convert", "seabo-bench/hopper/expert-arrow-seabo-v0", "--format", "hdf5", "--out", "seabo-bench/hopper/back-v0"], root)
    back = load(root, "seabo-bench/hopper/back-v0")
    assert_same_but_rewards(out, back)
    for a, b in zip(out.iterate_episodes(), back.iterate_episodes()):
        assert np.array_equal(a.rewards, b.rewards)


def make_d4rl(path, eps, next_obs=True, obs_width=None):
    """A D4RL-style flat file from Minari episodes (terminals/timeouts as D4RL marks them)."""
    o, a, r, term, tout, nxt = [], [], [], [], [], []
    for e in eps:
        n = len(e.rewards)
        o.append(e.observations[:-1]); nxt.append(e.observations[1:]); a.append(e.actions); r.append(e.rewards)
        term.append(e.terminations); tout.append(e.truncations)
    with h5py.File(path, "w") as f:
        obs = np.concatenate(o).astype(np.float32)
        if obs_width:
            obs = obs[:, :obs_width]
        f["observations"] = obs
        f["actions"] = np.concatenate(a).astype(np.float32)
        f["rewards"] = np.concatenate(r).astype(np.float32)
        f["terminals"] = np.concatenate(term)
        f["timeouts"] = np.concatenate(tout)
        if next_obs:
            nx = np.concatenate(nxt).astype(np.float32)
            f["next_observations"] = nx[:, :obs_width] if obs_width else nx
        f.create_group("infos")


def test_d4rl_convert_and_annotate(tmp_path):
    root = copy_shared(tmp_path, ids=("expert-v0",))
    exp = load(root, EXPERT)
    eps = [exp[i] for i in range(6)]
    make_d4rl(tmp_path / "hopper-expert.hdf5", eps)
    rep = run_json(["convert", tmp_path / "hopper-expert.hdf5", "--env-id", "Hopper-v5", "--out", "d4rl/hopper-expert-v0"], root)
    assert rep["episodes"] == 6
    ds = load(root, "d4rl/hopper-expert-v0")
    assert ds.env_spec.id == "Hopper-v5"
    for e, f in zip(eps, ds.iterate_episodes()):
        np.testing.assert_array_equal(f.observations, e.observations.astype(np.float32))
        np.testing.assert_array_equal(f.actions, e.actions)
        np.testing.assert_array_equal(f.terminations, e.terminations)
        np.testing.assert_array_equal(f.truncations, e.truncations)
    assert ds.recover_environment().spec.id == "Hopper-v5"
    # D4RL input annotated directly, expert from Minari; rewards follow the kernel on the float32 data
    rep = run_json(["annotate", tmp_path / "hopper-expert.hdf5", "--env-id", "Hopper-v5", "--expert", EXPERT,
                    "--out", "d4rl/hopper-expert-seabo-v0"], root)
    out = load(root, "d4rl/hopper-expert-seabo-v0")
    want = seabo_reference([exp[80]], ds.iterate_episodes())
    for w, e in zip(want, out.iterate_episodes()):
        np.testing.assert_allclose(e.rewards, w, rtol=1e-9)


def test_d4rl_without_next_observations_never_crosses_episodes(tmp_path):
    root = copy_shared(tmp_path, ids=("expert-v0",))
    exp = load(root, EXPERT)
    # episodes 0..4 are full-length (truncated) hopping episodes; any terminated one too
    eps = [exp[i] for i in range(5)]
    make_d4rl(tmp_path / "old.hdf5", eps, next_obs=False)
    run(["convert", tmp_path / "old.hdf5", "--out", "d4rl/old-v0"], root)
    ds = load(root, "d4rl/old-v0")
    assert ds.total_episodes == 5
    for e, f in zip(eps, ds.iterate_episodes()):
        n = len(e.rewards)
        if e.truncations[-1]:
            # D4RL drops the timeout row: one step fewer, ending truncated on the row before
            assert len(f.rewards) == n - 1 and f.truncations[-1]
            np.testing.assert_array_equal(f.observations, e.observations[:n].astype(np.float32))
        else:
            assert len(f.rewards) == n and f.terminations[-1]
            np.testing.assert_array_equal(f.observations[:n], e.observations[:n].astype(np.float32))
