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
    for ma, mb in zip(
        src.storage.get_episode_metadata(range(src.total_episodes)),
        out.storage.get_episode_metadata(range(out.total_episodes)),
    ):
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
    want = {
        "alpha": 1.0,
        "beta": 0.5,
        "k": 1,
        "mode": "sas",
        "metric": "euclidean",
        "divide_by_action_dim": True,
        "bias": 0.0,
        "backend": "auto",
    }
    # the full config is recorded (backend parameters such as hnsw_* included)
    assert {k: prov["config"][k] for k in want} == want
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
    rep = run_json(
        [
            "annotate",
            "seabo-bench/hopper/expert-arrow-v0",
            "--expert",
            "self",
            "--expert-episodes",
            "2",
            "--out",
            "seabo-bench/hopper/expert-arrow-seabo-v0",
            "--beta",
            "1.0",
        ],
        root,
    )
    assert rep["format"] == "arrow"
    out = load(root, "seabo-bench/hopper/expert-arrow-seabo-v0")
    assert_same_but_rewards(arr, out)
    best = sorted(range(src.total_episodes), key=lambda i: -src[i].rewards.sum())[:2]
    assert rep["expert"]["episode_ids"] == best
    want = seabo_reference([src[i] for i in best], src.iterate_episodes(), beta=1.0)
    for w, e in zip(want, out.iterate_episodes()):
        np.testing.assert_allclose(e.rewards, w, rtol=1e-10, atol=1e-12)
    # and back to hdf5
    run(
        [
            "convert",
            "seabo-bench/hopper/expert-arrow-seabo-v0",
            "--format",
            "hdf5",
            "--out",
            "seabo-bench/hopper/back-v0",
        ],
        root,
    )
    back = load(root, "seabo-bench/hopper/back-v0")
    assert_same_but_rewards(out, back)
    for a, b in zip(out.iterate_episodes(), back.iterate_episodes()):
        assert np.array_equal(a.rewards, b.rewards)


def make_d4rl(path, eps, next_obs=True, obs_width=None):
    """A D4RL-style flat file from Minari episodes (terminals/timeouts as D4RL marks them)."""
    o, a, r, term, tout, nxt = [], [], [], [], [], []
    for e in eps:
        o.append(e.observations[:-1])
        nxt.append(e.observations[1:])
        a.append(e.actions)
        r.append(e.rewards)
        term.append(e.terminations)
        tout.append(e.truncations)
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
    rep = run_json(
        ["convert", tmp_path / "hopper-expert.hdf5", "--env-id", "Hopper-v5", "--out", "d4rl/hopper-expert-v0"], root
    )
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
    rep = run_json(
        [
            "annotate",
            tmp_path / "hopper-expert.hdf5",
            "--env-id",
            "Hopper-v5",
            "--expert",
            EXPERT,
            "--out",
            "d4rl/hopper-expert-seabo-v0",
        ],
        root,
    )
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


