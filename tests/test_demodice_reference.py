"""benchmarks/demodice_reference.py trains on what seabo trains on: its DemoDICE arrays (the union
of the medium data and the expert's best episode appended, states normalised, actions) are those
of a `seabo train --algo demodice --expert` run bit for bit (the run's data fingerprint, FNV-1a
over every float32 the sampler can return, with the expert's rows), its normalisation is the
run's, its expert the run's; its initial states are the first state of every episode of the
union (read again with h5py); its evaluation of that run's policy gives the run's returns; its
defaults are the sweep's; its table scores runs by final10; and `--smoke` runs end to end."""

import json
import pathlib
import sys

import numpy as np
import pytest
from _seabo_cli import run as seabo_run
from conftest import load_benchmark, read_episodes, reference_smoke, shared_hopper_root
from safetensors import safe_open
from safetensors.numpy import load_file
from seabo.runfiles import read_jsonl
from test_cql_reference import fnv  # seabo-learn's data fingerprint

torch = pytest.importorskip("torch")
pytest.importorskip("minari")

ROOT = pathlib.Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "benchmarks" / "demodice_reference.py"
SWEEP = ROOT / "benchmarks" / "sweeps" / "hopper-demodice.toml"
ref = load_benchmark("demodice_reference")

SEED = 3


@pytest.fixture(scope="module")
def minari_root():
    yield from shared_hopper_root(ref.DATASET, ref.EXPERT)


@pytest.fixture(scope="module")
def tensors(minari_root):
    d = ref.training_tensors(str(minari_root / ref.DATASET / "data"), str(minari_root / ref.EXPERT / "data"))
    yield d
    d["env"].close()


def test_arrays_and_evaluation_equal_seabo(minari_root, tensors, tmp_path):
    run = tmp_path / "run"
    args = ["train", ref.DATASET, "--algo", "demodice", "--expert", ref.EXPERT, "--steps", 1, "--seed", SEED]
    args += ["--eval-every", 1, "--eval-episodes", 2, "--hidden-size", ref.CONFIG["hidden_size"], "--out", run]
    seabo_run([*args, "--python", sys.prefix, "-q"], minari_root)
    ckpt = str(run / "checkpoint.safetensors")
    header = json.loads(safe_open(ckpt, "np").metadata()["seabo"])
    d = tensors
    n, ne = d["s"].shape[0], len(d["expert_rows"])
    arrays = [d["s"].numpy(), d["s2"].numpy(), d["a"].numpy(), np.zeros(n), 1.0 - d["term"]]  # no rewards
    demonstrations = f"[{n - ne}..{n}]"  # the expert's rows: the last ones
    assert header["data_fingerprint"] == f"n={n} obs=11 act=3 fnv={fnv(arrays)} demonstrations={demonstrations}"
    np.testing.assert_array_equal(d["mean"], header["obs_mean"])
    np.testing.assert_array_equal(d["std"], header["obs_std"])
    expert = json.loads((run / "run.json").read_text())["expert"]
    returns = expert.pop("episode_returns")
    assert expert == {k: v for k, v in d["expert"].items() if k != "episode_returns"}
    np.testing.assert_allclose(returns, d["expert"]["episode_returns"], rtol=1e-12)

    weights = {k: v for k, v in load_file(ckpt).items() if not k.startswith("adam_")}
    for k in ("cost.2.bias", "nu.2.bias"):  # held at 0; TorchDemoDICE's last layers have none
        np.testing.assert_array_equal(weights.pop(k, 0.0), 0.0)
    agent = ref.TorchDemoDICE(11, 3, **ref.CONFIG)
    agent.load_state([{"name": k, "values": v.reshape(-1)} for k, v in weights.items()])
    seabo_eval = [r for r in read_jsonl(run / "metrics.jsonl") if r.get("kind") == "eval"][-1]
    ours = ref.evaluate_agent(agent, d, 2, SEED, 1)
    np.testing.assert_allclose(ours["returns"], seabo_eval["returns"], rtol=1e-4)
    np.testing.assert_allclose(ours["normalized"], seabo_eval["normalized"], rtol=1e-4, atol=1e-6)


