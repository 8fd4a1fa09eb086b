"""benchmarks/smodice_reference.py trains on what seabo trains on and as the SMODICE authors
train: its arrays are DemoDICE's union (the medium data and the expert's best episode appended)
with the states normalised by the union's std + 1e-10 (read again with h5py) and not_done from
the terminations; its discriminator is trained first in the authors' passes (the expert's
states in shuffled minibatches of 256, the last one partial, each with a freshly shuffled union
minibatch cut to its size; the first layer untouched); its batches are the authors'
`_sample_minibatch`; its evaluation acts tanh(clamp(mean)); where seabo's `smodice` learner
exists, the arrays are its run's bit for bit and the evaluation of its policy gives the run's
returns; its defaults are the sweep's (once there is one); and `--smoke` runs end to end."""

import json
import pathlib
import subprocess
import sys

import numpy as np
import pytest
from conftest import load_benchmark, read_episodes, reference_smoke, shared_hopper_root

torch = pytest.importorskip("torch")
pytest.importorskip("minari")

ROOT = pathlib.Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "benchmarks" / "smodice_reference.py"
SWEEP = ROOT / "benchmarks" / "sweeps" / "hopper-smodice.toml"
ref = load_benchmark("smodice_reference")

SEED = 3


@pytest.fixture(scope="module")
def minari_root():
    yield from shared_hopper_root(ref.DATASET, ref.EXPERT)


@pytest.fixture(scope="module")
def tensors(minari_root):
    d = ref.smodice_tensors(str(minari_root / ref.DATASET / "data"), str(minari_root / ref.EXPERT / "data"))
    yield d
    d["env"].close()


def test_arrays_are_the_union_normalised_by_std_plus_1e10(tensors):
    """The union's states (medium, then the expert's best episode) over their population std +
    1e-10, not_done = 1 - termination, the expert's rows the appended ones, the initial states
    the episodes' first states."""
    medium = read_episodes(ref.DATASET)
    best = max(read_episodes(ref.EXPERT), key=lambda e: (float(np.cumsum(e["rewards"])[-1]), -e["id"]))
    episodes = [*medium, best]
    s = np.concatenate([e["observations"][:-1] for e in episodes]).astype(np.float64)
    s2 = np.concatenate([e["observations"][1:] for e in episodes]).astype(np.float64)
    term = np.concatenate([e["terminations"] for e in episodes])
    mean, std = s.mean(axis=0), s.std(axis=0) + 1e-10
    d = tensors
    np.testing.assert_array_equal(d["mean"], mean)
    np.testing.assert_array_equal(d["std"], std)
    np.testing.assert_array_equal(d["s"].numpy(), ((s - mean) / std).astype(np.float32))
    np.testing.assert_array_equal(d["s2"].numpy(), ((s2 - mean) / std).astype(np.float32))
    np.testing.assert_array_equal(d["not_done"].numpy(), (1.0 - term).astype(np.float32))
    assert 0 < (d["not_done"] == 0).sum() < 0.05 * len(term)
    n_expert = len(best["rewards"])
    np.testing.assert_array_equal(d["expert_rows"].numpy(), np.arange(len(s) - n_expert, len(s)))
    assert d["expert"]["episode_ids"] == [best["id"]] and d["expert"]["transitions"] == n_expert == 1000
    assert d["starts"][-1] == d["expert_rows"][0] and len(d["starts"]) >= len(episodes)

    torch.manual_seed(0)
    batch = ref.sample(d, 64)
    assert {k: tuple(v.shape) for k, v in batch.items()} == {
        "initial_observations": (64, 11),
        "observations": (64, 11),
        "actions": (64, 3),
        "next_observations": (64, 11),
        "not_done": (64,),
    }
    allowed = {tuple(r) for r in d["s"][d["starts"]].tolist()}
    assert all(tuple(r) in allowed for r in batch["initial_observations"].tolist())


