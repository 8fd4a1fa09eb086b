"""The Rust kernel against an independent reference: scipy's KDTree and the paper's formula."""

import pickle

import numpy as np
import pytest
from scipy.spatial import KDTree

import seabo


def keys(mode, s, a, s2):
    return {"sas": np.hstack([s, a, s2]), "sa": np.hstack([s, a]), "ss": np.hstack([s, s2])}[mode]


def reference_rewards(expert_keys, query_keys, *, metric, k, action_dim, alpha=1.0, beta=0.5, bias=0.0):
    """What the authors' code computes: KDTree(...).query(key, k=[k]) then the exponential squashing."""
    if metric == "cosine":

        def unit(x):
            return x / np.linalg.norm(x, axis=1, keepdims=True)

        d, _ = KDTree(unit(expert_keys)).query(unit(query_keys), k=[k], p=2, workers=-1)
        d = d[:, 0] ** 2 / 2.0  # |u - v|^2 / 2 = 1 - cos for unit vectors
    else:
        d, _ = KDTree(expert_keys).query(query_keys, k=[k], p=2 if metric == "euclidean" else 1, workers=-1)
        d = d[:, 0]
    return alpha * np.exp(-beta * d / action_dim) - bias * alpha


@pytest.mark.parametrize("mode", ["sas", "sa", "ss"])
@pytest.mark.parametrize("metric", ["euclidean", "manhattan", "cosine"])
@pytest.mark.parametrize("k", [1, 3])
def test_matches_scipy_on_hopper(hopper_expert, hopper_medium, mode, metric, k):
    es, ea, es2 = hopper_expert
    # every transition for Euclidean; every 4th (50k) for the others, whose scipy reference is slow
    qs, qa, qs2 = (x[:: 1 if metric == "euclidean" else 4] for x in hopper_medium)
    want = reference_rewards(
        keys(mode, es, ea, es2), keys(mode, qs, qa, qs2), metric=metric, k=k, action_dim=ea.shape[1]
    )
    # every query for the fast backends; every 10th for the KD-tree, which is slow at width 25
    for backend, step in [("auto", 1), ("brute", 1), ("kdtree", 10)]:
        ann = seabo.Annotator(es, ea, es2, mode=mode, metric=metric, k=k, backend=backend)
        got = ann.rewards(qs[::step], qa[::step], qs2[::step])
        assert got.dtype == np.float64 and got.shape == (len(qs[::step]),)
        rel = np.max(np.abs(got - want[::step]) / np.abs(want[::step]))
        assert rel <= 1e-6, f"{backend}: max relative error {rel:.3g}"


def test_alpha_beta_bias_and_no_action_dim(hopper_expert, hopper_medium):
    es, ea, es2 = hopper_expert
    qs, qa, qs2 = (x[:5000] for x in hopper_medium)
    ann = seabo.Annotator(es, ea, es2, alpha=2.0, beta=1.5, bias=0.5, divide_by_action_dim=False)
    want = reference_rewards(
        keys("sas", es, ea, es2),
        keys("sas", qs, qa, qs2),
        metric="euclidean",
        k=1,
        action_dim=1,
        alpha=2.0,
        beta=1.5,
        bias=0.5,
    )
    np.testing.assert_allclose(ann.rewards(qs, qa, qs2), want, rtol=1e-6)


def test_float32_input_and_from_keys(hopper_expert, hopper_medium):
    es, ea, es2 = hopper_expert
    qs, qa, qs2 = (x[:3000] for x in hopper_medium)
    f32 = seabo.Annotator(es.astype(np.float32), ea.astype(np.float32), es2.astype(np.float32))
    got = f32.rewards(qs.astype(np.float32), qa.astype(np.float32), qs2.astype(np.float32))
    ek32 = keys("sas", es, ea, es2).astype(np.float32).astype(np.float64)
    qk32 = keys("sas", qs, qa, qs2).astype(np.float32).astype(np.float64)
    np.testing.assert_allclose(got, reference_rewards(ek32, qk32, metric="euclidean", k=1, action_dim=3), rtol=1e-6)
    from_keys = seabo.Annotator.from_keys(keys("sas", es, ea, es2), action_dim=3)
    np.testing.assert_array_equal(
        from_keys.rewards_from_keys(keys("sas", qs, qa, qs2)), seabo.Annotator(es, ea, es2).rewards(qs, qa, qs2)
    )


