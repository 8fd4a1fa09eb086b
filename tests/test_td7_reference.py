"""benchmarks/td7_reference.py trains on what seabo trains on: its TD7 arrays (states as they
are, actions, rewards unscaled, not_done) are those of a `seabo.train --algo td7` run bit for bit
(the run's data fingerprint, FNV-1a over every float32 the sampler can return), on the true and on
SEABO rewards, with no state normalisation (the authors'); its evaluation of that run's policy
(the fixed encoder's embedding) gives the run's returns; its LAP sampler draws rows in proportion
to their priorities as the authors' buffer does; its defaults are the sweep's; its table scores
runs by final10; and `--smoke` runs end to end."""

import json
import pathlib
import sys

import numpy as np
import pytest
import seabo
from conftest import load_benchmark, reference_smoke, shared_hopper_root
from safetensors import safe_open
from safetensors.numpy import load_file
from seabo.runfiles import read_jsonl
from test_cql_reference import fnv  # seabo-learn's data fingerprint

torch = pytest.importorskip("torch")
pytest.importorskip("minari")

ROOT = pathlib.Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "benchmarks" / "td7_reference.py"
SWEEP = ROOT / "benchmarks" / "sweeps" / "hopper-td7.toml"
ref = load_benchmark("td7_reference")

SEED = 3


@pytest.fixture(scope="module")
def minari_root():
    yield from shared_hopper_root(ref.DATASET, ref.EXPERT)


@pytest.mark.parametrize("method", ["td7", "td7-seabo"])
def test_arrays_and_evaluation_equal_seabo(method, minari_root, tmp_path):
    expert = {"expert": ref.EXPERT} if method == "td7-seabo" else {}
    run = tmp_path / "run"
    seabo.train(ref.DATASET, out=run, algo="td7", steps=1, seed=SEED, eval_every=1, eval_episodes=2, quiet=True,
                hidden_size=ref.CONFIG["hidden_size"], set={"td7.zs_dim": ref.CONFIG["zs_dim"]}, **expert)  # fmt: skip
    ckpt = str(run / "checkpoint.safetensors")
    header = json.loads(safe_open(ckpt, "np").metadata()["seabo"])
    data = minari_root / ref.DATASET / "data" if method == "td7" else ref.cql_reference.annotate(tmp_path)
    d = ref.training_tensors(str(data))
    arrays = [d[k].numpy() for k in ("s", "s2", "a", "r", "not_done")]
    assert header["data_fingerprint"] == f"n={len(arrays[0])} obs=11 act=3 fnv={fnv(arrays)}"
    assert header["obs_mean"] is None and header["obs_std"] is None  # no state normalisation

    weights = load_file(ckpt)
    priorities = weights.pop("sampler.priorities")
    assert priorities.shape == (len(arrays[0]),) and (priorities == 1.0).mean() > 0.99  # one batch redrawn
    agent = ref.TorchTD7(11, 3, **ref.CONFIG)
    agent.load_state([{"name": k, "values": v.reshape(-1)} for k, v in weights.items() if not k.startswith("adam_")])
    seabo_eval = [r for r in read_jsonl(run / "metrics.jsonl") if r.get("kind") == "eval"][-1]
    ours = ref.evaluate(agent, d, 2, SEED, 1)
    d["env"].close()
    np.testing.assert_allclose(ours["returns"], seabo_eval["returns"], rtol=1e-4)
    np.testing.assert_allclose(ours["normalized"], seabo_eval["normalized"], rtol=1e-4, atol=1e-6)