def test_discriminator_training_is_the_authors():
    """Each pass: the expert's states (600 here) in shuffled minibatches of 256, 256 and 88, each
    with the first rows of a union minibatch of a fresh shuffle (2000 union states: their first
    three minibatches of 256, cut to 256, 256, 88); every expert state once per pass, the order
    another each pass; the discriminator's first layer as it was, its trunk moved."""
    o, n_union, n_expert = 4, 2000, 600
    g = torch.Generator().manual_seed(0)
    s = torch.randn(n_union, o, generator=g)
    d = {"s": s, "expert_rows": torch.arange(n_union - n_expert, n_union)}
    agent = ref.TorchSMODICE(o, 2, hidden_size=8, disc_hidden_size=8, seed=1)
    seen = []
    step = agent.disc_step

    def record(expert, data, mix=None):
        seen.append((expert.clone(), data.clone()))
        return step(expert, data, mix)

    agent.disc_step = record
    before = {k: v.clone() for k, v in agent.disc.state_dict().items()}
    torch.manual_seed(5)
    stats = ref.train_discriminator(agent, d, passes=2)
    assert len(stats) == len(seen) == 6 and all(set(x) == {"disc_loss", "disc_grad_penalty"} for x in stats)
    assert [len(e) for e, _ in seen] == [256, 256, 88] * 2
    assert all(len(x) == len(e) for e, x in seen)
    expert = s[d["expert_rows"]]
    key = lambda t: sorted(map(tuple, t.tolist()))  # noqa: E731
    for p in range(2):
        got = torch.cat([e for e, _ in seen[3 * p : 3 * p + 3]])
        assert key(got) == key(expert), "an expert pass is not every expert state once"
        union = torch.cat([x for _, x in seen[3 * p : 3 * p + 3]])
        assert len(set(map(tuple, union.tolist()))) == len(union), "union rows drawn twice in a pass"
    assert not torch.equal(seen[0][0], seen[3][0]) and not torch.equal(seen[0][1], seen[3][1])
    after = agent.disc.state_dict()
    for k in before:
        assert torch.equal(before[k], after[k]) == k.startswith("state_trunk."), k


def test_policy_acts_tanh_of_the_clamped_mean():
    """The evaluation's actor output is the clamped mean of one (unbatched) state: its tanh the
    transcription's deterministic action."""
    agent = ref.TorchSMODICE(11, 3, **ref.CONFIG)
    with torch.no_grad():
        agent.policy.mean_linear.weight *= 50.0
        x = torch.randn(11, generator=torch.Generator().manual_seed(2))
        mean = ref.MeanPolicy(agent).actor(x)
    np.testing.assert_array_equal(torch.tanh(mean).numpy(), agent.act(x)[0].numpy())
    assert mean.abs().max() == pytest.approx(7.24) and mean.shape == (3,)


def seabo_knows_smodice() -> bool:
    from _seabo_cli import seabo_bin

    p = subprocess.run([seabo_bin(), "train", "--help"], capture_output=True, text=True)
    return "smodice" in p.stdout