def test_initial_states_are_the_episodes_first_states(tensors):
    """The first state of every episode of the union, the appended expert episode's last; a
    recorded episode with a termination or truncation before its end starts another there."""
    medium = read_episodes(ref.DATASET)
    best = max(read_episodes(ref.EXPERT), key=lambda e: (float(np.cumsum(e["rewards"])[-1]), -e["id"]))
    assert [best["id"]] == tensors["expert"]["episode_ids"]
    first = []
    for e in [*medium, best]:
        ends = np.flatnonzero(e["terminations"] | e["truncations"])
        first += [e["observations"][0], *[e["observations"][i + 1] for i in ends if i + 1 < len(e["rewards"])]]
    d = tensors
    normalised = ((np.asarray(first) - d["mean"]) / d["std"]).astype(np.float32)
    assert len(d["starts"]) == len(first) >= len(medium) + 1
    np.testing.assert_array_equal(d["s"][d["starts"]].numpy(), normalised)
    assert d["starts"][-1] == d["expert_rows"][0]  # the expert's episode, appended, starts one

    batch = ref.sample(d)
    assert all(v.shape == (ref.BATCH, 3 if k.endswith("actions") else 11) for k, v in batch.items())
    for key, rows in (("expert_observations", d["expert_rows"]), ("initial_observations", d["starts"])):
        allowed = {tuple(r) for r in d["s"][rows].tolist()}
        assert all(tuple(r) in allowed for r in batch[key].tolist()), key


def test_defaults_are_the_sweeps(monkeypatch):
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        import tomli as tomllib
    sweep = tomllib.loads(SWEEP.read_text())
    train, methods = sweep["train"], sweep["methods"]
    assert sweep["datasets"] == [ref.DATASET] and list(ref.METHODS) == list(methods) == ["demodice"]
    assert methods["demodice"] == {"rewards": "demonstrations", "expert": ref.EXPERT}
    assert set(train) == {"algo", "steps", "eval_every", "eval_episodes", "hidden_size"}
    assert train["algo"] == "demodice" and train["hidden_size"] == ref.CONFIG["hidden_size"]
    monkeypatch.setattr(sys, "argv", [str(SCRIPT)])
    monkeypatch.setenv("MINARI_DATASETS_PATH", "unused")
    a = ref.parse_args()
    assert (a.steps, a.eval_every, a.episodes) == (train["steps"], train["eval_every"], train["eval_episodes"])
    assert a.seeds == list(range(sweep["seeds"])) and a.seabo_runs == pathlib.Path(sweep["out"])


def test_table_scores_the_final_ten(tmp_path):
    for seed, values in ((0, range(12)), (2, [4.0])):
        metrics = tmp_path / "runs" / "hopper-medium-v0" / "demodice" / f"seed{seed}" / "metrics.jsonl"
        metrics.parent.mkdir(parents=True)
        lines = [{"kind": "train", "step": 1}] + [{"kind": "eval", "normalized_mean": float(v)} for v in values]
        metrics.write_text("".join(json.dumps(x) + "\n" for x in lines))
    scores = ref.seabo_scores(tmp_path, "demodice", [0, 1, 2])
    assert scores == {0: 6.5, 2: 4.0}  # mean of 2..11; the run with one evaluation: that one
    text = ref.table({"demodice": {0: 1.0, 1: 3.0}}, {"demodice": scores}, [0, 1, 2])
    assert f"| {ref.METHODS['demodice']} | 5.2 [4.0, 6.5] | 6.5, -, 4.0 | 2.0 [1.0, 3.0] | 1.0, 3.0, - |" in text


def test_smoke_run_completes(minari_root, tmp_path):
    p, rec = reference_smoke(SCRIPT, minari_root, tmp_path, "demodice")
    assert f"| {ref.METHODS['demodice']} | - | - | {rec['score']:.1f} [" in p.stdout