def _make_infos_dataset(root, dataset_id, fmt, foreign=False):
    """A small Minari dataset, written by Minari itself, whose infos hold a nested dict, strings,
    and integer/float/bool arrays of several dtypes and shapes. Arrow: 1-d infos as Python lists
    (Minari cannot read back 1-d numpy infos from arrow); `foreign` adds columns HDF5 has no type
    for (an int column with nulls, bytes)."""
    import os

    os.environ["MINARI_DATASETS_PATH"] = str(root)
    import minari
    from minari.data_collector.episode_buffer import EpisodeBuffer

    rng = np.random.default_rng(0)
    bufs = []
    for ep in range(4):
        n = 6 + 3 * ep
        rows = n + 1
        one_d = (lambda a: a) if fmt == "hdf5" else (lambda a: a.tolist())
        infos = {
            "step": one_d(np.arange(rows, dtype=np.int64)),
            "success": one_d(np.arange(rows) % 3 == 0),
            "pixels": rng.integers(0, 255, size=(rows, 2, 2), dtype=np.uint8),
            "force": rng.normal(size=(rows, 3)).astype(np.float32),
            "phase": [f"phase-{i % 3}-é" for i in range(rows)],
            "robot": {
                "joint": rng.integers(-5, 5, size=(rows, 2)).astype(np.int16),
                "sensors": {
                    "temperature": rng.normal(size=(rows, 1)),
                    "ok": rng.integers(0, 2, size=(rows, 1)).astype(bool),
                },
            },
        }
        infos["robot"]["mode"] = ["walk" if i % 2 else "stand" for i in range(rows)]
        if fmt == "hdf5":
            infos["counter"] = np.arange(rows, dtype=np.uint32)
        if foreign:
            infos["maybe"] = [None if i % 4 == 1 else i for i in range(rows)]
            infos["blob"] = [bytes([i, 0, 255]) for i in range(rows)]
        bufs.append(
            EpisodeBuffer(
                id=ep,
                seed=ep,
                observations=rng.normal(size=(rows, 11)),
                actions=rng.uniform(-1, 1, size=(n, 3)).astype(np.float32),
                rewards=rng.normal(size=n),
                terminations=np.r_[np.zeros(n - 1, bool), ep % 2 == 0],
                truncations=np.r_[np.zeros(n - 1, bool), ep % 2 == 1],
                infos=infos,
            )
        )
    minari.create_dataset_from_buffers(
        dataset_id=dataset_id,
        buffer=bufs,
        env="Hopper-v5",
        algorithm_name="test",
        author="seabo tests",
        author_email="none@example.org",
        code_permalink="tests",
        description="infos of many types",
        data_format=fmt,
    )


def _h5_infos(path):
    """{episode: {"a/b": (dtype, shape, values)}} read with h5py, strings decoded."""
    out = {}
    with h5py.File(path, "r") as f:
        for ep in f:
            leaves = {}
            f[ep]["infos"].visititems(
                lambda k, v, leaves=leaves: leaves.__setitem__(k, v[()]) if isinstance(v, h5py.Dataset) else None
            )
            out[ep] = {
                k: (
                    np.asarray(v).dtype.kind if np.asarray(v).dtype.kind in "OSU" else np.asarray(v).dtype.str,
                    np.asarray(v).shape,
                    [x.decode() if isinstance(x, bytes) else x for x in np.asarray(v).ravel().tolist()],
                )
                for k, v in leaves.items()
            }
    return out


def _arrow_infos(data_dir):
    """{episode: {"a/b": (dtype, shape, values)}} read with pyarrow, Minari's shape metadata applied."""
    import pyarrow as pa

    def walk(field, arr, prefix, leaves):
        key = f"{prefix}{field.name}"
        if pa.types.is_struct(field.type):
            for i, sub in enumerate(field.type):
                walk(sub, arr.field(i), key + "/", leaves)
        elif pa.types.is_fixed_size_list(field.type):
            dims = tuple(int(d) for d in field.metadata[b"shape"].split(b","))
            v = np.asarray(arr.flatten().to_numpy(zero_copy_only=False)).reshape(len(arr), *dims)
            leaves[key] = (v.dtype.str, v.shape, v.ravel().tolist())
        else:
            v = arr.to_numpy(zero_copy_only=False)
            leaves[key] = ("O" if v.dtype.kind in "OU" else v.dtype.str, v.shape, arr.to_pylist())

    out = {}
    for ep in sorted((p for p in data_dir.iterdir() if p.is_dir()), key=lambda p: int(p.name)):
        t = pa.ipc.open_file(ep / "part-0.arrow").read_all()
        leaves = {}
        col = t.column("infos").combine_chunks()
        for i, field in enumerate(col.type):
            walk(field, col.field(i), "", leaves)
        out[f"episode_{ep.name}"] = leaves
    return out


