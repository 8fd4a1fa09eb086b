"""benchmarks/cql_reference.py trains on what seabo trains on: its CQL arrays (states normalised,
actions, rewards scaled, not_done) are those of a `seabo.train` run bit for bit (the run's data
fingerprint, FNV-1a over every float32 the sampler can return), on the true and on SEABO rewards;
its evaluation of that run's policy gives the run's returns; its table scores runs by final10."""

import json
import pathlib

import numpy as np
import pytest
import seabo
from conftest import load_benchmark, shared_hopper_root
from safetensors import safe_open
from safetensors.numpy import load_file
from seabo.runfiles import read_jsonl

torch = pytest.importorskip("torch")
pytest.importorskip("minari")

ROOT = pathlib.Path(__file__).resolve().parents[1]
ref = load_benchmark("cql_reference")

SEED = 3


def fnv(arrays) -> str:
    """seabo-learn's `TrainData` fingerprint: FNV-1a over the float32 bits of the arrays."""
    h = 0xCBF29CE484222325
    for a in arrays:
        for v in np.ascontiguousarray(a, dtype=np.float32).reshape(-1).view(np.uint32).tolist():
            h = ((h ^ v) * 0x100000001B3) & 0xFFFFFFFFFFFFFFFF
    return f"{h:016x}"


@pytest.fixture(scope="module")
def minari_root():
    yield from shared_hopper_root(ref.DATASET, ref.EXPERT)


@pytest.mark.parametrize("method", ["cql", "cql-seabo"])
def test_arrays_and_evaluation_equal_seabo(method, minari_root, tmp_path):
    expert = {"expert": ref.EXPERT} if method == "cql-seabo" else {}
    run = tmp_path / "run"
    seabo.train(ref.DATASET, out=run, algo="cql", steps=1, seed=SEED, eval_every=1, eval_episodes=2, quiet=True,
                hidden_size=64, set={"cql.actor_layers": 2, "cql.critic_layers": 2}, **expert)  # fmt: skip
    ckpt = str(run / "checkpoint.safetensors")
    header = json.loads(safe_open(ckpt, "np").metadata()["seabo"])
    data = minari_root / ref.DATASET / "data" if method == "cql" else ref.annotate(tmp_path)
    d = ref.training_tensors(method, str(data))
    arrays = [d[k].numpy() for k in ("s", "s2", "a", "r", "not_done")]
    assert header["data_fingerprint"] == f"n={len(arrays[0])} obs=11 act=3 fnv={fnv(arrays)}"
    np.testing.assert_array_equal(d["mean"], header["obs_mean"])
    np.testing.assert_array_equal(d["std"], header["obs_std"])

    agent = ref.TorchCQL(11, 3, **ref.SIZES)
    weights = load_file(ckpt).items()
    agent.load_named_state([{"name": k, "values": v.reshape(-1)} for k, v in weights if not k.startswith("adam_")])
    seabo_eval = [r for r in read_jsonl(run / "metrics.jsonl") if r.get("kind") == "eval"][-1]
    ours = ref.evaluate(agent, d, 2, SEED, 1)
    d["env"].close()
    np.testing.assert_allclose(ours["returns"], seabo_eval["returns"], rtol=1e-4)
    np.testing.assert_allclose(ours["normalized"], seabo_eval["normalized"], rtol=1e-4, atol=1e-6)


def test_table_scores_the_final_ten(tmp_path):
    for seed, values in ((0, range(12)), (2, [4.0])):
        metrics = tmp_path / "runs" / "hopper-medium-v0" / "cql" / f"seed{seed}" / "metrics.jsonl"
        metrics.parent.mkdir(parents=True)
        lines = [{"kind": "train", "step": 1}] + [{"kind": "eval", "normalized_mean": float(v)} for v in values]
        metrics.write_text("".join(json.dumps(x) + "\n" for x in lines))
    scores = ref.seabo_scores(tmp_path, "cql", [0, 1, 2])
    assert scores == {0: 6.5, 2: 4.0}  # mean of 2..11; the run with one evaluation: that one
    text = ref.table({"cql": {0: 1.0, 1: 3.0}, "cql-seabo": {}}, {"cql": scores, "cql-seabo": {}}, [0, 1, 2])
    assert "| CQL (true rewards) | 5.2 [4.0, 6.5] | 6.5, -, 4.0 | 2.0 [1.0, 3.0] | 1.0, 3.0, - |" in text
    assert "| CQL + SEABO | - | - | - | - |" in text