def test_lap_draws_in_proportion_to_the_priorities():
    """The authors' `LAP.sample`: rows drawn in proportion to their priorities (all 1 at the
    start: uniform), a row of a tiny priority hardly ever; `update_priority` writes the update's
    priorities to the rows drawn, and uniform sampling when `prioritized` is off."""
    n = 5
    d = {k: torch.arange(n, dtype=torch.float32).reshape(n, 1) for k in ("s", "a", "r", "s2", "not_done")}
    torch.manual_seed(0)
    lap = ref.LAP(d)
    np.testing.assert_array_equal(lap.priority.numpy(), np.ones(n))
    rows = torch.cat([lap.sample(1000)["observations"].reshape(-1) for _ in range(20)]).long()
    np.testing.assert_allclose(np.bincount(rows.numpy(), minlength=n) / rows.numel(), np.full(n, 0.2), atol=0.01)
    batch = lap.sample(4)
    assert batch["observations"].shape == (4, 1)
    lap.update_priority(np.full(4, 7.0))
    drawn = set(lap.ind.tolist())
    assert all(lap.priority[i] == (7.0 if i in drawn else 1.0) for i in range(n))
    lap.priority = torch.tensor([4.0, 1.0, 1e-6, 2.0, 1.0])
    rows = torch.cat([lap.sample(1000)["observations"].reshape(-1) for _ in range(20)]).long()
    freq = np.bincount(rows.numpy(), minlength=n) / rows.numel()
    np.testing.assert_allclose(freq, [0.5, 0.125, 0.0, 0.25, 0.125], atol=0.012)
    uniform = ref.LAP(d, prioritized=False)
    uniform.priority = lap.priority
    rows = torch.cat([uniform.sample(1000)["observations"].reshape(-1) for _ in range(20)]).long()
    np.testing.assert_allclose(np.bincount(rows.numpy(), minlength=n) / rows.numel(), np.full(n, 0.2), atol=0.01)


def test_defaults_are_the_sweeps(monkeypatch):
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        import tomli as tomllib
    sweep = tomllib.loads(SWEEP.read_text())
    train, methods = sweep["train"], sweep["methods"]
    assert sweep["datasets"] == [ref.DATASET] and list(ref.METHODS) == list(methods) == ["td7", "td7-seabo"]
    assert methods["td7"] == {} and methods["td7-seabo"] == {"expert": ref.EXPERT}
    assert set(train) == {"algo", "steps", "eval_every", "eval_episodes", "hidden_size", "set"}
    assert train["algo"] == "td7" and train["hidden_size"] == ref.CONFIG["hidden_size"]
    assert train["set"] == {"td7.zs_dim": ref.CONFIG["zs_dim"]}
    monkeypatch.setattr(sys, "argv", [str(SCRIPT)])
    monkeypatch.setenv("MINARI_DATASETS_PATH", "unused")
    a = ref.parse_args()
    assert (a.steps, a.eval_every, a.episodes) == (train["steps"], train["eval_every"], train["eval_episodes"])
    assert a.seeds == list(range(sweep["seeds"])) and a.seabo_runs == pathlib.Path(sweep["out"])
    assert ref.BATCH == ref.TorchTD7(3, 2, **ref.CONFIG).cfg["batch_size"] == 256


def test_table_scores_the_final_ten(tmp_path):
    for seed, values in ((0, range(12)), (2, [4.0])):
        metrics = tmp_path / "runs" / "hopper-medium-v0" / "td7" / f"seed{seed}" / "metrics.jsonl"
        metrics.parent.mkdir(parents=True)
        lines = [{"kind": "train", "step": 1}] + [{"kind": "eval", "normalized_mean": float(v)} for v in values]
        metrics.write_text("".join(json.dumps(x) + "\n" for x in lines))
    scores = ref.cql_reference.seabo_scores(tmp_path, "td7", [0, 1, 2])
    assert scores == {0: 6.5, 2: 4.0}  # mean of 2..11; the run with one evaluation: that one
    text = ref.cql_reference.table(
        {"td7": {0: 1.0, 1: 3.0}, "td7-seabo": {}}, {"td7": scores, "td7-seabo": {}}, [0, 1, 2], ref.METHODS
    )
    assert "| TD7 (true rewards) | 5.2 [4.0, 6.5] | 6.5, -, 4.0 | 2.0 [1.0, 3.0] | 1.0, 3.0, - |" in text
    assert "| TD7 + SEABO | - | - | - | - |" in text


def test_smoke_run_completes(minari_root, tmp_path):
    p, rec = reference_smoke(SCRIPT, minari_root, tmp_path, "td7", "--methods", "td7")
    assert rec["priorities"]["rows_above_1"] > 0  # LAP wrote priorities back
    assert f"| {ref.METHODS['td7']} | - | - | {rec['score']:.1f} [" in p.stdout