def test_infos_of_every_type_survive_conversion_and_annotation(tmp_path):
    pytest.importorskip("pyarrow")
    root = copy_shared(tmp_path, ids=("expert-v0",))
    _make_infos_dataset(root, "test/infos-h-v0", "hdf5")
    src = _h5_infos(root / "test/infos-h-v0/data/main_data.hdf5")
    assert src["episode_0"]["robot/sensors/temperature"][0] == "<f8" and src["episode_0"]["pixels"][0] == "|u1"
    assert src["episode_0"]["phase"][2][:2] == ["phase-0-é", "phase-1-é"]
    before = tree_digest(root / "test/infos-h-v0")
    # hdf5 -> arrow -> hdf5: every leaf, dtype, shape and value the same
    run(["convert", "test/infos-h-v0", "--format", "arrow", "--out", "test/infos-ha-v0"], root)
    arrow = _arrow_infos(root / "test/infos-ha-v0/data")

    def strings(d):
        return {
            ep: {k: ("O" if v[0] == "O" else v[0], v[1], v[2]) for k, v in leaves.items()} for ep, leaves in d.items()
        }

    assert strings(arrow) == strings(src)
    run(["convert", "test/infos-ha-v0", "--format", "hdf5", "--out", "test/infos-hah-v0"], root)
    assert _h5_infos(root / "test/infos-hah-v0/data/main_data.hdf5") == src
    # annotate into the other format, and into the same one
    run(
        [
            "annotate",
            "test/infos-h-v0",
            "--expert",
            EXPERT,
            "--mode",
            "ss",
            "--format",
            "arrow",
            "--out",
            "test/infos-seabo-a-v0",
        ],
        root,
    )
    assert strings(_arrow_infos(root / "test/infos-seabo-a-v0/data")) == strings(src)
    run(["annotate", "test/infos-h-v0", "--expert", EXPERT, "--mode", "ss", "--out", "test/infos-seabo-h-v0"], root)
    assert _h5_infos(root / "test/infos-seabo-h-v0/data/main_data.hdf5") == src
    assert tree_digest(root / "test/infos-h-v0") == before
    # Minari opens them all with the same infos
    a, b = load(root, "test/infos-h-v0"), load(root, "test/infos-hah-v0")
    for x, y in zip(a.iterate_episodes(), b.iterate_episodes()):
        assert x.infos.keys() == y.infos.keys() and x.infos["robot"].keys() == y.infos["robot"].keys()
        np.testing.assert_array_equal(
            x.infos["robot"]["sensors"]["temperature"], y.infos["robot"]["sensors"]["temperature"]
        )
        np.testing.assert_array_equal(x.infos["phase"], y.infos["phase"])
        assert x.infos["pixels"].dtype == y.infos["pixels"].dtype == np.uint8
    arr = load(root, "test/infos-seabo-a-v0")
    assert arr.total_steps == a.total_steps and list(arr[2].infos["phase"][:2]) == ["phase-0-é", "phase-1-é"]


def test_arrow_infos_hdf5_cannot_hold_are_kept_in_arrow_and_named_when_converting(tmp_path):
    pa = pytest.importorskip("pyarrow")
    root = copy_shared(tmp_path, ids=("expert-v0",))
    _make_infos_dataset(root, "test/infos-a-v0", "arrow", foreign=True)
    before = tree_digest(root)
    src_infos = {
        ep.name: pa.ipc.open_file(ep / "part-0.arrow").read_all().column("infos")
        for ep in (root / "test/infos-a-v0/data").iterdir()
        if ep.is_dir()
    }
    # arrow -> arrow (annotate): the infos column is carried over exactly, nulls and bytes included
    run(["annotate", "test/infos-a-v0", "--expert", EXPERT, "--mode", "ss", "--out", "test/infos-a-seabo-v0"], root)
    for ep, col in src_infos.items():
        got = pa.ipc.open_file(root / "test/infos-a-seabo-v0/data" / ep / "part-0.arrow").read_all().column("infos")
        assert got.type == col.type and got.equals(col), ep
    out = load(root, "test/infos-a-seabo-v0")
    np.testing.assert_array_equal(out[1].infos["maybe"], load(root, "test/infos-a-v0")[1].infos["maybe"])
    assert list(out[1].infos["blob"]) == list(load(root, "test/infos-a-v0")[1].infos["blob"])
    # to hdf5: a clear error naming the key, nothing written
    p = run(["convert", "test/infos-a-v0", "--format", "hdf5", "--out", "test/infos-ah-v0"], root, check=False)
    assert p.returncode == 1 and '"maybe"' in p.stderr and "cannot be stored in HDF5" in p.stderr, p.stderr
    assert not (root / "test/infos-ah-v0").exists() and not list(root.rglob(".seabo-tmp-*"))
    after = tree_digest(root)
    assert {k: v for k, v in after.items() if "infos-a-seabo-v0" not in k} == before