def test_streaming_chunks_equal_one_batch(hopper_expert, hopper_medium):
    es, ea, es2 = hopper_expert
    qs, qa, qs2 = (x[:10_000] for x in hopper_medium)
    ann = seabo.Annotator(es, ea, es2)
    whole = ann.rewards(qs, qa, qs2)
    parts = np.concatenate(
        [ann.rewards(qs[i : i + 999], qa[i : i + 999], qs2[i : i + 999]) for i in range(0, len(qs), 999)]
    )
    np.testing.assert_array_equal(whole, parts)


def test_state_only_without_actions(hopper_expert):
    es, ea, es2 = hopper_expert
    ann = seabo.Annotator(es, None, es2, mode="ss", action_dim=3)
    assert ann.key_width == 22 and ann.action_dim == 3
    np.testing.assert_allclose(ann.rewards(es, None, es2), 1.0)


def test_pickle_round_trip_and_introspection(hopper_expert):
    es, ea, es2 = hopper_expert
    ann = seabo.Annotator(es, ea, es2, k=2, metric="manhattan", beta=0.7)
    clone = pickle.loads(pickle.dumps(ann))
    assert clone.config == ann.config
    assert clone.config["metric"] == "manhattan" and clone.config["k"] == 2
    assert len(clone) == len(es) == ann.expert_size
    assert ann.backend in ("kdtree", "brute")
    np.testing.assert_array_equal(clone.rewards(es[:50], ea[:50], es2[:50]), ann.rewards(es[:50], ea[:50], es2[:50]))
    assert "Annotator(expert_size=" in repr(ann)


# ---- bad input: every one a ValueError with a message that names the problem ----


def _expert():
    rng = np.random.default_rng(0)
    return rng.normal(size=(20, 4)), rng.normal(size=(20, 2)), rng.normal(size=(20, 4))


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"alpha": 0.0}, "alpha must be"),
        ({"alpha": -1.0}, "alpha must be"),
        ({"beta": -0.5}, "beta must be"),
        ({"k": 21}, "k = 21 is invalid"),
        ({"k": 0}, "k must be >= 1"),
        ({"mode": "sasa"}, "unknown mode"),
        ({"metric": "hamming"}, "unknown metric"),
        ({"backend": "gpu"}, "unknown backend"),
    ],
)
def test_bad_config(kwargs, message):
    s, a, s2 = _expert()
    with pytest.raises(ValueError, match=message):
        seabo.Annotator(s, a, s2, **kwargs)


def test_empty_expert():
    with pytest.raises(ValueError, match="no transitions"):
        seabo.Annotator(np.zeros((0, 4)), np.zeros((0, 2)), np.zeros((0, 4)))


def test_nan_and_inf():
    s, a, s2 = _expert()
    bad = s.copy()
    bad[3, 2] = np.nan
    with pytest.raises(ValueError, match=r"expert observations contain a non-finite value .* row 3, column 2"):
        seabo.Annotator(bad, a, s2)
    bad_a = a.copy()
    bad_a[4, 1] = np.nan
    with pytest.raises(ValueError, match=r"expert actions contain a non-finite value .* row 4, column 1"):
        seabo.Annotator(s, bad_a, s2)
    ann = seabo.Annotator(s, a, s2)
    bad_a = a.copy()
    bad_a[0, 0] = np.inf
    # the array the caller passed is named, not a column of the key built from it
    with pytest.raises(ValueError, match=r"actions contain a non-finite value \(inf\) at row 0, column 0"):
        ann.rewards(s, bad_a, s2)