def test_arrays_and_evaluation_equal_seabo(minari_root, tensors, tmp_path):
    """A `seabo train --algo smodice --expert` run of 1 step: its data fingerprint (no rewards,
    the expert's rows the demonstrations), normalisation and expert are these; its policy,
    loaded into TorchSMODICE, gives its evaluation's returns."""
    from _seabo_cli import run as seabo_run
    from safetensors import safe_open
    from safetensors.numpy import load_file
    from seabo.runfiles import read_jsonl
    from test_cql_reference import fnv

    if not seabo_knows_smodice():
        pytest.skip("this seabo has no `--algo smodice` (rebuild the package or set SEABO_BIN)")
    run = tmp_path / "run"
    args = ["train", ref.DATASET, "--algo", "smodice", "--expert", ref.EXPERT, "--steps", 1, "--seed", SEED]
    args += ["--eval-every", 1, "--eval-episodes", 2, "--hidden-size", ref.CONFIG["hidden_size"], "--out", run]
    args += ["--set", f"smodice.disc_hidden_size={ref.CONFIG['disc_hidden_size']}", "--set", "smodice.disc_steps=2"]
    seabo_run([*args, "-q"], minari_root)
    ckpt = str(run / "checkpoint.safetensors")
    header = json.loads(safe_open(ckpt, "np").metadata()["seabo"])
    d = tensors
    n, ne = d["s"].shape[0], len(d["expert_rows"])
    arrays = [d["s"].numpy(), d["s2"].numpy(), d["a"].numpy(), np.zeros(n), d["not_done"].numpy()]
    assert header["data_fingerprint"] == f"n={n} obs=11 act=3 fnv={fnv(arrays)} demonstrations=[{n - ne}..{n}]"
    np.testing.assert_array_equal(d["mean"], header["obs_mean"])
    np.testing.assert_array_equal(d["std"], header["obs_std"])
    expert = json.loads((run / "run.json").read_text())["expert"]
    returns = expert.pop("episode_returns")
    assert expert == {k: v for k, v in d["expert"].items() if k != "episode_returns"}
    np.testing.assert_allclose(returns, d["expert"]["episode_returns"], rtol=1e-12)

    agent = ref.TorchSMODICE(11, 3, **ref.CONFIG)
    weights = {k: v for k, v in load_file(ckpt).items() if not k.startswith("adam_")}
    agent.load_state([{"name": k, "values": v.reshape(-1)} for k, v in weights.items()])
    seabo_eval = [r for r in read_jsonl(run / "metrics.jsonl") if r.get("kind") == "eval"][-1]
    ours = ref.evaluate_agent(agent, d, 2, SEED, 1)
    np.testing.assert_allclose(ours["returns"], seabo_eval["returns"], rtol=1e-4)
    np.testing.assert_allclose(ours["normalized"], seabo_eval["normalized"], rtol=1e-4, atol=1e-6)


def test_defaults_are_the_sweeps(monkeypatch):
    if not SWEEP.exists():
        pytest.skip(f"no sweep {SWEEP.relative_to(ROOT)} yet")
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        import tomli as tomllib
    sweep = tomllib.loads(SWEEP.read_text())
    train, methods = sweep["train"], sweep["methods"]
    assert sweep["datasets"] == [ref.DATASET] and list(ref.METHODS) == list(methods) == ["smodice"]
    assert methods["smodice"] == {"rewards": "demonstrations", "expert": ref.EXPERT}
    assert set(train) == {"algo", "steps", "eval_every", "eval_episodes", "hidden_size", "set"}
    assert train["algo"] == "smodice" and train["hidden_size"] == ref.CONFIG["hidden_size"]
    assert train["set"] == {"smodice.disc_hidden_size": ref.CONFIG["disc_hidden_size"]}
    monkeypatch.setattr(sys, "argv", [str(SCRIPT)])
    monkeypatch.setenv("MINARI_DATASETS_PATH", "unused")
    a = ref.parse_args()
    assert (a.steps, a.eval_every, a.episodes) == (train["steps"], train["eval_every"], train["eval_episodes"])
    assert a.seeds == list(range(sweep["seeds"])) and a.seabo_runs == pathlib.Path(sweep["out"])


def test_smoke_run_completes(minari_root, tmp_path):
    p, rec = reference_smoke(SCRIPT, minari_root, tmp_path, "smodice")
    assert rec["disc_passes"] == ref.SMOKE_DISC_PASSES and rec["disc_steps"] == 4 * ref.SMOKE_DISC_PASSES
    assert np.isfinite(rec["disc_loss_last_pass"]) and rec["initial_states"] >= 456
    assert f"| {ref.METHODS['smodice']} | - | - | {rec['score']:.1f} [" in p.stdout
