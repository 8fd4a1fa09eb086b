"""The labellers beside SEABO (OTR, PWIL, UDS), each against a reference implementation on the
shared Hopper data: OTR against ott-jax 0.6 in float64 (the solver OTR itself calls), PWIL
against a numpy transcription of google-research's `pwil/rewarder.py`; and the errors."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest

import seabo
from conftest import read_episodes
from _seabo_cli import SHARED, copy_shared, run

pytestmark = pytest.mark.skipif(not SHARED.exists(), reason="needs ../shared/minari")

MIXED = "seabo-bench/hopper/mixed-v0"


def _episodes():
    eps = read_episodes(MIXED)
    best = max(eps, key=lambda e: e["rewards"].sum())  # the dataset's own best episode: the paper's expert
    return eps, best


def _stack(episodes):
    s = np.concatenate([e["observations"][:-1] for e in episodes])
    a = np.concatenate([e["actions"] for e in episodes])
    s2 = np.concatenate([e["observations"][1:] for e in episodes])
    return s, a, s2, [len(e["actions"]) for e in episodes]


def _pick(eps):
    """A few episodes of very different lengths: the shortest, two in between, the longest."""
    order = sorted(range(len(eps)), key=lambda i: len(eps[i]["actions"]))
    return [eps[i] for i in (order[0], order[len(order) // 3], order[2 * len(order) // 3], order[-1])]


# --- OTR against ott-jax ---------------------------------------------------------------------


def _ott_otr_rewards(episode_atoms, expert_atoms, obs_dim, horizon=1000):
    """OTR's rewarder (otr/agents/otil/rewarder.py) on ott-jax: both padded to `horizon` atoms at
    weight 1/horizon (padding at 0), cosine cost, Sinkhorn eps 0.01, 100 iterations, threshold 1e-9;
    reward 5 * exp(-5 * horizon / obs_dim * sum_j P_ij C_ij)."""
    jax = pytest.importorskip("jax")
    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp
    from ott.geometry import costs, pointcloud
    from ott.problems.linear import linear_problem
    from ott.solvers.linear import sinkhorn

    def pad(x):
        out = np.zeros((horizon,) + x.shape[1:])
        out[: len(x)] = x
        return out

    n = len(episode_atoms)
    x, y = jnp.asarray(pad(episode_atoms)), jnp.asarray(pad(expert_atoms))
    a = jnp.asarray(pad(np.full(n, 1.0 / horizon)))
    b = jnp.asarray(pad(np.full(len(expert_atoms), 1.0 / horizon)))
    cost_fn = costs.Cosine()
    geom = pointcloud.PointCloud(x, y, cost_fn=cost_fn, epsilon=0.01)
    out = sinkhorn.Sinkhorn(threshold=1e-9, max_iterations=100)(linear_problem.LinearProblem(geom, a=a, b=b))
    coupling = geom.transport_from_potentials(out.f, out.g)
    ot_costs = jnp.einsum("ij,ij->i", coupling, cost_fn.all_pairs(x, y))
    return np.asarray(5.0 * jnp.exp(-5.0 * horizon / obs_dim * ot_costs))[:n]


@pytest.mark.parametrize("use_actions", [False, True])
def test_otr_matches_ott_jax_in_float64(use_actions):
    pytest.importorskip("ott")
    eps, best = _episodes()
    picked = _pick(eps)
    expert = _stack([best])
    got = seabo.label(*_stack(picked), expert=expert, labeller="otr", use_actions=use_actions)
    want = []
    for e in picked:
        atoms = e["observations"][:-1]
        expert_atoms = best["observations"][:-1]
        if use_actions:
            atoms = np.concatenate([atoms, e["actions"]], axis=1)
            expert_atoms = np.concatenate([expert_atoms, best["actions"]], axis=1)
        want.append(_ott_otr_rewards(atoms, expert_atoms, obs_dim=11))
    want = np.concatenate(want)
    assert got.shape == want.shape
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-6)
    assert got.std() > 1e-3, "the rewards must differ between steps for the check to mean anything"


def test_otr_refuses_an_episode_longer_than_its_horizon():
    eps, best = _episodes()
    long = max(eps, key=lambda e: len(e["actions"]))
    with pytest.raises(ValueError, match="horizon"):
        seabo.label(*_stack([long]), expert=_stack([best]), labeller="otr", horizon=len(long["actions"]) - 1)


# --- PWIL against the reference rewarder -------------------------------------------------------


class _ReferencePwil:
    """google-research pwil/rewarder.py, transcribed in numpy (offset 0 instead of a random one)."""

    def __init__(self, s, a, subsampling=20, horizon=1000, alpha=5.0, beta=5.0):
        demo = np.concatenate([s, a], axis=1)[::subsampling]
        self.mean = demo.mean(axis=0)
        scale = demo.std(axis=0)
        self.scale = np.where(scale < 10 * np.finfo(float).eps, 1.0, scale)
        self.demo = (demo - self.mean) / self.scale
        self.sigma = beta * horizon / np.sqrt(s.shape[1] + a.shape[1])
        self.alpha, self.horizon = alpha, horizon

    def reset(self):
        self.atoms = self.demo.copy()
        self.weights = np.ones(len(self.atoms)) / len(self.atoms)

    def reward(self, s, a):
        atom = (np.concatenate([s, a]) - self.mean) / self.scale
        cost, weight = 0.0, 1.0 / self.horizon - 1e-6
        norms = np.linalg.norm(self.atoms - atom, axis=1)
        while weight > 0:
            i = norms.argmin()
            w = self.weights[i]
            if weight >= w:
                weight -= w
                cost += w * norms[i]
                self.weights = np.delete(self.weights, i, 0)
                self.atoms = np.delete(self.atoms, i, 0)
                norms = np.delete(norms, i, 0)
            else:
                cost += weight * norms[i]
                self.weights[i] -= weight
                weight = 0
        return self.alpha * np.exp(-self.sigma * cost)


def test_pwil_matches_the_reference_rewarder():
    eps, best = _episodes()
    picked = _pick(eps)
    got = seabo.label(*_stack(picked), expert=_stack([best]), labeller="pwil")
    ref = _ReferencePwil(best["observations"][:-1], best["actions"])
    want = []
    for e in picked:
        ref.reset()
        want += [ref.reward(s, a) for s, a in zip(e["observations"][:-1], e["actions"])]
    np.testing.assert_allclose(got, np.array(want), rtol=1e-9, atol=1e-12)
    assert np.ptp(got) > 1e-3


def test_pwil_wrapper_rewards_an_episode_as_the_offline_labelling_does():
    from seabo.wrappers import PWILReward, PWILRewardVector

    _, best = _episodes()
    expert = (best["observations"][:-1], best["actions"], best["observations"][1:])
    env = PWILReward(gym.make("Hopper-v5"), expert=expert)
    obs, _ = env.reset(seed=3)
    rng = np.random.default_rng(0)
    s, a, r = [obs], [], []
    for _ in range(60):
        act = rng.uniform(-1, 1, size=3)
        obs, reward, term, trunc, info = env.step(act)
        s.append(obs), a.append(act), r.append(reward)
        assert "env_reward" in info
        if term or trunc:
            break
    s, a = np.array(s), np.array(a)
    offline = seabo.label(s[:-1], a, s[1:], lengths=[len(a)], expert=expert, labeller="pwil")
    np.testing.assert_allclose(np.array(r), offline, rtol=1e-12)
    # the vector form: each sub-environment its own expert mass, reset with it
    venv = PWILRewardVector(gym.make_vec("Hopper-v5", num_envs=2, vectorization_mode="sync"), expert=expert)
    vobs, _ = venv.reset(seed=[3, 3])
    vr = []
    for act in a[:20]:
        vobs, rewards, term, trunc, _ = venv.step(np.stack([act, act]))
        vr.append(rewards)
        assert not (term.any() or trunc.any())
    vr = np.array(vr)
    np.testing.assert_allclose(vr[:, 0], vr[:, 1])
    np.testing.assert_allclose(vr[:, 0], offline[:20], rtol=1e-12)


# --- UDS, through `seabo annotate` and Minari ---------------------------------------------------


def test_uds_dataset_holds_the_expert_at_1_and_the_rest_at_0(tmp_path, monkeypatch):
    root = copy_shared(tmp_path, ids=("medium-v0",))
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    src_id = "seabo-bench/hopper/medium-v0"
    out = "seabo-bench/hopper/medium-uds-v0"
    res = run(["annotate", src_id, "--expert", "self", "--labeller", "uds", "--out", out, "--json"], root)
    report = json.loads(res.stdout)
    import minari

    src, ds = minari.load_dataset(src_id), minari.load_dataset(out)
    assert ds.total_episodes == src.total_episodes + 1
    assert report["expert_steps_added"] == report["expert"]["transitions"]
    for i, e in enumerate(ds.iterate_episodes()):
        want = 1.0 if i == src.total_episodes else 0.0
        assert np.all(e.rewards == want), i
    best = int(np.argmax([e.rewards.sum() for e in src.iterate_episodes()]))
    np.testing.assert_array_equal(ds[src.total_episodes].observations, src[best].observations)
    meta = json.loads((root / out / "data" / "metadata.json").read_text())["seabo"]
    assert meta["labeller"] == "uds" and meta["config"] == {"unlabeled_reward": 0.0, "expert_reward": 1.0}


def test_sqil_dataset_holds_the_expert_at_half_the_steps(tmp_path, monkeypatch):
    root = copy_shared(tmp_path, ids=("medium-v0",))
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    src_id, out = "seabo-bench/hopper/medium-v0", "seabo-bench/hopper/medium-sqil-v0"
    res = run(["annotate", src_id, "--expert", "self", "--labeller", "sqil", "--out", out, "--json"], root)
    report = json.loads(res.stdout)
    import minari

    src, ds = minari.load_dataset(src_id), minari.load_dataset(out)
    copies = round(src.total_steps / report["expert"]["transitions"])
    assert ds.total_episodes == src.total_episodes + copies
    assert report["expert_steps_added"] == copies * report["expert"]["transitions"]
    rewards = np.concatenate([e.rewards for e in ds.iterate_episodes()])
    assert abs(float(np.mean(rewards == 1.0)) - 0.5) < 0.01, "the expert is half the steps"
    assert set(np.unique(rewards)) == {0.0, 1.0}
    with pytest.raises(ValueError, match="SQIL cannot reward an environment step"):
        from seabo.wrappers import make_labelled_env

        _, best = _episodes()
        make_labelled_env(
            gym.make("Hopper-v5"),
            (best["observations"][:-1], best["actions"], best["observations"][1:]),
            labeller="sqil",
        )


# --- errors ----------------------------------------------------------------------------------------


def test_labeller_errors_name_the_problem_and_write_nothing(tmp_path, monkeypatch):
    from seabo.wrappers import make_labelled_env

    root = copy_shared(tmp_path, ids=("medium-v0",))
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    src_id = "seabo-bench/hopper/medium-v0"
    res = run(["annotate", src_id, "--expert", "self", "--labeller", "gail", "--out", "xx/y-v0"], root, check=False)
    assert res.returncode != 0 and "invalid value 'gail'" in res.stderr and "possible values: seabo" in res.stderr
    oril = ["annotate", src_id, "--expert", "self", "--labeller", "oril", "--out", "xx/y-v0"]
    res = run([*oril, "--set", "oril.lr=0"], root, check=False)
    assert res.returncode != 0 and "oril.lr" in res.stderr
    otr = ["annotate", src_id, "--expert", "self", "--labeller", "otr", "--out", "xx/y-v0"]
    res = run([*otr, "--set", "otr.horizon=10"], root, check=False)
    assert res.returncode != 0 and "horizon" in res.stderr
    res = run([*otr, "--k", "2"], root, check=False)
    assert res.returncode != 0 and "SEABO's" in res.stderr
    assert not (root / "xx").exists(), "a failed annotation must write nothing"
    _, best = _episodes()
    expert = (best["observations"][:-1], best["actions"], best["observations"][1:])
    with pytest.raises(ValueError, match="whole episode"):
        make_labelled_env(gym.make("Hopper-v5"), expert, labeller="otr")
    with pytest.raises(ValueError, match="unknown labeller"):
        seabo.label(*_stack([best]), expert=_stack([best]), labeller="gail")
    narrow = (expert[0][:, :5], expert[1], expert[2][:, :5])
    with pytest.raises(ValueError, match="width|columns"):
        seabo.label(*_stack([best]), expert=narrow + ([len(best["actions"])],), labeller="otr")
    with pytest.raises(ValueError, match="expert observations have shape"):
        make_labelled_env(gym.make("Hopper-v5"), narrow, labeller="pwil")


# --- the paper sweep files ------------------------------------------------------------------------


def test_every_paper_sweep_file_expands_and_validates_offline():
    from pathlib import Path

    from seabo.sweep import expand, load_spec

    files = sorted((Path(__file__).resolve().parents[1] / "benchmarks" / "paper").glob("*.toml"))
    assert files, "benchmarks/paper holds the paper's sweep files"
    for f in files:
        spec, _ = load_spec(f)
        points = expand(spec, check_datasets=False)
        assert points, f
        labellers = {p["labeller"] for p in points if p["rewards"] == "seabo"}
        assert labellers <= {"seabo", "otr", "pwil", "oril", "uds", "sqil"}, (f, labellers)
    spec, _ = load_spec(files[[f.name for f in files].index("labellers-hopper.toml")])
    methods = {(p["labeller"], p["algo"], p["flags"].get("top_fraction")) for p in expand(spec, check_datasets=False)}
    assert {("otr", "iql", None), ("pwil", "iql", None), ("oril", "iql", None), ("uds", "iql", None)} <= methods
    assert (None, "bc", 0.1) in methods and (None, "iql", None) in methods


# --- every labeller through seabo.train --------------------------------------------------------


@pytest.mark.parametrize("labeller", ["otr", "pwil", "uds", "oril", "sqil"])
def test_every_labeller_trains_and_is_recorded(tmp_path, monkeypatch, labeller):
    root = copy_shared(tmp_path, ids=("medium-v0",))
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    out = tmp_path / labeller
    extra = {"set": {"oril.steps": 50, "oril.batch_size": 32, "oril.hidden_size": 16}} if labeller == "oril" else {}
    res = seabo.train(
        "seabo-bench/hopper/medium-v0",
        expert="self",
        labeller=labeller,
        steps=20,
        no_eval=True,
        hidden_size=16,
        batch_size=32,
        out=out,
        quiet=True,
        **extra,
    )
    rec = json.loads((out / "run.json").read_text())
    assert rec["request"]["rewards"]["kind"] == "seabo" and rec["request"]["rewards"]["config"]["name"] == labeller
    assert rec["label"].startswith(f"IQL + {labeller.upper()} (")
    assert res.steps == 20
    with pytest.raises(ValueError, match="from an expert"):
        seabo.train("seabo-bench/hopper/medium-v0", labeller=labeller, steps=1, no_eval=True, out=tmp_path / "x")


def test_docs_list_every_labeller_setting():
    from pathlib import Path

    from seabo.labellers import labeller_fields

    doc = (Path(__file__).resolve().parents[1] / "docs" / "labellers.md").read_text()
    from seabo.config import NAMES

    for name in (n for n in NAMES if n != "seabo"):  # SEABO's are flags, in docs/cli.md
        assert f"| `{name}` |" in doc, f"docs/labellers.md's table has no row for {name}"
        for field in labeller_fields(name):
            assert f"`{name}.{field}`" in doc, f"docs/labellers.md does not list {name}.{field}"