def test_width_mismatch():
    s, a, s2 = _expert()
    ann = seabo.Annotator(s, a, s2)
    with pytest.raises(ValueError, match="key width mismatch: the expert keys have 10 columns"):
        ann.rewards(np.zeros((3, 5)), np.zeros((3, 2)), np.zeros((3, 5)))
    with pytest.raises(ValueError, match="expert's actions have 2 columns"):
        ann.rewards(np.zeros((3, 3)), np.zeros((3, 4)), np.zeros((3, 3)))  # same key width, other |A|
    with pytest.raises(ValueError, match="2-D array"):
        ann.rewards(np.zeros(4), np.zeros(2), np.zeros(4))
    with pytest.raises(ValueError, match="disagree on the number of transitions"):
        ann.rewards(np.zeros((3, 4)), np.zeros((2, 2)), np.zeros((3, 4)))
    with pytest.raises(ValueError, match="numeric array"):
        ann.rewards([["a"] * 4], [[0, 0]], [[0] * 4])


@pytest.mark.parametrize("mode", ["sas", "sa", "ss"])
def test_single_transition_reward_equals_the_batch(hopper_expert, hopper_medium, mode):
    ann = seabo.Annotator(*hopper_expert, mode=mode)
    s, a, s2 = hopper_medium
    batch = ann.rewards(s[:50], a[:50], s2[:50])
    for i in range(0, 50, 7):
        assert ann.reward(s[i], a[i], s2[i]) == batch[i]
        assert ann.reward(s[i].astype(np.float32), a[i].astype(np.float32), list(s2[i])) == pytest.approx(
            ann.rewards(s[i : i + 1].astype(np.float32), a[i : i + 1].astype(np.float32), s2[i : i + 1])[0], rel=1e-12
        )
    if mode == "ss":
        assert ann.reward(s[0], None, s2[0]) == batch[0]


def test_single_transition_errors(hopper_expert):
    ann = seabo.Annotator(*hopper_expert)
    s, a, s2 = (x[0] for x in hopper_expert)
    with pytest.raises(ValueError, match="1-D"):
        ann.reward(s[None].tolist(), a, s2)
    with pytest.raises(ValueError, match="width|columns"):
        ann.reward(s[:5], a, s2[:5])
    with pytest.raises(ValueError, match="next_observation"):
        ann.reward(s, a, s2[:5])
    with pytest.raises(ValueError, match="needs the action"):
        ann.reward(s, None, s2)
    with pytest.raises(ValueError, match="NaN|nan|finite"):
        ann.reward(np.full_like(s, np.nan), a, s2)


def test_documented_keyword_defaults_are_the_kernel_configs():
    """The Annotator takes its config as keywords with no defaults of its own (they are
    `SeaboConfig::default()`, read from the kernel), and so does `seabo_config`; a keyword the
    config lacks is a TypeError naming it."""
    import inspect

    from seabo import _core
    from seabo.config import seabo_config

    defaults = _core._seabo_defaults()
    assert defaults["beta"] == 0.5 and defaults["mode"] == "sas"  # the paper's
    for fn in (seabo.Annotator, seabo.Annotator.from_keys):
        kinds = {p.kind for p in inspect.signature(fn).parameters.values()}
        assert inspect.Parameter.VAR_KEYWORD in kinds, fn
    s, a, s2 = _expert()
    assert seabo.Annotator(s, a, s2).config == defaults
    assert seabo.Annotator(s, a, s2, beta=2, mode="SAS").config == {**defaults, "beta": 2.0}
    with pytest.raises(TypeError, match="unknown field `betta`"):
        seabo.Annotator(s, a, s2, betta=1.0)
    assert seabo.Annotator(s, a, s2, beta=np.float32(2.0)).config["beta"] == 2.0, "numpy scalars are numbers"
    with pytest.raises(ValueError, match="beta: nan is not a finite number"):
        seabo.Annotator(s, a, s2, beta=float("nan"))
    assert seabo_config() == {k: defaults[k] for k in seabo_config()}
