"""The exact principal-axes screen ("pca") and the approximate HNSW ("hnsw") on real Hopper keys,
against scipy's KD-tree (an independent f64 reference); the ball tree ("balltree") against
scikit-learn's BallTree."""

import pickle

import numpy as np
import pytest
from scipy.spatial import cKDTree
from sklearn.neighbors import BallTree

import seabo
from conftest import read_episodes, transitions


def squash(d, action_dim=3):
    return np.exp(-0.5 * d / action_dim)


@pytest.fixture(scope="module")
def medium_keys(hopper_medium):
    rng = np.random.default_rng(0)
    keys = np.hstack(hopper_medium)
    return np.ascontiguousarray(keys[rng.choice(len(keys), size=20_000, replace=False)])


def test_pca_is_exact_and_auto_picks_it(hopper_expert, medium_keys):
    ek = np.hstack(hopper_expert)
    want = squash(cKDTree(ek).query(medium_keys, k=1)[0])
    for backend in ["pca", "auto"]:
        ann = seabo.Annotator(*hopper_expert, backend=backend)
        assert ann.backend == "pca"
        got = ann.rewards_from_keys(medium_keys)
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=0)
    # k = 3 too
    ann = seabo.Annotator(*hopper_expert, backend="pca", k=3)
    want3 = squash(cKDTree(ek).query(medium_keys[:3000], k=[3])[0][:, 0])
    np.testing.assert_allclose(ann.rewards_from_keys(medium_keys[:3000]), want3, rtol=1e-12, atol=0)


def test_reward_one_transition_matches_the_batch(hopper_expert, hopper_medium):
    ann = seabo.Annotator(*hopper_expert)
    s, a, s2 = (x[:200] for x in hopper_medium)
    batch = ann.rewards(s, a, s2)
    for i in range(0, 200, 7):
        assert ann.reward(s[i], a[i].astype(np.float32), s2[i]) == pytest.approx(batch[i], rel=1e-6)
        assert ann.reward(s[i], a[i], s2[i]) == batch[i]
    with pytest.raises(ValueError, match="next_observation"):
        ann.reward(s[0], a[0], s2[0][:5])
    with pytest.raises(ValueError, match="columns"):
        ann.reward(s[0], a[0][:2], s2[0])


def test_hnsw_recall_on_hopper_keys(medium_keys):
    # 20k expert keys (the first of seabo-bench/hopper/expert-v0's 100k), 2000 queries
    ek = np.hstack(transitions(read_episodes("seabo-bench/hopper/expert-v0")))[:20_000]
    q = medium_keys[:2000]
    d_exact = cKDTree(ek).query(q, k=1)[0]
    ann = seabo.Annotator.from_keys(ek, 3, backend="hnsw", hnsw_m=16, hnsw_ef_construction=200, hnsw_ef_search=256)
    assert ann.backend == "hnsw"
    assert ann.config["hnsw_m"] == 16 and ann.config["hnsw_ef_search"] == 256
    r = ann.rewards_from_keys(q)
    d = -np.log(r) * 6.0
    assert np.all(d >= d_exact * (1 - 1e-9)), "an approximate distance is below the exact one"
    recall = np.mean(np.abs(d - d_exact) <= 1e-9 * (1 + d_exact))
    # medium-v0's queries lie off the expert's data, where a graph misses more. hnsw_rs inserts in
    # parallel, so the graph (and the recall) differs from build to build: with efConstruction 100
    # and efSearch 64 it ranged 0.708 to 0.936 (one build in a test run fell to 0.708); with 200
    # and 256, 0.968 to 0.990 over 16 builds
    assert recall >= 0.9, recall
    # the parameters survive pickling
    again = pickle.loads(pickle.dumps(ann))
    assert again.backend == "hnsw" and again.config == ann.config


def test_auto_never_picks_hnsw(hopper_expert):
    ek = np.hstack(hopper_expert)
    for n in [1, 50, 1000]:
        for metric in ["euclidean", "manhattan", "cosine"]:
            assert seabo.Annotator.from_keys(ek[:n], 3, metric=metric).backend in ("kdtree", "brute", "pca")


def test_hnsw_parameters_are_checked(hopper_expert):
    with pytest.raises(ValueError, match="hnsw_m"):
        seabo.Annotator(*hopper_expert, backend="hnsw", hnsw_m=1)
    with pytest.raises(ValueError, match="pca"):
        seabo.Annotator(*hopper_expert, backend="nope")


@pytest.mark.parametrize("metric", ["euclidean", "manhattan", "cosine"])
def test_balltree_matches_sklearn_balltree(hopper_expert, medium_keys, metric):
    """seabo's ball tree against scikit-learn's BallTree (f64, exact) through the SEABO formula
    r = alpha * exp(-beta * d / |A|); cosine as sklearn's Euclidean ball tree on unit vectors
    (1 - cos = |u - v|^2 / 2)."""
    ek, q = np.hstack(hopper_expert), medium_keys[:5000]
    alpha, beta, action_dim = 2.0, 0.7, hopper_expert[1].shape[1]
    if metric == "cosine":
        unit = lambda x: x / np.linalg.norm(x, axis=1, keepdims=True)  # noqa: E731
        tree, queries, finish = BallTree(unit(ek)), unit(q), lambda d: d**2 / 2
    else:
        tree, queries, finish = BallTree(ek, metric=metric), q, lambda d: d
    for k in [1, 3]:
        d = finish(tree.query(queries, k=k)[0][:, k - 1])
        want = alpha * np.exp(-beta * d / action_dim)
        ann = seabo.Annotator(*hopper_expert, backend="balltree", metric=metric, k=k, alpha=alpha, beta=beta)
        assert ann.backend == "balltree"
        np.testing.assert_allclose(ann.rewards_from_keys(q), want, rtol=0, atol=1e-9)
        assert np.ptp(want) > 0.1, "the rewards should spread for the comparison to mean something"
